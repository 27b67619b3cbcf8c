"""The run's safety envelope, applied to what a replay will send.

``armctl run`` checks a protocol whole before anything moves (armctl.protocol.compiler):
maximum pressure, slew (ramps and ``set`` jumps), ``max_step_kpa``, the arm's calibrated range,
and it allows time scaling below 1 (a faster run) on the fake backend only. A replay sends
recorded commands instead of a protocol, so it gets the same checks on exactly what it will
send: the replay :class:`~armctl.protocol.schedule.Schedule` built from the log at ``--rate``.

Timing. A log records its run's ``time_scale`` (``armctl run --time-scale``; a replay log
records the one it ran at). Replayed at ``--rate R`` the recorded motion runs at protocol time
scale ``tau = time_scale / R``: the log of a ``--time-scale 0.5`` run replayed at ``--rate 1``
moves twice as fast as its protocol. As for ``run``:

* ``tau < 1`` is allowed on the fake backend only (its simulated regulators run as much
  faster); on every other backend it is an error before anything moves;
* slew is judged at protocol timing: the replayed slew (kPa/s, per sample, per chamber) times
  ``min(tau, 1)``. On a real backend (``tau >= 1``) that is the physical slew itself.

Exemptions are the compiler's: venting (a recorded ``vent`` step) is exempt from slew and step
limits; a one-sample ``set`` jump is accepted up to ``max_step_kpa`` when the protocol set one.
``max_step_kpa`` bounds the change per sample at protocol timing too (times ``min(tau, 1)``),
except a one-sample ``set``, which is one sample at any time scale.
The slew limit is the recorded protocol's ``limits.max_slew_kpa_s``, else the rig file's
``default_max_slew_kpa_s`` (with a warning), so a log never replays without one.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from armctl.errors import InputError
from armctl.protocol.schedule import Schedule

#: Relative tolerance on limits (the compiler's), plus this many kPa per sample of rounding.
REL_TOL = 1e-9
ABS_TOL_KPA = 1e-6


@dataclass(frozen=True)
class Envelope:
    """The limits a replay is checked against, with where each came from."""

    max_pressure_kpa: np.ndarray  # (n_ch,) interlock limit
    max_slew_kpa_s: float
    slew_from: str  # "protocol" | "rig default (FILE)" ...
    max_step_kpa: float | None
    range_lo_kpa: np.ndarray  # the arm's calibrated range (0 is always allowed)
    range_hi_kpa: np.ndarray
    regulator_max_kpa: np.ndarray

    def to_dict(self) -> dict[str, Any]:
        return {
            "max_pressure_kpa": self.max_pressure_kpa.tolist(),
            "max_slew_kpa_s": self.max_slew_kpa_s,
            "max_slew_from": self.slew_from,
            "max_step_kpa": self.max_step_kpa,
            "calibrated_range_kpa": [self.range_lo_kpa.tolist(), self.range_hi_kpa.tolist()],
            "regulator_max_kpa": self.regulator_max_kpa.tolist(),
        }


@dataclass(frozen=True)
class Violation:
    sample: int  # replay sample (0-based)
    t_s: float  # replay time of that sample
    channel: int
    what: str  # one line, without the sample/chamber prefix


def protocol_time_scale(recorded_time_scale: float, speed: float) -> float:
    """``tau``: the replayed motion's time scale relative to its protocol (see module doc)."""
    return float(recorded_time_scale) / float(speed)


def check_time_scale(
    tau: float, backend: str, recorded_time_scale: float, speed: float, min_rate: float
) -> None:
    """The run's rule: faster than protocol time only on the fake backend (``min_rate``: the
    slowest ``--rate`` there is, for the advice)."""
    if tau < 1.0 - REL_TOL and backend != "fake":
        rec = (
            f"the log was recorded at time scale {recorded_time_scale:g} (--time-scale) and "
            if recorded_time_scale != 1.0
            else ""
        )
        fix = (
            f"use --rate {recorded_time_scale:g} or lower"
            if recorded_time_scale >= min_rate
            else f"no --rate is slow enough (the lowest is {min_rate:g}): replay it on the "
            "fake backend"
        )
        raise InputError(
            f"{rec}--rate {speed:g} replays it at time scale {tau:g}, {1 / tau:.3g}x faster "
            f"than its protocol: only allowed on the fake backend, not {backend!r} (real "
            f"regulators and the slew limits run in real time); {fix}",
            field="--rate",
        )


def slew_per_segment(schedule: Schedule) -> np.ndarray:
    """(n_segments, n_ch) per-sample slew (kPa/s at the schedule's rate) of every segment."""
    if not schedule.segments:
        return np.zeros((0, schedule.n_channels))
    d = np.stack([np.abs(s.end_kpa - s.start_kpa) / max(1, s.n_samples) for s in schedule.segments])
    return d * float(schedule.rate_hz)


