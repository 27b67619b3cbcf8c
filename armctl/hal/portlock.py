"""One rig, one process: exclusive claims on serial ports and cameras (UUCP lock files).

    claim = claim_port("/dev/ttyACM0")      # PortInUse (exit 2) while another process has it
    ...                                     # open the port, run
    claim.release()                         # also on garbage collection and at exit

A claim is a UUCP-style lock file ``LCK..<name>`` holding the owner's pid as ten ASCII digits
and a newline (the format minicom, picocom and lockdev read and write) in :func:`lock_dir`:
``$ARMCTL_LOCK_DIR`` if set, else the first writable of /run/lock and /var/lock, else the
system temp dir. Besides the file, the owner holds ``flock()`` on it for as long as the claim
lives, and the kernel drops that when the process dies (even ``kill -9``), so a lock file is
stale exactly when its flock is free and its pid is not a running process: a stale lock is
taken over (rewritten in place under the flock; no unlink race between two claimants). A
lock whose pid runs but holds no flock is another program's UUCP lock: in use.

Names: a device path is resolved (``/dev/serial/by-id/...`` names the same lock as the
``/dev/ttyACM0`` it points to) and named relative to /dev with ``/`` as ``_``
(``LCK..ttyACM0``, ``LCK..pts_3``); ``spy://DEVICE`` locks DEVICE; ``socket://HOST:PORT`` and
``rfc2217://HOST:PORT`` lock ``net_HOST_PORT`` (on this machine only); ``loop://`` and other
process-private URLs lock nothing. Cameras lock ``camera-<backend>-<serial>``
(:func:`claim_device`).

Only POSIX systems are locked here; on Windows the OS opens a COM port for one process only.
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
import tempfile
import threading
import time
import weakref
from pathlib import Path

from armctl.errors import InputError

try:
    import fcntl
except ImportError:  # Windows: COM ports are exclusive by the OS
    fcntl = None  # type: ignore[assignment]

LOCK_DIRS = ("/run/lock", "/var/lock")
LOCK_DIR_ENV = "ARMCTL_LOCK_DIR"
PREFIX = "LCK.."
_ATTEMPTS = 20  # rounds of create / take over when other claimants race us

_LOCAL = threading.Lock()
_HELD: dict[str, _LockFile] = {}  # lock file path -> this process's open claim


class PortInUse(InputError):
    """Another process (``pid``; None if unknown) has the port or device: exit 2."""

    def __init__(self, what: str, pid: int | None, field: str | None = "--port") -> None:
        self.what = what
        self.pid = pid
        held = f"(pid {pid})" if pid else "by another program"
        super().__init__(f"{what} is in use {held}", field=field)


def lock_dir() -> Path:
    """Where lock files live: ``$ARMCTL_LOCK_DIR``, else /run/lock or /var/lock if writable,
    else the system temp dir."""
    env = os.environ.get(LOCK_DIR_ENV)
    if env:
        return Path(env)
    for d in LOCK_DIRS:
        if os.path.isdir(d) and os.access(d, os.W_OK | os.X_OK):
            return Path(d)
    return Path(tempfile.gettempdir())


def _safe(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._@+-]", "_", text)


def port_device(port: str) -> str | None:
    """The device path behind ``port`` (itself, or DEVICE in ``spy://DEVICE?...``), else None."""
    if "://" not in port:
        return port
    scheme, rest = port.split("://", 1)
    if scheme.lower() == "spy":
        return port_device(rest.split("?", 1)[0])
    return None


def port_lock_name(port: str) -> str | None:
    """The lock name of ``port`` (``ttyACM0``, ``pts_3``, ``net_127.0.0.1_5000``), or None
    when the port is private to the process (``loop://``)."""
    if "://" in port:
        scheme, rest = port.split("://", 1)
        scheme = scheme.lower()
        target = rest.split("?", 1)[0]
        if scheme == "spy":
            return port_lock_name(target) if target else None
        if scheme in ("socket", "rfc2217"):
            return "net_" + _safe(target.split("/", 1)[0].lower())
        return None
    real = os.path.realpath(port)
    rel = real[len("/dev/") :] if real.startswith("/dev/") else real.lstrip("/")
    return _safe(rel.replace("/", "_"))


def pid_alive(pid: int) -> bool:
    """A running process (not a zombie: a zombie holds no port)."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # another user's process
    with contextlib.suppress(OSError, IndexError):
        stat = Path(f"/proc/{pid}/stat").read_text()
        if stat[stat.rindex(")") + 2] == "Z":
            return False
    return True


def _pid_text() -> bytes:
    return f"{os.getpid():10d}\n".encode("ascii")


def _read_pid(fd: int) -> int | None:
    try:
        text = os.pread(fd, 64, 0).decode("ascii").strip()
        return int(text) if text else None
    except (OSError, ValueError, UnicodeDecodeError):
        return None


def _same_file(fd: int, path: Path) -> bool:
    try:
        a, b = os.fstat(fd), os.stat(path)
    except OSError:
        return False
    return (a.st_dev, a.st_ino) == (b.st_dev, b.st_ino)


class _LockFile:
    """An open, flocked lock file of this process."""

    def __init__(self, path: Path, fd: int) -> None:
        self.path = path
        self.fd: int | None = fd
        self.owner = os.getpid()

    @property
    def held(self) -> bool:
        return self.fd is not None and self.owner == os.getpid()

    def release(self) -> None:
        with _LOCAL:
            fd, self.fd = self.fd, None
            if _HELD.get(str(self.path)) is self:
                del _HELD[str(self.path)]
            if fd is None or self.owner != os.getpid():  # a forked child: the parent's lock
                return
            try:
                if _same_file(fd, self.path):  # nobody replaces it while we hold the flock
                    os.unlink(self.path)
            except OSError:
                pass
            finally:
                os.close(fd)


class Claim:
    """This process's claim on a port or device; :meth:`release` ends it (idempotent). It also
    ends when the claim is garbage-collected and when the interpreter exits."""

    def __init__(self, lock: _LockFile, what: str) -> None:
        self.what = what
        self.path = lock.path
        self._lock = lock
        self._finalizer = weakref.finalize(self, lock.release)

    @property
    def held(self) -> bool:
        return self._lock.held

    def release(self) -> None:
        self._finalizer()

    def __enter__(self) -> Claim:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


def _cannot(what: str, path: Path, e: OSError, field: str | None) -> InputError:
    return InputError(
        f"cannot claim {what}: cannot write the lock file {path} ({e.strerror or e}); set "
        f"{LOCK_DIR_ENV} to a writable directory",
        field=field,
    )


def _create(path: Path) -> int | None:
    """A new lock file at ``path``, already flocked and holding our pid when it appears (a
    hard link of a private temporary file); None if ``path`` exists."""
    assert fcntl is not None
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{threading.get_ident()}")
    fd = os.open(tmp, os.O_RDWR | os.O_CREAT | os.O_TRUNC | os.O_CLOEXEC, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        os.write(fd, _pid_text())
        os.fchmod(fd, 0o644)  # readable by other users' lockers (umask aside)
        os.link(tmp, path)
    except FileExistsError:
        os.close(fd)
        return None
    except BaseException:
        os.close(fd)
        raise
    finally:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
    return fd


def _take_over(path: Path, what: str, field: str | None) -> int | None:
    """The existing lock file at ``path`` if it is stale (now ours, our pid in it); None if it
    vanished or is being taken over meanwhile (try again); PortInUse if its owner runs."""
    assert fcntl is not None
    try:
        fd = os.open(path, os.O_RDWR | os.O_CLOEXEC)
    except FileNotFoundError:
        return None
    ours = False
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as e:
            if e.errno not in (errno.EAGAIN, errno.EWOULDBLOCK, errno.EACCES):
                raise
            pid = _read_pid(fd)
            if pid is not None and pid_alive(pid):
                raise PortInUse(what, pid, field) from None
            time.sleep(0.01)  # a stale lock another claimant (or a holder() probe) has now
            return None
        if not _same_file(fd, path):  # released (unlinked) between our open and flock
            return None
        pid = _read_pid(fd)
        if pid is not None and pid != os.getpid() and pid_alive(pid):
            raise PortInUse(what, pid, field)  # another program's UUCP lock (no flock)
        # stale: its owner died (or our own pid, reused, from an earlier boot or container)
        os.ftruncate(fd, 0)
        os.pwrite(fd, _pid_text(), 0)
        ours = True
        return fd
    finally:
        if not ours:
            os.close(fd)


def claim(name: str, what: str, field: str | None = "--port") -> Claim | None:
    """Claim the lock ``name`` for this process, shown to users as ``what``. PortInUse while
    another process (or another claim of this one) holds it; InputError if no lock file can
    be written. None where nothing is locked (not POSIX)."""
    if fcntl is None:
        return None
    path = lock_dir() / f"{PREFIX}{name}"
    with _LOCAL:
        mine = _HELD.get(str(path))
        if mine is not None and mine.held:
            raise PortInUse(what, os.getpid(), field)
        for _ in range(_ATTEMPTS):
            try:
                fd = _create(path)
                if fd is None:
                    fd = _take_over(path, what, field)
            except PortInUse:
                raise
            except OSError as e:
                raise _cannot(what, path, e, field) from None
            if fd is not None:
                lock = _LockFile(path, fd)
                _HELD[str(path)] = lock
                return Claim(lock, what)
    raise PortInUse(what, None, field)  # the lock kept changing hands: someone is at it


def claim_port(port: str, field: str | None = "--port") -> Claim | None:
    """Claim a serial port (a device path or a pyserial URL, see :func:`port_lock_name`);
    None for ports private to this process."""
    name = port_lock_name(port)
    return None if name is None else claim(name, port, field)


def claim_device(kind: str, ident: str, what: str, field: str | None = None) -> Claim | None:
    """Claim a device that is not a port (``kind`` "camera-basler", ``ident`` its serial)."""
    return claim(_safe(f"{kind}-{ident}"), what, field)


def holder(name: str) -> int | None:
    """The pid in the lock file ``name`` if that lock is held (by a running process), else
    None: what ``PORT is in use (pid N)`` would name."""
    path = lock_dir() / f"{PREFIX}{name}"
    try:
        fd = os.open(path, os.O_RDONLY | os.O_CLOEXEC)
    except OSError:
        return None
    try:
        pid = _read_pid(fd)
        if fcntl is not None:
            try:
                fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
            except OSError:
                return pid  # flocked: a live armctl
            fcntl.flock(fd, fcntl.LOCK_UN)
        return pid if pid is not None and pid_alive(pid) else None
    finally:
        os.close(fd)


def flock_holder(path: str | None) -> int | None:
    """The pid holding a flock() on the file ``path`` (Linux /proc/locks), else None: names
    the process behind pyserial's "Could not exclusively lock port" when it left no lock
    file (another program, or an armctl with another lock dir)."""
    if not path:
        return None
    try:
        st = os.stat(path)
        lines = Path("/proc/locks").read_text().splitlines()
    except OSError:
        return None
    want = f"{os.major(st.st_dev):02x}:{os.minor(st.st_dev):02x}:{st.st_ino}"
    for ln in lines:
        parts = ln.split()
        if "->" in parts:  # a waiter, not a holder
            continue
        if len(parts) >= 6 and parts[1] == "FLOCK" and parts[5] == want:
            with contextlib.suppress(ValueError):
                return int(parts[4])
    return None
