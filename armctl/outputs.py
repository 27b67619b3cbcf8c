"""Output files: the one rule every armctl writer follows (logs, plots, arm YAML, CSV, frames).

    from armctl.outputs import check_output, open_output, write_output

    out = check_output(path, "--plot", force=force)  # FIRST, before any work
    ...                                             # compute
    with open_output(out, force=force) as f:        # binary file, written atomically
        f.write(data)                               # (text=True: a UTF-8 text file)
    write_output(out, text_or_bytes, force=force)   # the same in one call
    save_figure(fig, out, force=force)              # a matplotlib figure (then closed)

The rule:

- an existing path is an :class:`InputError` (exit 2) naming it, and the file is untouched,
  unless ``force`` (the CLI's ``--force``); a directory is always refused;
- missing parent folders are created, for every writer; :func:`check_output` checks up front
  that the nearest existing ancestor is a writable directory, so a bad path fails before any
  work is done (a ``--json`` result is never lost after computing);
- writing is atomic: into a temporary file beside the target, fsync, then rename. Without
  ``force`` the final step is ``link(2)``, which fails if the path appeared meanwhile, so an
  existing file is never replaced, even by a race;
- streaming writers (the MCAP logs) use ``OutputFile(path, force=..., streaming=True)``: a new
  log is created with ``O_EXCL`` at its final path, so what a crash leaves is a readable partial
  log; with ``force`` the log is written beside and renamed over the old one by ``commit()``.

A write that fails (disk full, file-size limit, I/O error) raises :class:`WriteError` (exit 1)
naming the file and the reason; the temporary file is removed.
"""

from __future__ import annotations

import contextlib
import errno
import io
import os
import secrets
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

from armctl.errors import InputError, WriteError

__all__ = [
    "PLOT_SUFFIXES",
    "OutputFile",
    "check_new_log",
    "check_output",
    "open_output",
    "save_figure",
    "write_failure",
    "write_output",
]


def _exists_error(path: Path, flag: str | None) -> InputError:
    return InputError("already exists (use --force to replace it)", file=str(path), field=flag)


PLOT_SUFFIXES = (".png", ".pdf", ".svg")


def check_output(
    path: str | Path,
    flag: str | None = None,
    *,
    force: bool = False,
    suffix: str | tuple[str, ...] | None = None,
) -> Path:
    """Check that ``path`` may be written; call it before any work. Returns it as a Path.

    ``flag`` names the option in the message (``--out``, ``--plot``); ``suffix`` (``.mcap``,
    or a tuple such as :data:`PLOT_SUFFIXES`) is required when given."""
    p = Path(path)
    allowed = (suffix,) if isinstance(suffix, str) else suffix
    if allowed and p.suffix.lower() not in allowed:
        raise InputError(f"must be a {' or '.join(allowed)} file", file=str(p), field=flag)
    if p.is_dir():
        raise InputError("is a directory, not a file", file=str(p), field=flag)
    if os.path.lexists(p) and not force:
        raise _exists_error(p, flag)
    probe = p.parent
    while not probe.exists() and probe != probe.parent:
        if os.path.lexists(probe):  # a dangling symlink where a folder should be
            break
        probe = probe.parent
    if not probe.is_dir():
        raise InputError(f"{probe} is not a directory", file=str(p), field=flag)
    if not os.access(probe, os.W_OK | os.X_OK):
        raise InputError(f"folder {probe} is not writable", file=str(p), field=flag)
    return p


def check_new_log(
    path: str | Path, source: str | Path, flag: str, *, force: bool = False
) -> tuple[Path, Path]:
    """:func:`check_output` for a ``.mcap`` log derived from the log ``source`` (a copy with
    new topics): the output must not be ``source`` itself. Returns (source, path) as Paths."""
    src, dst = Path(source), Path(path)
    if dst.resolve() == src.resolve():
        raise InputError(
            "the output must be a new file (the input log is never modified)", field=flag
        )
    check_output(dst, flag, force=force, suffix=".mcap")
    return src, dst


