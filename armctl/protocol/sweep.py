"""Compiling a ``sweep`` step: its groups of chambers, the order its points run in (cut into
runs, each from 0 kPa to a vent), and each point's phases (rise or fall, settle, capture, hold;
the last point of a run then vent and rest), as drafts of the compiler (:class:`StepBuilder`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from armctl.protocol import chambers as ch
from armctl.protocol.drafts import StepBuilder
from armctl.protocol.models import SweepStep
from armctl.yamlio import Loc


@dataclass(frozen=True)
class SweepGroup:
    chambers: list[int]  # channel indices pressurised together
    loc: Loc  # the YAML entry that names the group
    levels: list[float]
    level_locs: list[Loc]


@dataclass(frozen=True)
class Point:
    group: int  # 0-based indices into the sweep's groups, the group's levels, repetitions
    level: int
    repetition: int
    direction: str | None  # "up" | "down" (return: hold or down), None (return: vent)


def compile_sweep(cp: StepBuilder, st: SweepStep, loc: Loc) -> None:
    """Every point of the sweep, run by run."""
    groups = sweep_groups(cp, st, loc)
    for run in sweep_runs(cp, st, loc, groups):
        for k, pt in enumerate(run):
            sweep_point(cp, st, loc, groups[pt.group], pt, last=k == len(run) - 1)


def sweep_groups(cp: StepBuilder, st: SweepStep, loc: Loc) -> list[SweepGroup]:
    """The sweep's groups, each with its levels and their YAML locations."""
    if isinstance(st.levels_kpa, dict):
        return _groups_by_key(cp, st.levels_kpa, loc)
    levels = [float(v) for v in st.levels_kpa]
    llocs: list[Loc] = [(*loc, "levels_kpa", i) for i in range(len(levels))]
    if st.chambers is not None:
        return [
            SweepGroup(
                cp.chamber_list(g, (*loc, "chambers", j)), (*loc, "chambers", j), levels, llocs
            )
            for j, g in enumerate(st.chambers)
        ]
    return _groups_by_segment(cp, st, loc, levels, llocs)


def _groups_by_key(cp: StepBuilder, levels_kpa: dict[str, Any], loc: Loc) -> list[SweepGroup]:
    """``levels_kpa: {s1c1: [...], s2: [...]}``: one group per key, with its own levels."""
    out = []
    for key, levels in levels_kpa.items():
        kloc = (*loc, "levels_kpa", key)
        items = cp.spec(ch.parse_group_key, key, kloc)
        chans = cp.spec(ch.resolve_chamber_list, items, cp.shape)
        klocs: list[Loc] = [(*kloc, i) for i in range(len(levels))]
        out.append(SweepGroup(chans, kloc, [float(v) for v in levels], klocs))
    return out


def _groups_by_segment(
    cp: StepBuilder, st: SweepStep, loc: Loc, levels: list[float], llocs: list[Loc]
) -> list[SweepGroup]:
    """``segments: [...]`` with ``segment_chambers``: the same chambers of each segment."""
    assert st.segments is not None
    per = cp.shape.per_segment
    for k, c in enumerate(st.segment_chambers):
        if c > per:
            raise cp.err(
                f"chamber {c} does not exist: segments have chambers 1..{per}",
                (*loc, "segment_chambers", k),
            )
    if len(set(st.segment_chambers)) != len(st.segment_chambers):
        raise cp.err("a chamber is listed twice", (*loc, "segment_chambers"))
    groups = []
    for j, s in enumerate(st.segments):
        sl = (*loc, "segments", j)
        if s > cp.shape.n_segments:
            raise cp.err(f"segment {s} does not exist: the arm has {cp.shape.n_segments}", sl)
        chans = [(s - 1) * per + c - 1 for c in st.segment_chambers]
        groups.append(SweepGroup(chans, sl, levels, llocs))
    return groups


def sweep_runs(
    cp: StepBuilder, st: SweepStep, loc: Loc, groups: list[SweepGroup]
) -> list[list[Point]]:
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
        return [[Point(p["group"], p["level"], p["repetition"], None)] for p in pts]
    if order[-1] != "level":
        raise cp.err(
            f"with return: {st.return_} the levels run in a row without venting, so order "
            "must end with level (e.g. [group, repetition, level])",
            (*loc, "order"),
        )
    outer = [a for a in order if a != "level"]
    units = [{"group": g, "repetition": r} for g in range(len(groups)) for r in range(R)]
    units.sort(key=lambda u: tuple(u[a] for a in outer))
    runs: list[list[Point]] = []
    for u in units:
        g, r = u["group"], u["repetition"]
        seq = _loop(cp, st, loc, groups[g]) if st.return_ == "down" else _staircase(groups[g])
        runs.append([Point(g, li, r, d) for li, d in seq])
    return runs


