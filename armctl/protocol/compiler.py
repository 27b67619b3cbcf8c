"""Compiling a protocol into a :class:`~armctl.protocol.schedule.Schedule` and checking it whole.

Compilation flattens the protocol (repeats unrolled, every sweep point its own step) into
*drafts* at the protocol's nominal timing, checks every draft against the limits, the arm's
calibrated range and the regulators' range, and only then scales durations by ``time_scale``
into sample counts. Every draft remembers the YAML field that produced it, so an error names
the offending step's file, line and field.

Rules (docs/protocols.md has the long form):

* Chambers start at 0 kPa. Pressures change linearly inside a segment; a ``set`` is a jump
  executed in one sample.
* ``limits.max_slew_kpa_s`` bounds every change except venting: a ramp's slope
  (change / its nominal duration, after rounding to whole samples) and a ``set`` jump, which
  counts as a ramp over one sample period (change x rate_hz). A protocol without it gets the
  rig file's ``default_max_slew_kpa_s`` (and a warning saying so). ``limits.max_step_kpa``
  bounds the change between two consecutive samples; with it, ``set`` jumps up to
  max_step_kpa are accepted whatever the slew limit. Nothing is ever clamped or slowed down
  silently: a violation is an error.
* ``vent`` (and a sweep's vent phase) is exempt from slew and step limits: 0 kPa is the safe
  state the runner also commands on every exit.
* Durations are rounded to the nearest whole sample at ``rate_hz``; at nominal timing a
  duration shorter than one sample is an error. ``time_scale`` multiplies every duration
  afterwards (minimum one sample per segment); limits are checked at nominal timing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from armctl.errors import InputError
from armctl.hal.rig import check_channels, load_rig
from armctl.model import load_arm
from armctl.protocol import chambers as ch
from armctl.protocol import limits
from armctl.protocol.drafts import Draft, StepInfo, n_samples
from armctl.protocol.models import (
    MAX_RATE_HZ,
    CaptureStep,
    GotoStep,
    HoldStep,
    PathStep,
    RampStep,
    RepeatStep,
    SetStep,
    Step,
    SweepStep,
    VentStep,
)
from armctl.protocol.protocol_file import ProtocolFile
from armctl.protocol.schedule import SETTLE_FILTER_S, Schedule, Segment
from armctl.protocol.sweep import compile_sweep
from armctl.yamlio import Loc, _fmt_loc

__all__ = ["Compiled", "StepCompiler", "StepInfo", "compile_protocol"]

#: Upper bound on the compiled schedule's length (memory: about 2 kB per segment).
MAX_SEGMENTS = 100_000


@dataclass
class Compiled:
    schedule: Schedule
    arm: Any
    protocol: ProtocolFile
    rig: Any
    time_scale: float
    steps: list[StepInfo]
    segment_locs: list[Loc]  # per schedule segment: the field that produced it
    nominal_samples: list[int]  # per schedule segment, at time_scale 1
    warnings: list[str] = field(default_factory=list)

    def segment_source(self, i: int) -> tuple[str, int | None, str]:
        """(file, line, field) of the YAML that produced schedule segment ``i``."""
        loc = self.segment_locs[i]
        return self.protocol.file, self.protocol.where(loc)[0], _fmt_loc(loc)


class StepCompiler:
    """Flattens a protocol's steps into drafts (a :class:`~armctl.protocol.drafts.StepBuilder`):
    one method per step kind; the sweep and the tip-space steps are compiled in their own
    modules through the same interface."""

    def __init__(self, pf: ProtocolFile, shape: ch.ChamberShape, rate_hz: float) -> None:
        self.pf = pf
        self.shape = shape
        self.rate = rate_hz
        self.arm: Any = None  # set by compile_protocol
        self.names = shape.names()
        self.cur = np.zeros(shape.n_chambers)
        self.drafts: list[Draft] = []
        self.steps: list[StepInfo] = []
        self.repeat: list[tuple[int, int]] = []  # (iteration, count) of enclosing repeats

    # -- helpers ---------------------------------------------------------------------------
    def err(self, msg: str, loc: Loc) -> InputError:
        return self.pf.error(msg, loc)

    def spec(self, fn, *args):
        try:
            return fn(*args)
        except ch.SpecError as e:
            raise self.err(e.message, e.loc) from None

    def pressures(self, value: Any, loc: Loc) -> dict[int, tuple[float, Loc]]:
        pmap = self.spec(ch.parse_pressure_map, value, loc)
        return self.spec(ch.resolve_pressure_map, pmap, self.shape, loc)

    def chamber_list(self, value: Any, loc: Loc) -> list[int]:
        items = self.spec(ch.parse_chamber_list, value, loc)
        return self.spec(ch.resolve_chamber_list, items, self.shape)

    def describe(self, values: dict[int, float]) -> str:
        if len(values) == self.shape.n_chambers and len(set(values.values())) == 1:
            return f"all={next(iter(values.values())):g}"
        return ",".join(f"{self.names[c]}={v:g}" for c, v in sorted(values.items()))

    def repeat_suffix(self) -> str:
        if not self.repeat:
            return ""
        return " [" + ", ".join(f"rep {i}/{n}" for i, n in self.repeat) + "]"

    def new_step(self, kind: str, label: str, loc: Loc, tags: dict[str, Any] | None = None) -> int:
        tags = dict(tags or {})
        if self.repeat:
            tags["repeat"] = [i for i, _ in self.repeat]
        label += self.repeat_suffix()
        idx = len(self.steps)
        self.steps.append(StepInfo(idx, kind, label, loc, self.pf.where(loc)[0], tags))
        return idx

    def add(
        self,
        step_index: int,
        kind: str,
        label: str,
        end: np.ndarray,
        duration_s: float | None,
        loc: Loc,
        value_locs: dict[int, Loc] | None = None,
        **kw: Any,
    ) -> None:
        tags = dict(self.steps[step_index].tags)
        tags.update(kw.pop("tags", {}))
        self.drafts.append(
            Draft(
                step_index,
                kind,
                label + self.repeat_suffix(),
                self.cur.copy(),
                end.copy(),
                duration_s,
                loc,
                value_locs or {},
                tags=tags,
                **kw,
            )
        )
        self.cur = end.copy()

    # -- steps -----------------------------------------------------------------------------
    def size(self, steps: list[Step], loc: Loc) -> int:
        """Segments ``steps`` unroll to (upper bound), refusing more than MAX_SEGMENTS before
        anything is built; the error names the repeat (or sweep) that crosses the bound."""
        total = 0
        for i, st in enumerate(steps):
            sloc = (*loc, i)
            if isinstance(st, RepeatStep):
                n, where = st.count * self.size(st.steps, (*sloc, "steps")), (*sloc, "count")
            elif isinstance(st, SweepStep):
                if isinstance(st.levels_kpa, dict):
                    points = sum(len(v) for v in st.levels_kpa.values())
                else:
                    groups = len(st.chambers if st.chambers is not None else st.segments or [])
                    points = groups * len(st.levels_kpa)
                if st.return_ == "down":
                    points *= 2
                n, where = points * st.repetitions * 6, sloc
            else:
                n, where = 1, sloc
            total += n
            if n > MAX_SEGMENTS or total > MAX_SEGMENTS:
                raise self.err(
                    f"the protocol unrolls to more than {MAX_SEGMENTS} schedule segments; split "
                    "it into several runs or reduce the repeat counts",
                    where,
                )
        return total

    def run(self, steps: list[Step], loc: Loc) -> None:
        for i, st in enumerate(steps):
            self.step(st, (*loc, i))

    def step(self, st: Step, loc: Loc) -> None:
        if isinstance(st, SetStep):
            self.set_step(st, loc)
        elif isinstance(st, RampStep):
            self.ramp_step(st, loc)
        elif isinstance(st, HoldStep):
            self.hold_step(st, loc)
        elif isinstance(st, CaptureStep):
            self.capture_step(st, loc)
        elif isinstance(st, VentStep):
            self.vent_step(st, loc)
        elif isinstance(st, RepeatStep):
            self.repeat_step(st, loc)
        elif isinstance(st, SweepStep):
            compile_sweep(self, st, loc)
        elif isinstance(st, (GotoStep, PathStep)):
            # lazy: the closed loop's room (and the runner it needs) only for goto/path steps
            from armctl.control.steps import compile_tip_step

            compile_tip_step(self, st, loc)
        else:  # pragma: no cover - the discriminated union admits nothing else
            raise self.err(f"unknown step kind {getattr(st, 'kind', '?')!r}", loc)

    def _targets(self, value: Any, loc: Loc) -> tuple[np.ndarray, dict[int, Loc], str]:
        """A pressure map's end pressures (the others kept), the field of each, its text."""
        vals = self.pressures(value, loc)
        end = self.cur.copy()
        for c, (v, _) in vals.items():
            end[c] = v
        text = self.describe({c: v for c, (v, _) in vals.items()})
        return end, {c: vl for c, (_, vl) in vals.items()}, text

    def set_step(self, st: SetStep, loc: Loc) -> None:
        end, vlocs, text = self._targets(st.kpa, (*loc, "kpa"))
        label = st.label or f"set {text}"
        idx = self.new_step("set", label, loc)
        self.add(idx, "set", label, end, None, (*loc, "kpa"), vlocs)

    def ramp_step(self, st: RampStep, loc: Loc) -> None:
        end, vlocs, target = self._targets(st.target_kpa, (*loc, "target_kpa"))
        ceil = False
        if st.duration_s is not None:
            dur, tloc = st.duration_s, (*loc, "duration_s")
            label = st.label or f"ramp to {target} over {dur:g} s"
        else:
            assert st.rate_kpa_s is not None
            delta = float(np.max(np.abs(end - self.cur)))
            dur = delta / st.rate_kpa_s if delta > 0 else None
            tloc, ceil = (*loc, "rate_kpa_s"), True
            label = st.label or f"ramp to {target} at {st.rate_kpa_s:g} kPa/s"
        idx = self.new_step("ramp", label, loc)
        self.add(idx, "ramp", label, end, dur, tloc, vlocs, ceil_samples=ceil)

    def hold_step(self, st: HoldStep, loc: Loc) -> None:
        if st.settle is None:
            assert st.duration_s is not None
            label = st.label or f"hold {st.duration_s:g} s"
            idx = self.new_step("hold", label, loc)
            self.add(idx, "hold", label, self.cur, st.duration_s, (*loc, "duration_s"))
            return
        s = st.settle
        label = st.label or (
            f"hold until settled within {s.tol_kpa:g} kPa for {s.settle_s:g} s "
            f"(timeout {s.timeout_s:g} s)"
        )
        idx = self.new_step("hold", label, loc)
        settle = (s.tol_kpa, s.settle_s)
        self.add(idx, "settle", label, self.cur, s.timeout_s, (*loc, "settle"), settle=settle)

    def capture_step(self, st: CaptureStep, loc: Loc) -> None:
        label = st.label or "capture"
        idx = self.new_step("capture", label, loc, dict(st.tags))
        tloc = (*loc, "duration_s") if st.duration_s else loc
        self.add(idx, "capture", label, self.cur, st.duration_s, tloc, capture=True)

    def vent_step(self, st: VentStep, loc: Loc) -> None:
        if st.chambers is None:
            chans = list(range(self.shape.n_chambers))
            what = "all"
        else:
            chans = self.chamber_list(st.chambers, (*loc, "chambers"))
            what = ",".join(self.names[c] for c in chans)
        end = self.cur.copy()
        end[chans] = 0.0
        label = st.label or (
            f"vent {what}" + (f" over {st.duration_s:g} s" if st.duration_s else "")
        )
        idx = self.new_step("vent", label, loc)
        tloc = (*loc, "duration_s") if st.duration_s else loc
        self.add(idx, "vent", label, end, st.duration_s, tloc)

    def repeat_step(self, st: RepeatStep, loc: Loc) -> None:
        for it in range(1, st.count + 1):
            self.repeat.append((it, st.count))
            try:
                self.run(st.steps, (*loc, "steps"))
            finally:
                self.repeat.pop()