def _fsync_dir(d: Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(d, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _why(e: OSError) -> str:
    return e.strerror or str(e)


class OutputFile:
    """One output being written; ``file`` is its binary file object.

    ``commit()`` makes it final (fsync, then rename or link); ``discard()`` removes what was
    written (an atomic output's temporary file; a streaming output's partial file is kept, as
    a partial log is still readable). Used directly by streaming writers; the others use
    :func:`open_output` or :func:`write_output`."""

    def __init__(
        self,
        path: str | Path,
        *,
        force: bool = False,
        streaming: bool = False,
        flag: str | None = None,
    ) -> None:
        self.path = Path(path)
        self.force = bool(force)
        self.flag = flag
        self.done = False
        p = self.path
        if p.is_dir():
            raise InputError("is a directory, not a file", file=str(p), field=flag)
        try:
            p.parent.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise InputError(f"cannot create folder {p.parent}: {_why(e)}", file=str(p)) from None
        # exclusive at the final path (a new streaming log), else a temporary file beside it
        self.tmp: Path | None = None
        target = p
        if not streaming or force:
            target = p.with_name(f".{p.name}.{secrets.token_hex(4)}.tmp")
            self.tmp = target
        elif os.path.lexists(p):
            raise _exists_error(p, flag)
        flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0)
        try:
            fd = os.open(target, flags, 0o644)
        except FileExistsError:
            raise _exists_error(p, flag) from None
        except OSError as e:
            raise WriteError(f"cannot create {p}: {_why(e)}") from None
        self.file: io.BufferedWriter = os.fdopen(fd, "wb")

    def commit(self) -> Path:
        """Flush, fsync and put the file in place. Raises WriteError (or InputError if the
        path appeared meanwhile without force); afterwards nothing temporary is left."""
        if self.done:
            return self.path
        self.done = True
        try:
            try:
                self.file.flush()
                os.fsync(self.file.fileno())
            finally:
                self.file.close()
        except OSError as e:
            self._remove_tmp()
            raise WriteError(f"cannot write {self.path}: {_why(e)}") from None
        if self.tmp is not None:
            try:
                if self.force:
                    os.replace(self.tmp, self.path)
                else:
                    self._link_new()
            except FileExistsError:
                self._remove_tmp()
                raise _exists_error(self.path, self.flag) from None
            except OSError as e:
                self._remove_tmp()
                raise WriteError(f"cannot write {self.path}: {_why(e)}") from None
        _fsync_dir(self.path.parent)
        return self.path

    def _link_new(self) -> None:
        assert self.tmp is not None
        try:
            os.link(self.tmp, self.path)
        except FileExistsError:
            raise
        except OSError:  # a filesystem without hard links: check, then rename
            if os.path.lexists(self.path):
                raise FileExistsError(str(self.path)) from None
            os.replace(self.tmp, self.path)
            return
        self._remove_tmp()

    def abandon(self) -> None:
        """After a write failure: close without fsync and keep what was written (a streaming
        log stays where it is; a forced one still replaces the old file, as asked)."""
        if self.done:
            return
        self.done = True
        with contextlib.suppress(OSError):
            self.file.close()
        if self.tmp is not None:
            try:
                os.replace(self.tmp, self.path)
            except OSError:
                self._remove_tmp()

    def discard(self) -> None:
        if self.done:
            return
        self.done = True
        with contextlib.suppress(OSError):
            self.file.close()
        self._remove_tmp()

    def _remove_tmp(self) -> None:
        if self.tmp is not None:
            with contextlib.suppress(OSError):
                os.unlink(self.tmp)


_WRITE_ERRNOS = {errno.ENOSPC, errno.EFBIG, errno.EIO, errno.EDQUOT, errno.EROFS}


def write_failure(path: str | Path, e: OSError) -> WriteError | None:
    """A WriteError for an OSError that means the file could not be written (disk full,
    file-size limit, I/O error, read-only), else None."""
    if e.errno in _WRITE_ERRNOS:
        return WriteError(f"cannot write {path}: {_why(e)}")
    return None


@contextlib.contextmanager
def open_output(
    path: str | Path, *, force: bool = False, text: bool = False, flag: str | None = None
) -> Iterator[IO[Any]]:
    """Write ``path`` atomically: yields a binary file (``text=True``: UTF-8 text, newlines
    as written); committed when the block ends, discarded if it raises."""
    out = OutputFile(path, force=force, flag=flag)
    f: IO[Any] = out.file
    if text:
        f = io.TextIOWrapper(out.file, encoding="utf-8", newline="")
    try:
        yield f
        if isinstance(f, io.TextIOWrapper):
            f.flush()
            f.detach()
    except OSError as e:
        out.discard()
        err = write_failure(out.path, e)
        if err is None:
            raise
        raise err from None
    except BaseException:
        out.discard()
        raise
    out.commit()


def save_figure(
    fig: Any, path: str | Path, *, force: bool = False, flag: str | None = "--plot"
) -> Path:
    """Save a matplotlib figure atomically, then close it (saved or not); the format is the
    suffix (PLOT_SUFFIXES)."""
    import matplotlib.pyplot as plt  # lazy: matplotlib (~0.5 s), only when a figure is saved

    fmt = Path(path).suffix.lstrip(".").lower() or "png"
    try:
        with open_output(path, force=force, flag=flag) as f:
            fig.savefig(f, format=fmt)
    finally:
        plt.close(fig)
    return Path(path)


def write_output(
    path: str | Path, data: bytes | str, *, force: bool = False, flag: str | None = None
) -> Path:
    """Write ``data`` (str: UTF-8) to ``path`` atomically; see the module doc."""
    with open_output(path, force=force, flag=flag) as f:
        f.write(data.encode("utf-8") if isinstance(data, str) else bytes(data))
    return Path(path)
