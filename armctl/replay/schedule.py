"""Rebuild a :class:`Schedule` from a log's recorded ``/pressure/command`` samples.

The recorded commands are compressed losslessly into segments: a run of samples whose
per-sample change is constant (within ``tol_kpa``) is one linear segment (a hold if the change
is zero), split wherever the recorded protocol step changes or a capture mark was recorded, so
the replay's ``/protocol/step`` and ``/protocol/capture`` carry the original step indices,
labels and tags (analysis of a replay log groups by level like the original).

Timing: recorded sample k is replayed as sample k - first at ``rate * speed`` Hz, with the
runner's absolute deadlines. Samples missing from the recording (a truncated chunk, or samples
the original run missed) are filled by holding the previous command, so the replay keeps the
recorded wall-clock timing, and interpolated linearly between the recorded commands on either
side (holding, then jumping, would break the slew limit the run kept); they are counted in
``gaps``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from armctl.errors import InputError
from armctl.protocol.schedule import Schedule, Segment


@dataclass
class Recorded:
    """Recorded commands as arrays, sorted by sample, duplicates removed."""

    sample: np.ndarray  # (n,) int64
    t_mono_ns: np.ndarray  # (n,) int64
    step_index: np.ndarray  # (n,) int64
    kpa: np.ndarray  # (n, n_ch)
    step_samples: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    steps: list[dict[str, Any]] = field(default_factory=list)  # ProtocolStep per step_samples
    capture_samples: dict[int, dict[str, Any]] = field(default_factory=dict)  # sample -> Capture

    @property
    def n_channels(self) -> int:
        return int(self.kpa.shape[1])


def dense(
    rec: Recorded, first: int, last: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """Commands, step indices and the recorded sample each replayed sample stands for, for
    every sample first..last (inclusive), and the number of gaps filled.

    A gap (samples the run missed, a truncated chunk) is filled by interpolating linearly
    between the recorded commands on either side (from 0 kPa before the first one: the run
    started vented), never by holding and then jumping, which would exceed the slew limit
    the run kept. A gap sample belongs to the next recorded sample's step: the run sent that
    change at that sample (a vent stays exempt, a ramp keeps its slope). Before a recorded
    ``set`` step the gap holds the previous command, so the set stays a one-sample jump."""
    want = np.arange(first, last + 1)
    nxt = np.minimum(np.searchsorted(rec.sample, want, side="left"), len(rec.sample) - 1)
    present = rec.sample[nxt] == want
    eff = rec.sample[nxt].astype(np.int64)
    steps = rec.step_index[nxt].copy()
    kpa = rec.kpa[nxt].copy()
    gap = ~present
    if gap.any():
        xs = np.concatenate([[-1.0], rec.sample.astype(np.float64)])
        for c in range(rec.kpa.shape[1]):
            ys = np.concatenate([[0.0], rec.kpa[:, c]])
            kpa[gap, c] = np.interp(want[gap], xs, ys)
        ri = np.searchsorted(rec.step_samples, eff, side="right") - 1
        kinds = np.array([str(s.get("kind") or "") for s in rec.steps] + [""])
        before_set = gap & (kinds[np.where(ri >= 0, ri, len(rec.steps))] == "set")
        if before_set.any():
            prev = np.searchsorted(rec.sample, want[before_set], side="right") - 1
            held = np.where((prev >= 0)[:, None], rec.kpa[np.maximum(prev, 0)], 0.0)
            kpa[before_set] = held
    return kpa, steps, eff, int(gap.sum())


def build_segments(
    kpa: np.ndarray,
    steps: np.ndarray,
    prev_kpa: np.ndarray,
    first_sample: int,
    rec: Recorded,
    tol_kpa: float = 1e-6,
    eff: np.ndarray | None = None,
) -> list[Segment]:
    """Lossless piecewise-linear segments for the dense command array ``kpa`` (n, n_ch).

    Breaks where the per-sample change changes, where the recorded step index changes,
    where a recorded ``/protocol/step`` started and at recorded capture marks.
    """
    n = len(kpa)
    if n == 0:
        return []
    full = np.vstack([prev_kpa[None, :], kpa])
    delta = np.diff(full, axis=0)  # (n, n_ch): change into each sample
    brk = np.zeros(n, dtype=bool)
    brk[0] = True
    brk[1:] |= (np.abs(delta[1:] - delta[:-1]) > tol_kpa).any(axis=1)
    brk[1:] |= steps[1:] != steps[:-1]
    # the recorded /protocol/step each sample belongs to (``eff``: a gap sample's is the
    # next recorded sample's, see dense)
    at = np.arange(first_sample, first_sample + n) if eff is None else eff
    ri_all = np.searchsorted(rec.step_samples, at, side="right") - 1
    brk[1:] |= ri_all[1:] != ri_all[:-1]
    cap = np.zeros(n, dtype=bool)
    for cs in rec.capture_samples:
        if 0 <= cs - first_sample < n:
            cap[cs - first_sample] = True
    brk |= cap
    starts = np.flatnonzero(brk)
    ends = np.append(starts[1:], n)
    moving_all = (np.abs(kpa[ends - 1] - full[starts]) > tol_kpa).any(axis=1).tolist()
    rec_i = ri_all[starts].tolist()
    info: dict[int, tuple[str, str, dict[str, Any]]] = {}  # recorded step -> kind, label, tags
    out: list[Segment] = []
    step_l = steps[starts].tolist()
    cap_l = cap[starts].tolist()
    for a, b, moving, ri, si, is_cap in zip(
        starts.tolist(), ends.tolist(), moving_all, rec_i, step_l, cap_l, strict=True
    ):
        if ri not in info:
            st = rec.steps[ri] if ri >= 0 else {}
            info[ri] = (
                str(st.get("kind") or ""),
                str(st.get("label") or ""),
                {k: v for k, v in (st.get("tags") or {}).items() if k != "segment_index"},
            )
        rk, label, tags = info[ri]
        label = label or f"step {si}"
        if moving:
            kind = (
                "set"
                if b - a == 1 and rk not in ("ramp", "vent")
                else (rk if rk in ("ramp", "vent", "set") else "ramp")
            )
        else:
            kind = "capture" if is_cap else ("hold" if rk in ("", "settle", "ramp", "set") else rk)
        c = rec.capture_samples.get(first_sample + a) if is_cap else None
        if c is not None:
            tags = {**tags, **(c.get("tags") or {})}
            label = str(c.get("label") or label)
        out.append(
            Segment(
                step_index=si,
                kind=kind,
                label=label,
                start_kpa=full[a],
                end_kpa=kpa[b - 1],
                n_samples=b - a,
                capture=is_cap,
                tags=tags,
            )
        )
    return out


def ramp_segment(
    frm: np.ndarray, to: np.ndarray, rate_hz: float, max_slew: float | None, label: str
) -> Segment | None:
    """A linear move respecting ``max_slew`` (kPa/s), or None if no move is needed."""
    d = float(np.max(np.abs(to - frm))) if len(to) else 0.0
    if d <= 1e-9 or max_slew is None:
        return None
    n = max(1, int(np.ceil(d / max_slew * rate_hz - 1e-9)))
    return Segment(
        step_index=-1,
        kind="ramp",
        label=label,
        start_kpa=np.array(frm, float),
        end_kpa=np.array(to, float),
        n_samples=n,
        tags={"replay": "ramp-in"},
    )


def schedule_from_recorded(
    rec: Recorded,
    *,
    rate_hz: float,
    speed: float = 1.0,
    start_s: float | None = None,
    end_s: float | None = None,
    loop: int = 1,
    max_pressure_kpa: np.ndarray,
    max_slew_kpa_s: float | None = None,
    name: str = "replay",
) -> tuple[Schedule, dict[str, Any]]:
    """The replay schedule and facts about it (samples, gaps, window)."""
    s0 = min(0, int(rec.sample[0]))  # a run's samples count from 0, even if it missed sample 0
    s_last = int(rec.sample[-1])
    first = s0 if start_s is None else max(s0, s0 + int(np.ceil(start_s * rate_hz - 1e-9)))
    last = s_last if end_s is None else min(s_last, s0 + int(np.ceil(end_s * rate_hz - 1e-9)) - 1)
    if last < first:
        a = "the log's start" if start_s is None else f"--start {start_s:g} s"
        b = "the log's end" if end_s is None else f"--end {end_s:g} s"
        raise InputError(
            f"no recorded samples between {a} and {b} "
            f"(the log has {(s_last - s0 + 1) / rate_hz:.3f} s)",
            field="--start",
        )
    kpa, steps, eff, gaps = dense(rec, first, last)
    before = np.searchsorted(rec.sample, first) - 1
    zero = np.zeros(rec.n_channels)
    prev = rec.kpa[before] if (before >= 0 and first > s0) else zero
    out_rate = rate_hz * speed
    body = build_segments(kpa, steps, prev, first, rec, eff=eff)
    segments: list[Segment] = []
    ramp_in = 0
    for i in range(max(1, loop)):
        cur = zero if i == 0 else kpa[-1]
        target = prev
        # the arm starts vented (and each loop restarts from the last command): ramp to the
        # first command's predecessor when a slew limit says a jump is not allowed
        r = ramp_segment(cur, target, out_rate, max_slew_kpa_s, f"replay ramp-in (loop {i + 1})")
        if r is not None:
            segments.append(r)
            ramp_in += r.n_samples
        elif i > 0 and float(np.max(np.abs(cur - target))) > 1e-9:
            pass  # no slew limit: the next segment starts from `prev`, a jump like a set step
        segments.extend(body)
    sched = Schedule(
        name=name,
        rate_hz=out_rate,
        n_channels=rec.n_channels,
        segments=tuple(segments),
        max_pressure_kpa=np.asarray(max_pressure_kpa, dtype=float),
        max_slew_kpa_s=max_slew_kpa_s,
        meta={"replay": True},
    )
    facts = {
        "first_sample": first,
        "last_sample": last,
        "samples_per_loop": last - first + 1,
        "loops": max(1, loop),
        "gaps_filled": gaps,
        "ramp_in_samples": ramp_in,
        "segments": len(segments),
        "recorded_rate_hz": rate_hz,
        "replay_rate_hz": out_rate,
    }
    return sched, facts


def max_slew_of(schedule: Schedule) -> float:
    """Largest per-sample command change in kPa/s over the schedule, jumps included."""
    worst = 0.0
    for s in schedule.segments:
        d = float(np.max(np.abs(s.end_kpa - s.start_kpa))) / max(1, s.n_samples)
        worst = max(worst, d * schedule.rate_hz)
    return worst