# -- entry point --------------------------------------------------------------------------
def _resolve_file(pf: ProtocolFile, rel: str, key: str, what: str) -> Path:
    p = pf.resolve_path(rel)
    if not p.exists():
        raise pf.error(f"{what} file {rel!r} not found (looked for {p})", (key,))
    if p.is_dir():
        raise pf.error(f"{what} file {rel!r} is a directory ({p})", (key,))
    return p


def _load_arm(pf: ProtocolFile, arm: Any, arm_path: str | Path | None) -> Any:
    if arm is not None:
        return arm
    if arm_path is not None:
        return load_arm(arm_path)
    if pf.model.arm is not None:
        return load_arm(_resolve_file(pf, pf.model.arm, "arm", "arm"))
    return load_arm(None)


def _load_rig(pf: ProtocolFile, rig: Any, n_channels: int) -> Any:
    if rig is not None and not isinstance(rig, (str, Path)):
        return check_channels(rig, n_channels)
    if rig is not None:
        return load_rig(rig, n_channels=n_channels)
    if pf.model.rig is not None:
        return load_rig(_resolve_file(pf, pf.model.rig, "rig", "rig"), n_channels=n_channels)
    return load_rig(None, n_channels=n_channels)


def _check_number(value: float, name: str, lo_exclusive: float, hi: float | None) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"must be a number, got {value!r}", field=name) from None
    if not math.isfinite(v) or v <= lo_exclusive or (hi is not None and v > hi):
        rng = f"above {lo_exclusive:g}" + (f" and at most {hi:g}" if hi is not None else "")
        raise InputError(f"must be {rng}, got {value!r}", field=name)
    return v


