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
from armctl.protocol import chambers as ch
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
from armctl.yamlio import Loc, _fmt_loc

DEFAULT_MAX_PRESSURE_KPA = 100.0
#: Upper bound on the compiled schedule's length (memory: about 2 kB per segment).
MAX_SEGMENTS = 100_000
#: A commanded pressure within this fraction of its interlock limit earns a warning.
INTERLOCK_MARGIN = 0.05


@dataclass(frozen=True)
class StepInfo:
    """One entry of the flattened step list (what ``Segment.step_index`` indexes)."""

    index: int
    kind: str
    label: str
    loc: Loc
    line: int | None
    tags: dict[str, Any] = field(default_factory=dict)

    @property
    def field(self) -> str:
        return _fmt_loc(self.loc)


@dataclass
class _Draft:
    step_index: int
    kind: str
    label: str
    start: np.ndarray
    end: np.ndarray
    duration_s: float | None  # nominal; None = exactly one sample
    loc: Loc  # the field that sets the timing (or the step)
    value_locs: dict[int, Loc]  # channel -> field that set its end value
    settle: tuple[float, float] | None = None  # (tol_kpa, settle_s)
    capture: bool = False
    tags: dict[str, Any] = field(default_factory=dict)
    ceil_samples: bool = False  # round the duration up (rate-given ramps never exceed the rate)
    n_nominal: int = 1


@dataclass(frozen=True)
class _SweepGroup:
    chambers: list[int]  # channel indices pressurised together
    loc: Loc  # the YAML entry that names the group
    levels: list[float]
    level_locs: list[Loc]


@dataclass(frozen=True)
class _Point:
    group: int  # 0-based indices into the sweep's groups, the group's levels, repetitions
    level: int
    repetition: int
    direction: str | None  # "up" | "down" (return: hold or down), None (return: vent)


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


def _nsamp(duration_s: float, rate_hz: float, ceil: bool = False) -> int:
    x = duration_s * rate_hz
    return math.ceil(x - 1e-9) if ceil else math.floor(x + 0.5)


