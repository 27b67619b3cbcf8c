"""One run session: what ``run``, ``goto`` and ``replay`` share around the run loop.

    with RunSession(out, given=opts.out is not None, force=opts.force, backend=backend,
                    observers=observers, live=live) as session:
        session.attach_file("rig", rig_path)
        result = session.run(schedule, arm=arm, run_meta=meta)

The session owns, from ``__enter__`` until :meth:`RunSession.run` hands them to
:func:`armctl.runner.engine.run_schedule` (which then owns them and always finishes them):

- the output path rule: a given ``--out`` follows :mod:`armctl.outputs` (``--force``), a
  default name another run took meanwhile moves on to ``-2``, ``-3``... (collision-safe);
- the log, its attachments and metadata;
- the observers (cameras, trackers, closed loops): released on every path, also those never
  started (they may hold devices made at set-up);
- the live server (``--live``), when there is one: attached to the log once it is open,
  stopped on every exit;
- the rule "invalid input -> no file left": an InputError before anything moved (in set-up,
  or from the run before its first exchange) removes the log it created.

Also here, shared by the commands before a session starts: :func:`check_out` (the log path
and its frame folder), :func:`check_time_scale` and :func:`make_run_observers` (cameras,
``--stereo`` and the tracker, wired through the camera and tracker registries).
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Sequence
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

from armctl.cameras.base import FrameSource
from armctl.errors import ArmctlError, InputError
from armctl.log.writer import LogWriter
from armctl.outputs import check_output
from armctl.runner.engine import run_schedule
from armctl.runner.observers import Observer, RunLog
from armctl.runner.result import RunResult
from armctl.runner.setup import _candidates
from armctl.trackers import make_frame_tracker, make_tracker

if TYPE_CHECKING:
    from armctl.hal.base import PressureBackend
    from armctl.protocol.cameras import CameraSetup
    from armctl.protocol.schedule import Schedule


@runtime_checkable
class LiveServer(Protocol):
    """The ``--live`` server (:mod:`armctl.live`): started by the CLI before the session (a
    port in use is invalid input, before any file exists)."""

    def attach(self, log: Any) -> None:
        """Follow ``log`` (a LogWriter) from now on."""

    def stop(self) -> None:
        """Stop serving. Never raises."""


def check_out(out: Path, force: bool, cameras: bool = False) -> Path:
    """The log path (and, with cameras, its frame folder) follows armctl.outputs' rule."""
    check_output(out, "--out", force=force, suffix=".mcap")
    frames = out.with_suffix("") / "cameras"
    if cameras and not force and frames.exists():
        raise InputError(
            f"frame folder {frames} already exists (use --force to write into it)",
            field="--out",
        )
    return out


def check_time_scale(time_scale: Any, backend: str) -> float:
    """``--time-scale`` above 0; below 1 (faster than real time) only on the fake rig."""
    try:
        ts = float(time_scale)
    except (TypeError, ValueError):
        raise InputError(f"must be a number, got {time_scale!r}", field="--time-scale") from None
    if not ts > 0 or ts == float("inf"):
        raise InputError(f"must be above 0, got {time_scale!r}", field="--time-scale")
    if ts < 1 and backend != "fake":
        raise InputError(
            f"--time-scale {ts:g} speeds the protocol up: only allowed on the fake "
            f"backend, not {backend!r} (real regulators and the slew limits run in real time)",
            field="--time-scale",
        )
    return ts


def open_log_writer(out: Path, given: bool, force: bool = False) -> tuple[Any, Path]:
    """(LogWriter, its path). A given ``--out`` follows the output rule (``force``); a default
    name that another run created meanwhile (same millisecond) moves on to ``-2``, ``-3``..."""
    if given:
        return LogWriter(out, force=force), out
    for path in _candidates(out):
        if os.path.lexists(path):
            continue
        try:
            return LogWriter(path), path
        except InputError:
            if os.path.lexists(path):  # taken between the check and the exclusive create
                continue
            raise
    raise InputError(f"no free log name like {out} (999 taken)", field="--out")


def rig_file(rig: Any) -> tuple[str, bytes] | None:
    """(attachment name, bytes) of the rig file a run used (the built-in one if none)."""
    src = str(getattr(rig, "source", "") or "")
    if src and src != "built-in" and Path(src).is_file():
        return Path(src).name, Path(src).read_bytes()
    with contextlib.suppress(Exception):
        from importlib import resources  # lazy: the built-in rig file, only when it is attached

        # lazy: the rig file's schema (pydantic), only for the built-in rig
        from armctl.hal.rig import BUILTIN_RIG

        return BUILTIN_RIG, resources.files("armctl").joinpath("data", BUILTIN_RIG).read_bytes()
    return None


def release(observers: Sequence[Any]) -> None:
    """Stop observers made for a run that will not start (never raises)."""
    for obs in reversed(list(observers)):
        with contextlib.suppress(Exception):
            obs.stop()