def _loop(cp: StepBuilder, st: SweepStep, loc: Loc, grp: SweepGroup) -> list[tuple[int, str]]:
    """``return: down``: up through rising levels and back down (a hysteresis loop)."""
    levels = grp.levels
    if len(levels) < 2:
        raise cp.err(
            "return: down (a hysteresis loop) needs at least two levels",
            grp.loc if isinstance(st.levels_kpa, dict) else (*loc, "levels_kpa"),
        )
    for i in range(1, len(levels)):
        if levels[i] <= levels[i - 1]:
            raise cp.err(
                f"return: down goes up through the levels and back: they must rise "
                f"({levels[i]:g} kPa after {levels[i - 1]:g} kPa)",
                grp.level_locs[i],
            )
    seq = [(li, "up") for li in range(len(levels))]
    return seq + [(li, "down") for li in range(len(levels) - 2, -1, -1)]


def _staircase(grp: SweepGroup) -> list[tuple[int, str]]:
    """``return: hold``: the levels in order, each a rise or a fall from the one before."""
    seq, prev = [], 0.0
    for li, v in enumerate(grp.levels):
        seq.append((li, "down" if v < prev else "up"))
        prev = v
    return seq


def point_label(st: SweepStep, gname: str, level: float, pt: Point) -> str:
    """A point's label, ``<sweep> <group> <level> kPa [up|down] rep i/n``; the group is left
    out when the sweep's label or name already says it (a sweep named s2c1 over s2c1)."""
    title = st.label or st.name
    words = [title] if gname in title.split() else [title, gname]
    words.append(f"{level:g} kPa")
    if pt.direction is not None:
        words.append(pt.direction)
    words.append(f"rep {pt.repetition + 1}/{st.repetitions}")
    return " ".join(words)


def _point_tags(cp: StepBuilder, st: SweepStep, grp: SweepGroup, pt: Point) -> dict[str, Any]:
    per = cp.shape.per_segment
    segs = sorted({c // per + 1 for c in grp.chambers})
    tags: dict[str, Any] = {
        "sweep": st.name,
        "level_kpa": grp.levels[pt.level],
        "repetition": pt.repetition + 1,
        "repetitions": st.repetitions,
        "segment": segs[0] if len(segs) == 1 else None,
        "segments": segs,
        "chambers": [cp.names[c] for c in grp.chambers],
        "group": pt.group + 1,
        "level_index": pt.level + 1,
    }
    if pt.direction is not None:
        tags["direction"] = pt.direction
    return tags


def sweep_point(
    cp: StepBuilder, st: SweepStep, loc: Loc, grp: SweepGroup, pt: Point, last: bool
) -> None:
    """One point: move to its level (a rise, or a fall when the level is below the one
    before), settle, capture, hold; the last point of a run is then vented and rested."""
    chans = grp.chambers
    level = grp.levels[pt.level]
    lloc = grp.level_locs[pt.level]
    plabel = point_label(st, "+".join(cp.names[c] for c in chans), level, pt)
    idx = cp.new_step("sweep", plabel, loc, _point_tags(cp, st, grp, pt))
    to = cp.cur.copy()
    to[chans] = level
    vlocs = dict.fromkeys(chans, lloc)
    move = "fall" if pt.direction == "down" else "rise"
    if st.rise_s > 0:
        cp.add(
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
        cp.add(idx, "set", f"{plabel} {move}", to, None, lloc, vlocs, tags={"phase": move})
    _dwell(cp, st, loc, idx, plabel)
    if last:
        _vent_and_rest(cp, st, loc, idx, plabel, chans)


def _dwell(cp: StepBuilder, st: SweepStep, loc: Loc, idx: int, plabel: str) -> None:
    """At the level: settle, capture, hold (each when the sweep asks for it)."""
    if st.settle is not None:
        s = st.settle
        cp.add(
            idx,
            "settle",
            f"{plabel} settle",
            cp.cur,
            s.timeout_s,
            (*loc, "settle"),
            settle=(s.tol_kpa, s.settle_s),
            tags={"phase": "settle"},
        )
    if st.capture:
        cp.add(
            idx,
            "capture",
            f"{plabel} capture",
            cp.cur,
            None,
            loc,
            capture=True,
            tags={"phase": "capture"},
        )
    if st.hold_s > 0:
        cp.add(
            idx,
            "hold",
            f"{plabel} hold",
            cp.cur,
            st.hold_s,
            (*loc, "hold_s"),
            tags={"phase": "hold"},
        )


def _vent_and_rest(
    cp: StepBuilder, st: SweepStep, loc: Loc, idx: int, plabel: str, chans: list[int]
) -> None:
    """The end of a run: vent the group's chambers, then rest (when asked for)."""
    down = cp.cur.copy()
    down[chans] = 0.0
    vloc = (*loc, "vent_s") if st.vent_s else loc
    cp.add(idx, "vent", f"{plabel} vent", down, st.vent_s or None, vloc, tags={"phase": "vent"})
    if st.rest_s > 0:
        cp.add(
            idx,
            "hold",
            f"{plabel} rest",
            cp.cur,
            st.rest_s,
            (*loc, "rest_s"),
            tags={"phase": "rest"},
        )
