"""What the runner offers to things that watch a run (cameras, marker trackers).

An observer is started before the first sample and stopped on every exit path. Its
callbacks must never block the control loop: ``on_capture`` is called from the loop and may
only enqueue; ``on_sample`` is called from the log thread (it may lag the loop, never the
other way round). A non-None ``fault()`` aborts the run through the safe state (exit 1).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np


@dataclass(slots=True)
class RunClock:
    """Maps host monotonic ns to wall-clock (epoch) ns, anchored once at run start."""

    mono0_ns: int
    wall0_ns: int

    def wall_ns(self, mono_ns: int) -> int:
        return self.wall0_ns + (mono_ns - self.mono0_ns)


@runtime_checkable
class RunLog(Protocol):
    """What a run writes to (:class:`armctl.log.writer.LogWriter`; thread-safe register and
    write). The runner checks it once, before the run, and owns it from then on."""

    path: Path

    def register(
        self,
        topic: str,
        schema_name: str,
        schema: dict[str, Any] | None = None,
        metadata: dict[str, str] | None = None,
    ) -> int: ...

    def write(
        self, topic: str, obj: Any, log_time_ns: int, publish_time_ns: int | None = None
    ) -> None: ...

    def register_layout(
        self, topic: str, layout: Any, metadata: dict[str, str] | None = None
    ) -> int: ...  # a binary topic (armctl.log.cdr.Layout), log format 2

    def write_encoded(
        self, topic: str, data: bytes, log_time_ns: int, publish_time_ns: int | None = None
    ) -> None: ...

    def attach(
        self, name: str, data: bytes, media_type: str, log_time_ns: int | None = None
    ) -> None: ...

    def metadata(self, name: str, values: dict[str, Any]) -> None: ...

    def close(self, status: dict[str, Any] | None = None) -> None: ...


@runtime_checkable
class ReportsWriteFailure(Protocol):
    """A log whose write failures are sticky (disk full, file-size limit): ``failure`` is None
    until one happened. The loop checks it every sample and stops the run (exit 1)."""

    failure: Any


@runtime_checkable
class MarkerSource(Protocol):
    """A tracker that hands its measurements to a closed loop as they are logged:
    ``fn(t_mono_ns, sample, names, positions (n_markers, 3) mm, NaN = not seen)``."""

    def add_listener(self, fn: Callable[[int, int, list[str], np.ndarray], None]) -> None: ...


@dataclass(slots=True)
class RunContext:
    log: RunLog  # armctl.log.writer.LogWriter (thread-safe register/write)
    run_dir: Path  # folder for files that belong to this run (images, ...)
    clock: RunClock
    rate_hz: float
    arm: Any  # armctl.model.Arm
    schedule: Any  # armctl.protocol.schedule.Schedule
    options: dict[str, Any] = field(default_factory=dict)


@runtime_checkable
class Observer(Protocol):
    name: str

    def start(self, ctx: RunContext) -> None: ...

    def on_capture(self, mono_ns: int, sample: int, label: str, tags: dict[str, Any]) -> None: ...

    def on_sample(
        self, mono_ns: int, sample: int, command_kpa: np.ndarray, measured_kpa: np.ndarray
    ) -> None: ...

    def fault(self) -> str | None: ...

    def stop(self) -> None: ...


def not_an_observer(obj: Any) -> str:
    """Why ``obj`` is refused as a run observer: the members of :class:`Observer` it lacks
    (said once, at set-up, instead of failing mid-run)."""
    members = ("name", "start", "on_capture", "on_sample", "fault", "stop")
    missing = [m for m in members if m not in dir(obj)]
    return (f"{type(obj).__name__} is not a run observer (armctl.runner.observers.Observer): "
            f"it has no {', '.join(missing) or 'matching members'}")