def make_run_observers(
    cameras: CameraSetup,
    tracker: str,
    *,
    true_arm: str | Path | None = None,
    stereo: str | Path | None = None,
) -> list[Any]:
    """The observers of a run: the camera observer (``cameras``), the ``--stereo`` tracker
    fed by its frames (measuring live with ``--tracker stereo``, else logging the stereo
    calibrations) and the marker tracker, each made through its registry. InputError (and
    nothing left holding a device) on any problem."""
    observers: list[Any] = []
    if cameras.enabled:
        try:
            # lazy: the cameras, only when the run has some
            from armctl.cameras import make_observer
        except ImportError as e:
            raise InputError(
                f"cameras are not available in this build ({e})", field="--cameras"
            ) from None
        obs = make_observer(cameras.backend, cameras.config, dict(cameras.options))
        if obs is not None:
            observers.append(obs)
            obs.true_arm_path = true_arm
    try:
        if stereo is None and tracker == "stereo":
            raise InputError("--tracker stereo needs --stereo stereo.yaml", field="--stereo")
        if stereo is not None:
            frames = next((o for o in observers if isinstance(o, FrameSource)), None)
            if frames is None:
                raise InputError("--stereo needs cameras (--cameras fake|basler)", field="--stereo")
            observers.append(make_frame_tracker(stereo, frames, live=tracker == "stereo"))
        if tracker == "none" and true_arm is not None:
            raise InputError("--true-arm needs --tracker fake", field="--true-arm")
        if tracker not in ("none", "stereo"):
            obs = make_tracker(tracker, true_arm)
            if obs is not None:
                observers.append(obs)
    except BaseException:
        release(observers)  # a camera observer made above may hold devices
        raise
    return observers


class RunSession:
    """The log, observers, backend and live server of one run, from set-up to the end."""

    def __init__(
        self,
        out: Path,
        *,
        given: bool,
        force: bool,
        backend: PressureBackend,
        observers: Sequence[Observer] = (),
        live: LiveServer | None = None,
    ) -> None:
        self.out = Path(out)
        self.given = given
        self.force = force
        self.backend = backend
        self.observers = list(observers)
        self.live = live
        self.log: RunLog | None = None
        self._handed = False  # run_schedule owns backend, log and observers from then on

    @property
    def run_dir(self) -> Path:
        """The folder of the run's other files (camera frames): the log's path without .mcap."""
        return self.out.with_suffix("")

    # ------------------------------------------------------------------ set-up
    def __enter__(self) -> RunSession:
        try:
            self.log, self.out = open_log_writer(self.out, self.given, self.force)
        except (OSError, ArmctlError) as e:
            self._release()
            if isinstance(e, ArmctlError):
                raise
            raise InputError(f"cannot write {self.out}: {e.strerror or e}", field="--out") from None
        if self.live is not None:
            try:
                self.live.attach(self.log)
            except BaseException as e:
                self._abandon(e)
                raise
        return self

    def attach(self, name: str, data: bytes, media_type: str = "application/yaml") -> None:
        assert self.log is not None, "attach inside the session"
        self.log.attach(name, data, media_type)

    def attach_file(self, folder: str, path: str | Path | None) -> None:
        """Attach a file as ``folder/<its name>`` (nothing when ``path`` is None or missing)."""
        if path is not None and Path(path).is_file():
            self.attach(f"{folder}/{Path(path).name}", Path(path).read_bytes())

    # ------------------------------------------------------------------ the run
    def run(self, schedule: Schedule, *, arm: Any, **kwargs: Any) -> RunResult:
        """Run ``schedule`` (keywords: :func:`armctl.runner.engine.run_schedule`'s). Run-time
        faults are in the result; an InputError (nothing moved) leaves no log behind."""
        assert self.log is not None, "run inside the session"
        self._handed = True
        kwargs.setdefault("run_dir", self.run_dir)
        try:
            result = run_schedule(
                schedule, self.backend, arm=arm, log=self.log, observers=self.observers, **kwargs
            )
        except InputError:
            self._discard()
            raise
        result.log_path = str(self.out)
        return result

    # ------------------------------------------------------------------ the end
    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        try:
            if not self._handed and self.log is not None:  # set-up failed before any motion
                self._abandon(exc)
        finally:
            if self.live is not None:
                with contextlib.suppress(Exception):
                    self.live.stop()

    def _abandon(self, exc: BaseException | None) -> None:
        self._handed = True
        why = "the session ended before the run" if exc is None else str(exc)
        if self.log is not None:
            with contextlib.suppress(Exception):
                status = {"exit_code": "1", "reason": f"setup failed before any motion: {why}"}
                self.log.close(status)
        self._release()
        if isinstance(exc, InputError):
            self._discard()

    def _release(self) -> None:
        release(self.observers)
        with contextlib.suppress(Exception):
            self.backend.close()
        if self.log is None and self.live is not None:
            with contextlib.suppress(Exception):
                self.live.stop()
            self.live = None

    def _discard(self) -> None:
        """No log of a run that never was (invalid input, nothing moved)."""
        with contextlib.suppress(OSError):
            self.out.unlink()