class _Compiler:
    def __init__(self, pf: ProtocolFile, shape: ch.ChamberShape, rate_hz: float) -> None:
        self.pf = pf
        self.shape = shape
        self.rate = rate_hz
        self.arm: Any = None  # set by compile_protocol
        self.names = shape.names()
        self.cur = np.zeros(shape.n_chambers)
        self.drafts: list[_Draft] = []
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
            _Draft(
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
            vals = self.pressures(st.kpa, (*loc, "kpa"))
            end = self.cur.copy()
            for c, (v, _) in vals.items():
                end[c] = v
            label = st.label or f"set {self.describe({c: v for c, (v, _) in vals.items()})}"
            idx = self.new_step("set", label, loc)
            self.add(
                idx, "set", label, end, None, (*loc, "kpa"), {c: vl for c, (_, vl) in vals.items()}
            )
        elif isinstance(st, RampStep):
            vals = self.pressures(st.target_kpa, (*loc, "target_kpa"))
            end = self.cur.copy()
            for c, (v, _) in vals.items():
                end[c] = v
            target = self.describe({c: v for c, (v, _) in vals.items()})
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
            self.add(
                idx,
                "ramp",
                label,
                end,
                dur,
                tloc,
                {c: vl for c, (_, vl) in vals.items()},
                ceil_samples=ceil,
            )
        elif isinstance(st, HoldStep):
            if st.settle is not None:
                s = st.settle
                label = st.label or (
                    f"hold until settled within {s.tol_kpa:g} kPa for {s.settle_s:g} s "
                    f"(timeout {s.timeout_s:g} s)"
                )
                idx = self.new_step("hold", label, loc)
                self.add(
                    idx,
                    "settle",
                    label,
                    self.cur,
                    s.timeout_s,
                    (*loc, "settle"),
                    settle=(s.tol_kpa, s.settle_s),
                )
            else:
                assert st.duration_s is not None
                label = st.label or f"hold {st.duration_s:g} s"
                idx = self.new_step("hold", label, loc)
                self.add(idx, "hold", label, self.cur, st.duration_s, (*loc, "duration_s"))
        elif isinstance(st, CaptureStep):
            label = st.label or "capture"
            idx = self.new_step("capture", label, loc, dict(st.tags))
            self.add(
                idx,
                "capture",
                label,
                self.cur,
                st.duration_s,
                (*loc, "duration_s") if st.duration_s else loc,
                capture=True,
            )
        elif isinstance(st, VentStep):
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
            self.add(
                idx,
                "vent",
                label,
                end,
                st.duration_s,
                (*loc, "duration_s") if st.duration_s else loc,
            )
        elif isinstance(st, RepeatStep):
            for it in range(1, st.count + 1):
                self.repeat.append((it, st.count))
                try:
                    self.run(st.steps, (*loc, "steps"))
                finally:
                    self.repeat.pop()
        elif isinstance(st, SweepStep):
            self.sweep(st, loc)
        elif isinstance(st, (GotoStep, PathStep)):
            from armctl.control.steps import compile_tip_step

            compile_tip_step(self, st, loc)
        else:  # pragma: no cover - the discriminated union admits nothing else
            raise self.err(f"unknown step kind {getattr(st, 'kind', '?')!r}", loc)

    def sweep_groups(self, st: SweepStep, loc: Loc) -> list[_SweepGroup]:
        """The sweep's groups, each with its levels and their YAML locations."""
        if isinstance(st.levels_kpa, dict):
            out = []
            for key, levels in st.levels_kpa.items():
                kloc = (*loc, "levels_kpa", key)
                items = self.spec(ch.parse_group_key, key, kloc)
                chans = self.spec(ch.resolve_chamber_list, items, self.shape)
                klocs: list[Loc] = [(*kloc, i) for i in range(len(levels))]
                out.append(_SweepGroup(chans, kloc, [float(v) for v in levels], klocs))
            return out
        levels = [float(v) for v in st.levels_kpa]
        llocs: list[Loc] = [(*loc, "levels_kpa", i) for i in range(len(levels))]
        groups: list[_SweepGroup] = []
        if st.chambers is not None:
            for j, g in enumerate(st.chambers):
                gl = (*loc, "chambers", j)
                groups.append(_SweepGroup(self.chamber_list(g, gl), gl, levels, llocs))
        else:
            assert st.segments is not None
            per = self.shape.per_segment
            for k, c in enumerate(st.segment_chambers):
                if c > per:
                    raise self.err(
                        f"chamber {c} does not exist: segments have chambers 1..{per}",
                        (*loc, "segment_chambers", k),
                    )
            if len(set(st.segment_chambers)) != len(st.segment_chambers):
                raise self.err("a chamber is listed twice", (*loc, "segment_chambers"))
            for j, s in enumerate(st.segments):
                sl = (*loc, "segments", j)
                if s > self.shape.n_segments:
                    raise self.err(
                        f"segment {s} does not exist: the arm has {self.shape.n_segments}", sl
                    )
                chans = [(s - 1) * per + c - 1 for c in st.segment_chambers]
                groups.append(_SweepGroup(chans, sl, levels, llocs))
        return groups

    def sweep_runs(self, st: SweepStep, loc: Loc, groups: list[_SweepGroup]) -> list[list[_Point]]:
        """The sweep's points in the order they run, cut into runs: the points between a rise
        from 0 kPa and the vent (one point each with ``return: vent``)."""
        order = st.loop_order
        R = st.repetitions
        if st.return_ == "vent":
            pts = [
                {"group": g, "level": li, "repetition": r}
                for g, grp in enumerate(groups)
                for li in range(len(grp.levels))
                for r in range(R)
            ]
            pts.sort(key=lambda p: tuple(p[a] for a in order))
            return [[_Point(p["group"], p["level"], p["repetition"], None)] for p in pts]
        if order[-1] != "level":
            raise self.err(
                f"with return: {st.return_} the levels run in a row without venting, so order "
                "must end with level (e.g. [group, repetition, level])",
                (*loc, "order"),
            )
        outer = [a for a in order if a != "level"]
        units = [{"group": g, "repetition": r} for g in range(len(groups)) for r in range(R)]
        units.sort(key=lambda u: tuple(u[a] for a in outer))
        runs: list[list[_Point]] = []
        for u in units:
            g, r = u["group"], u["repetition"]
            levels = groups[g].levels
            if st.return_ == "down":
                if len(levels) < 2:
                    raise self.err(
                        "return: down (a hysteresis loop) needs at least two levels",
                        groups[g].loc if isinstance(st.levels_kpa, dict) else (*loc, "levels_kpa"),
                    )
                for i in range(1, len(levels)):
                    if levels[i] <= levels[i - 1]:
                        raise self.err(
                            f"return: down goes up through the levels and back: they must rise "
                            f"({levels[i]:g} kPa after {levels[i - 1]:g} kPa)",
                            groups[g].level_locs[i],
                        )
                seq = [(li, "up") for li in range(len(levels))]
                seq += [(li, "down") for li in range(len(levels) - 2, -1, -1)]
            else:
                seq, prev = [], 0.0
                for li, v in enumerate(levels):
                    seq.append((li, "down" if v < prev else "up"))
                    prev = v
            runs.append([_Point(g, li, r, d) for li, d in seq])
        return runs

    def sweep(self, st: SweepStep, loc: Loc) -> None:
        groups = self.sweep_groups(st, loc)
        for run in self.sweep_runs(st, loc, groups):
            for k, pt in enumerate(run):
                self.sweep_point(st, loc, groups[pt.group], pt, last=k == len(run) - 1)

    def point_label(self, st: SweepStep, gname: str, level: float, pt: _Point) -> str:
        """A point's label, ``<sweep> <group> <level> kPa [up|down] rep i/n``; the group is left
        out when the sweep's label or name already says it (a sweep named s2c1 over s2c1)."""
        title = st.label or st.name
        words = [title] if gname in title.split() else [title, gname]
        words.append(f"{level:g} kPa")
        if pt.direction is not None:
            words.append(pt.direction)
        words.append(f"rep {pt.repetition + 1}/{st.repetitions}")
        return " ".join(words)

    def sweep_point(
        self, st: SweepStep, loc: Loc, grp: _SweepGroup, pt: _Point, last: bool
    ) -> None:
        """One point: move to its level (a rise, or a fall when the level is below the one
        before), settle, capture, hold; the last point of a run is then vented and rested."""
        per = self.shape.per_segment
        chans = grp.chambers
        level = grp.levels[pt.level]
        lloc = grp.level_locs[pt.level]
        segs = sorted({c // per + 1 for c in chans})
        names = [self.names[c] for c in chans]
        tags: dict[str, Any] = {
            "sweep": st.name,
            "level_kpa": level,
            "repetition": pt.repetition + 1,
            "repetitions": st.repetitions,
            "segment": segs[0] if len(segs) == 1 else None,
            "segments": segs,
            "chambers": names,
            "group": pt.group + 1,
            "level_index": pt.level + 1,
        }
        if pt.direction is not None:
            tags["direction"] = pt.direction
        plabel = self.point_label(st, "+".join(names), level, pt)
        idx = self.new_step("sweep", plabel, loc, tags)
        to = self.cur.copy()
        to[chans] = level
        vlocs = dict.fromkeys(chans, lloc)
        move = "fall" if pt.direction == "down" else "rise"
        if st.rise_s > 0:
            self.add(
                idx,
                "ramp",
                f"{plabel} {move}",
                to,
                st.rise_s,
                (*loc, "rise_s"),
                vlocs,
                tags={"phase": move},
            )
        else:
            self.add(idx, "set", f"{plabel} {move}", to, None, lloc, vlocs, tags={"phase": move})
        if st.settle is not None:
            s = st.settle
            self.add(
                idx,
                "settle",
                f"{plabel} settle",
                self.cur,
                s.timeout_s,
                (*loc, "settle"),
                settle=(s.tol_kpa, s.settle_s),
                tags={"phase": "settle"},
            )
        if st.capture:
            self.add(
                idx,
                "capture",
                f"{plabel} capture",
                self.cur,
                None,
                loc,
                capture=True,
                tags={"phase": "capture"},
            )
        if st.hold_s > 0:
            self.add(
                idx,
                "hold",
                f"{plabel} hold",
                self.cur,
                st.hold_s,
                (*loc, "hold_s"),
                tags={"phase": "hold"},
            )
        if not last:
            return
        down = self.cur.copy()
        down[chans] = 0.0
        self.add(
            idx,
            "vent",
            f"{plabel} vent",
            down,
            st.vent_s or None,
            (*loc, "vent_s") if st.vent_s else loc,
            tags={"phase": "vent"},
        )
        if st.rest_s > 0:
            self.add(
                idx,
                "hold",
                f"{plabel} rest",
                self.cur,
                st.rest_s,
                (*loc, "rest_s"),
                tags={"phase": "rest"},
            )


# -- limits -------------------------------------------------------------------------------
def _max_pressure(pf: ProtocolFile, shape: ch.ChamberShape, rig: Any) -> np.ndarray:
    loc: Loc = ("limits", "max_pressure_kpa")
    try:
        pmap = ch.parse_pressure_map(pf.model.limits.max_pressure_kpa, loc, "max_pressure_kpa")
        vals = ch.resolve_pressure_map(pmap, shape, loc)
    except ch.SpecError as e:
        raise pf.error(e.message, e.loc) from None
    lim = np.full(shape.n_chambers, DEFAULT_MAX_PRESSURE_KPA)
    for c, (v, _) in vals.items():
        lim[c] = v
    reg = np.asarray(rig.max_kpa(), dtype=float)[: shape.n_chambers]
    for c in range(shape.n_chambers):
        if lim[c] <= 0:
            raise pf.error(
                f"max_pressure_kpa for {shape.name(c)} must be above 0", vals.get(c, (0, loc))[1]
            )
        if lim[c] > reg[c]:
            model = getattr(rig.channels[c], "resolved_model", "regulator")
            raise pf.error(
                f"max_pressure_kpa {lim[c]:g} kPa for {shape.name(c)} is above the range of its "
                f"regulator ({model}: {reg[c]:g} kPa, rig {getattr(rig, 'source', '?')})",
                vals.get(c, (0, loc))[1],
            )
    return lim


@dataclass(frozen=True)
class SlewLimit:
    """The slew limit in force: the protocol's ``limits.max_slew_kpa_s``, else the rig's
    ``default_max_slew_kpa_s``."""

    kpa_s: float
    source: str  # "protocol" | "rig"
    rig: str  # the rig file (or "built-in")

    def name(self) -> str:
        if self.source == "protocol":
            return f"limits.max_slew_kpa_s ({self.kpa_s:g} kPa/s)"
        return (
            f"the rig's default slew limit ({self.kpa_s:g} kPa/s, default_max_slew_kpa_s of "
            f"rig {self.rig}; the protocol sets no limits.max_slew_kpa_s)"
        )


def _slew_limit(pf: ProtocolFile, rig: Any) -> SlewLimit:
    src = str(getattr(rig, "source", "?"))
    if pf.model.limits.max_slew_kpa_s is not None:
        return SlewLimit(float(pf.model.limits.max_slew_kpa_s), "protocol", src)
    v = rig.default_max_slew_kpa_s
    if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v) or v <= 0:
        raise InputError(
            f"must be a number of kPa/s above 0, got {v!r}",
            file=None if src == "built-in" else src,
            field="default_max_slew_kpa_s",
        )
    return SlewLimit(float(v), "rig", src)


def _check_drafts(
    cp: _Compiler,
    drafts: list[_Draft],
    max_kpa: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    arm_source: str,
    slew: SlewLimit,
) -> None:
    pf, names, rate = cp.pf, cp.names, cp.rate
    limits = pf.model.limits
    after_goto = False  # a closed loop ends at pressures known only at run time
    for d in drafts:
        if after_goto and d.kind not in ("goto", "vent"):
            raise pf.error(
                "only goto, path or vent steps may follow a goto or path step (where a closed "
                "loop ends is known only at run time)",
                cp.steps[d.step_index].loc,
            )
        after_goto = d.kind == "goto" or (after_goto and not (d.kind == "vent" and not d.end.any()))
        # timing at nominal scale
        if d.duration_s is None:
            d.n_nominal = 1
        else:
            n = _nsamp(d.duration_s, rate, d.ceil_samples)
            if n < 1:
                raise pf.error(
                    f"{d.duration_s:g} s is shorter than one sample ({1 / rate:g} s at "
                    f"{rate:g} Hz)",
                    d.loc,
                )
            d.n_nominal = n
        step_loc = cp.steps[d.step_index].loc
        for c in range(len(d.end)):
            v = float(d.end[c])
            vloc = d.value_locs.get(c, step_loc)
            if v > max_kpa[c] + 1e-9:
                raise pf.error(
                    f"{names[c]} would be commanded {v:g} kPa, above limits.max_pressure_kpa "
                    f"({max_kpa[c]:g} kPa)",
                    vloc,
                )
            if v != 0.0 and (v < lo[c] - 1e-9 or v > hi[c] + 1e-9):
                raise pf.error(
                    f"{names[c]} would be commanded {v:g} kPa, outside the arm's calibrated "
                    f"range {lo[c]:g}..{hi[c]:g} kPa (arm {arm_source})",
                    vloc,
                )
        if d.kind in ("vent", "goto"):  # a goto is rate-limited by the controller at run time
            continue
        delta = np.abs(d.end - d.start)
        step = delta / d.n_nominal
        slope = step * rate
        for c in np.flatnonzero(delta > 1e-12):
            c = int(c)
            where = d.value_locs.get(c, d.loc) if d.kind == "set" else d.loc
            if limits.max_step_kpa is not None and step[c] > limits.max_step_kpa + 1e-9:
                raise pf.error(
                    f"{names[c]} changes by {step[c]:g} kPa in one sample ({d.kind} from "
                    f"{d.start[c]:g} to {d.end[c]:g} kPa), above limits.max_step_kpa "
                    f"({limits.max_step_kpa:g} kPa)",
                    where,
                )
            if slope[c] > slew.kpa_s * (1 + 1e-9) and not (
                d.kind == "set" and limits.max_step_kpa is not None
            ):
                how = (
                    f"a jump of {delta[c]:g} kPa in one sample ({1 / rate:g} s)"
                    if d.kind == "set"
                    else f"{delta[c]:g} kPa in {d.n_nominal / rate:g} s"
                )
                raise pf.error(
                    f"{names[c]} slews at {slope[c]:g} kPa/s ({how}), above {slew.name()}",
                    where,
                )


def _warnings(cp: _Compiler, drafts: list[_Draft], max_kpa: np.ndarray, rig: Any) -> list[str]:
    out: list[str] = []
    if not drafts:
        return out
    names = cp.names
    peak = np.max(np.stack([d.end for d in drafts]), axis=0)
    for c in range(len(peak)):
        if peak[c] > 0 and peak[c] >= max_kpa[c] * (1 - INTERLOCK_MARGIN):
            out.append(
                f"{names[c]} is commanded up to {peak[c]:g} kPa, within "
                f"{INTERLOCK_MARGIN:.0%} of its interlock limit {max_kpa[c]:g} kPa: "
                "measured overshoot or noise may abort the run"
            )
    try:
        rmin = np.asarray(rig.min_kpa(), dtype=float)[: len(peak)]
    except Exception:  # noqa: BLE001 - a rig without min_kpa simply gets no such warning
        rmin = np.zeros(len(peak))
    low = set()
    for d in drafts:
        for c in np.flatnonzero((d.end > 0) & (d.end < rmin)):
            low.add(int(c))
    for c in sorted(low):
        out.append(
            f"{names[c]} is commanded between 0 and {rmin[c]:g} kPa, below its regulator's "
            "set range: the regulator vents there"
        )
    last = drafts[-1].end
    if np.any(last != 0):
        held = ", ".join(f"{names[c]}={last[c]:g}" for c in np.flatnonzero(last))
        out.append(
            f"the protocol ends pressurised ({held} kPa); the runner vents every chamber at the end"
        )
    return out


def _slew_warning(slew: SlewLimit) -> list[str]:
    if slew.source == "protocol":
        return []
    return [
        f"the protocol sets no limits.max_slew_kpa_s: every command is held to the rig's "
        f"default slew limit of {slew.kpa_s:g} kPa/s (default_max_slew_kpa_s, rig {slew.rig})"
    ]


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
    from armctl.model import load_arm

    if arm_path is not None:
        return load_arm(arm_path)
    if pf.model.arm is not None:
        return load_arm(_resolve_file(pf, pf.model.arm, "arm", "arm"))
    return load_arm(None)


def _load_rig(pf: ProtocolFile, rig: Any, n_channels: int) -> Any:
    from armctl.hal.rig import check_channels, load_rig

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
    max_kpa = _max_pressure(proto, shape, rig_obj)
    slew = _slew_limit(proto, rig_obj)
    lo, hi = (np.asarray(x, dtype=float).reshape(n_ch) for x in arm_obj.pressure_range_kpa())

    cp = _Compiler(proto, shape, rate)
    cp.arm = arm_obj  # tip-space steps (goto, path) are checked against its workspace
    cp.size(list(proto.model.steps), ("steps",))
    cp.run(list(proto.model.steps), ("steps",))
    if not cp.drafts:  # pragma: no cover - steps has min_length 1 and every step adds a draft
        raise proto.error("the protocol has no steps", ("steps",))
    _check_drafts(cp, cp.drafts, max_kpa, lo, hi, str(getattr(arm_obj, "source", "?")), slew)

    segments: list[Segment] = []
    for d in cp.drafts:
        if d.duration_s is None:
            n = 1
        else:
            n = max(1, _nsamp(d.duration_s * time_scale, rate, d.ceil_samples))
        settle_tol, settle_min, settle_filter = None, 0, 0.0
        if d.settle is not None:
            settle_tol = float(d.settle[0])
            settle_min = min(n, max(1, _nsamp(d.settle[1] * time_scale, rate)))
            settle_filter = SETTLE_FILTER_S * time_scale * rate  # fixed in seconds, not samples
        segments.append(
            Segment(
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
        )
    m = proto.model
    meta: dict[str, Any] = {
        "protocol": m.name,
        "description": m.description,
        "file": proto.file,
        "metadata": dict(m.metadata),
        "arm": str(getattr(arm_obj, "source", "?")),
        "rig": str(getattr(rig_obj, "source", "?")),
        "chambers": shape.names(),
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
    schedule = Schedule(
        name=m.name,
        rate_hz=rate,
        n_channels=n_ch,
        segments=tuple(segments),
        max_pressure_kpa=max_kpa,
        max_slew_kpa_s=slew.kpa_s,
        meta=meta,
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
        warnings=_slew_warning(slew) + _warnings(cp, cp.drafts, max_kpa, rig_obj),
    )