def peak_slew(schedule: Schedule, exempt_jumps: bool = False) -> np.ndarray:
    """(n_ch,) the largest replayed slew per chamber (kPa/s) of what the slew limit judges:
    venting left out, and one-sample ``set`` jumps too when ``exempt_jumps`` (a protocol with
    ``max_step_kpa``, which bounds them instead)."""
    sl = slew_per_segment(schedule)
    if len(sl):
        keep = np.array(
            [
                s.kind != "vent" and not (exempt_jumps and s.kind == "set" and s.n_samples == 1)
                for s in schedule.segments
            ]
        )
        sl = sl[keep]
    return sl.max(axis=0) if len(sl) else np.zeros(schedule.n_channels)


def first_violation(schedule: Schedule, env: Envelope, tau: float) -> Violation | None:
    """The first replayed sample outside ``env`` (None if every sample is inside).

    Vectorized over segments: a replay of a closed-loop run has a segment per sample."""
    segs = schedule.segments
    if not segs:
        return None
    rate = float(schedule.rate_hz)
    judge = min(float(tau), 1.0)  # slew at protocol timing (see the module doc)
    n = np.array([max(1, s.n_samples) for s in segs], dtype=np.int64)
    first = np.concatenate([[0], np.cumsum(n)[:-1]])
    end = np.stack([s.end_kpa for s in segs]).astype(float)
    step = np.abs(end - np.stack([s.start_kpa for s in segs])) / n[:, None]
    kinds = np.array([s.kind for s in segs])
    moving = (kinds != "vent")[:, None] & (step > ABS_TOL_KPA)
    jump = ((kinds == "set") & (n == 1))[:, None]
    last = first + n - 1
    lo, hi = env.range_lo_kpa[None, :], env.range_hi_kpa[None, :]
    tol = env.max_slew_kpa_s * REL_TOL + ABS_TOL_KPA * rate
    checks: list[tuple[np.ndarray, np.ndarray, Any]] = [
        (
            end > env.max_pressure_kpa[None, :] * (1 + REL_TOL),
            last,
            lambda i, c: f"commanded {end[i, c]:g} kPa, above the recorded limit "
            f"{env.max_pressure_kpa[c]:g} kPa",
        ),
        (
            end > env.regulator_max_kpa[None, :] * (1 + REL_TOL),
            last,
            lambda i, c: f"commanded {end[i, c]:g} kPa, above the regulator's range "
            f"{env.regulator_max_kpa[c]:g} kPa",
        ),
        (
            (end != 0.0) & ((end < lo - 1e-9) | (end > hi + 1e-9)),
            last,
            lambda i, c: f"commanded {end[i, c]:g} kPa, outside the arm's calibrated range "
            f"{env.range_lo_kpa[c]:g}..{env.range_hi_kpa[c]:g} kPa",
        ),
    ]
    if env.max_step_kpa is not None:
        # per sample at protocol timing, as the compiler checks it; a one-sample set is one
        # sample at any time scale
        mx = env.max_step_kpa
        nominal = np.where(jump, step, step * judge)
        checks.append(
            (
                moving & (nominal > mx + ABS_TOL_KPA),
                first,
                lambda i, c: f"changes by {step[i, c]:g} kPa in one sample"
                + ("" if jump[i, 0] or judge == 1.0 else f" ({nominal[i, c]:g} at protocol timing)")
                + f", above limits.max_step_kpa ({mx:g} kPa)",
            )
        )
    # the compiler's rule: with max_step_kpa, set jumps up to it are accepted whatever the slew
    slew_checked = moving & ~(jump & (env.max_step_kpa is not None))
    checks.append(
        (
            slew_checked & (step * rate * judge > env.max_slew_kpa_s + tol),
            first,
            lambda i, c: _slew_text(step[i, c] * rate, judge, int(n[i]), env),
        )
    )
    best: Violation | None = None
    for mask, at, text in checks:
        rows = np.flatnonzero(mask.any(axis=1))
        if not rows.size:
            continue
        i = int(rows[0])
        c = int(np.flatnonzero(mask[i])[0])
        k = int(at[i])
        if best is None or k < best.sample:
            best = Violation(k, k / rate, c, text(i, c))
    return best


def _slew_text(slew: float, judge: float, n: int, env: Envelope) -> str:
    at = "" if judge == 1.0 else f" ({slew * judge:g} kPa/s at protocol timing)"
    how = "a jump in one sample" if n == 1 else f"over {n} samples"
    return (
        f"slews at {slew:g} kPa/s ({how}){at}, above the slew limit "
        f"{env.max_slew_kpa_s:g} kPa/s ({env.slew_from})"
    )