def compile_protocol(
    proto: ProtocolFile,
    arm: Any = None,
    *,
    arm_path: str | Path | None = None,
    rate_hz: float | None = None,
    time_scale: float = 1.0,
    rig: Any = None,
) -> Compiled:
    """Build the schedule and check it whole; every problem is an InputError naming the
    protocol's file, line and field. See the module docstring for the rules."""
    time_scale = _check_number(time_scale, "time_scale", 0.0, None)
    rate = (
        float(proto.model.rate_hz)
        if rate_hz is None
        else _check_number(rate_hz, "rate_hz", 0.0, MAX_RATE_HZ)
    )
    arm_obj = _load_arm(proto, arm, arm_path)
    n_ch = int(arm_obj.n_chambers)
    n_seg = int(arm_obj.n_segments)
    if n_seg < 1 or n_ch % n_seg:
        raise InputError(f"arm has {n_ch} chambers on {n_seg} segments", file=str(arm_obj.source))
    shape = ch.ChamberShape(n_seg, n_ch // n_seg)
    rig_obj = _load_rig(proto, rig, n_ch)
    max_kpa = limits.max_pressure(proto, shape, rig_obj)
    slew = limits.slew_limit(proto, rig_obj)
    lo, hi = (np.asarray(x, dtype=float).reshape(n_ch) for x in arm_obj.pressure_range_kpa())

    cp = StepCompiler(proto, shape, rate)
    cp.arm = arm_obj  # tip-space steps (goto, path) are checked against its workspace
    cp.size(list(proto.model.steps), ("steps",))
    cp.run(list(proto.model.steps), ("steps",))
    if not cp.drafts:  # pragma: no cover - steps has min_length 1 and every step adds a draft
        raise proto.error("the protocol has no steps", ("steps",))
    bounds = limits.Bounds(max_kpa, lo, hi, str(getattr(arm_obj, "source", "?")), slew)
    limits.check_drafts(proto, cp.steps, cp.names, rate, cp.drafts, bounds)

    m = proto.model
    schedule = Schedule(
        name=m.name,
        rate_hz=rate,
        n_channels=n_ch,
        segments=tuple(_segment(d, rate, time_scale) for d in cp.drafts),
        max_pressure_kpa=max_kpa,
        max_slew_kpa_s=slew.kpa_s,
        meta=_meta(proto, cp, arm_obj, rig_obj, rate, time_scale, max_kpa, slew),
    )
    return Compiled(
        schedule=schedule,
        arm=arm_obj,
        protocol=proto,
        rig=rig_obj,
        time_scale=time_scale,
        steps=cp.steps,
        segment_locs=[d.loc for d in cp.drafts],
        nominal_samples=[d.n_nominal for d in cp.drafts],
        warnings=limits.slew_warning(slew) + limits.warnings(cp.names, cp.drafts, max_kpa, rig_obj),
    )


def _segment(d: Draft, rate: float, time_scale: float) -> Segment:
    """A checked draft as a schedule segment, its durations scaled by ``time_scale``."""
    n = 1
    if d.duration_s is not None:
        n = max(1, n_samples(d.duration_s * time_scale, rate, d.ceil_samples))
    settle_tol, settle_min, settle_filter = None, 0, 0.0
    if d.settle is not None:
        settle_tol = float(d.settle[0])
        settle_min = min(n, max(1, n_samples(d.settle[1] * time_scale, rate)))
        settle_filter = SETTLE_FILTER_S * time_scale * rate  # fixed in seconds, not samples
    return Segment(
        step_index=d.step_index,
        kind=d.kind,
        label=d.label,
        start_kpa=d.start.copy(),
        end_kpa=d.end.copy(),
        n_samples=n,
        settle_tol_kpa=settle_tol,
        settle_min_samples=settle_min,
        settle_filter_samples=settle_filter,
        capture=d.capture,
        tags=dict(d.tags),
    )


def _meta(
    proto: ProtocolFile,
    cp: StepCompiler,
    arm: Any,
    rig: Any,
    rate: float,
    time_scale: float,
    max_kpa: np.ndarray,
    slew: limits.SlewLimit,
) -> dict[str, Any]:
    """The schedule's metadata (what the run's log records of the protocol)."""
    m = proto.model
    return {
        "protocol": m.name,
        "description": m.description,
        "file": proto.file,
        "metadata": dict(m.metadata),
        "arm": str(getattr(arm, "source", "?")),
        "rig": str(getattr(rig, "source", "?")),
        "chambers": cp.shape.names(),
        "rate_hz": rate,
        "protocol_rate_hz": float(m.rate_hz),
        "time_scale": time_scale,
        "limits": {
            "max_pressure_kpa": max_kpa.tolist(),
            "max_slew_kpa_s": slew.kpa_s,
            "max_slew_from": slew.source,
            "max_step_kpa": m.limits.max_step_kpa,
        },
        "steps": [
            {"index": s.index, "kind": s.kind, "label": s.label, "line": s.line, "tags": s.tags}
            for s in cp.steps
        ],
    }
