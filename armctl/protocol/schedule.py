"""The compiled form of a protocol: what the runner executes, sample by sample.

A protocol (YAML) compiles to a :class:`Schedule`: a flat list of :class:`Segment`s at one
sample rate. Within a segment the command moves linearly from ``start_kpa`` to ``end_kpa``
over ``n_samples`` samples (sample k of n commands ``start + (end - start) * (k + 1) / n``, so
the last sample reaches ``end_kpa``); holds have ``start == end``. A settle-hold may end
early: once every channel's *filtered* error (measured minus command, through a first-order
low-pass filter whose time constant is ``settle_filter_samples`` samples, i.e.
:data:`SETTLE_FILTER_S` times the time scale in seconds) is within ``settle_tol_kpa`` for
``settle_min_samples`` consecutive samples; ``n_samples`` is then its timeout. The filter's
time constant and the window are both fixed in seconds, so settling means the same at every
sample rate: per-sample monitor noise averages out instead of breaking a streak that is ten
times longer, in samples, at 1 kHz than at 100 Hz.

A *live* segment (``live`` set, e.g. a closed-loop ``goto``) takes its command from an object
instead: the loop calls ``live.command(k, last_kpa)`` every sample (``k`` the sample index,
``last_kpa`` the previous command; it must return a new array, cheap and never blocking) and
ends the segment as soon as ``live.done`` is true; ``n_samples`` is its timeout (reaching it
first aborts the run). The object is updated from elsewhere (the log thread, by a tracker).

The schedule is plain data: summaries, limit checks and dry runs read it without hardware.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

# Time constant (s, at time scale 1) of the low-pass filter a settle-hold judges the error
# through: well above the monitor's per-sample noise, well below the ITV regulators' ~0.15 s.
SETTLE_FILTER_S = 0.05


@dataclass(frozen=True, slots=True)
class Segment:
    step_index: int  # index of the protocol step (in the flattened step list) it comes from
    kind: str  # "set" | "ramp" | "hold" | "settle" | "capture" | "vent"
    label: str  # human-readable, e.g. "sweep s1c2 60 kPa rep 3/5"
    start_kpa: np.ndarray  # (n_channels,) command at the segment's start (before sample 0)
    end_kpa: np.ndarray  # (n_channels,) command reached at its last sample
    n_samples: int  # length in samples (the timeout, for a settle-hold); >= 1
    settle_tol_kpa: float | None = None
    settle_min_samples: int = 0
    settle_filter_samples: float = 0.0  # settle filter time constant in samples (0: unfiltered)
    capture: bool = False  # a capture mark at the segment's first sample
    tags: dict[str, Any] = field(default_factory=dict)  # level_kpa, repetition, chambers, ...
    live: Any = field(default=None, compare=False)  # a LiveSetpoint (see the module docstring)
    # per-channel bounds of the segment, so rounding never commands outside [start, end]
    _lo: np.ndarray = field(init=False, repr=False, compare=False)
    _hi: np.ndarray = field(init=False, repr=False, compare=False)
    _delta: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        start = np.asarray(self.start_kpa, dtype=float)
        end = np.asarray(self.end_kpa, dtype=float)
        object.__setattr__(self, "_delta", end - start)
        object.__setattr__(self, "_lo", np.minimum(start, end))
        object.__setattr__(self, "_hi", np.maximum(start, end))

    def command(self, k: int) -> np.ndarray:
        """Command (kPa) at sample ``k`` (0-based) of this segment. The last sample is exactly
        ``end_kpa`` and no sample leaves [start, end] by floating-point rounding (a ramp to the
        top of the calibrated range must not ask the model for 80.00000000000001 kPa)."""
        if self.n_samples <= 0 or k + 1 >= self.n_samples:
            return self.end_kpa
        c = self._delta * ((k + 1) / self.n_samples)
        c += self.start_kpa
        np.maximum(c, self._lo, out=c)
        return np.minimum(c, self._hi, out=c)


@dataclass(frozen=True, slots=True)
class Schedule:
    name: str
    rate_hz: float
    n_channels: int
    segments: tuple[Segment, ...]
    max_pressure_kpa: np.ndarray  # (n_channels,) interlock limit on measured pressure
    max_slew_kpa_s: float | None = None
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def max_samples(self) -> int:
        return sum(s.n_samples for s in self.segments)

    @property
    def max_duration_s(self) -> float:
        return self.max_samples / self.rate_hz
