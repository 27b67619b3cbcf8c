"""What the runner offers to things that watch a run (cameras, marker trackers).

An observer is started before the first sample and stopped on every exit path. Its
callbacks must never block the control loop: ``on_capture`` is called from the loop and may
only enqueue; ``on_sample`` is called from the log thread (it may lag the loop, never the
other way round). A non-None ``fault()`` aborts the run through the safe state (exit 1).
"""

from __future__ import annotations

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


@dataclass(slots=True)
class RunContext:
    log: Any  # armctl.log.writer.LogWriter (thread-safe register/write)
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
