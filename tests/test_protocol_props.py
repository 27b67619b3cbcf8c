"""Property tests of compilation on random protocols (hypothesis)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml
from hypothesis import assume, given
from hypothesis import strategies as st

from armctl.errors import InputError
from armctl.protocol import compile_protocol, loads_protocol, summarize
from armctl.protocol.schedule import Segment
from tests._protocol_helpers import NAMES, expand

KPA = st.floats(0, 80, allow_nan=False).map(lambda x: round(x, 3))
DUR = st.floats(0.05, 1.5, allow_nan=False).map(lambda x: round(x, 4))
RATES = st.sampled_from([20.0, 50.0, 100.0, 250.0])
#: For the tests of structure (not of the slew limit, tested on its own below): random jumps
#: and ramps break the rig's default slew limit, so these protocols state a loose one.
LOOSE = {"max_slew_kpa_s": 100_000}


@pytest.fixture(scope="module")
def arm():
    from armctl.model import load_arm

    return load_arm(None)


def pmap():
    return st.one_of(
        KPA,
        st.lists(KPA, min_size=6, max_size=6),
        st.dictionaries(st.sampled_from(NAMES), KPA, min_size=1, max_size=6),
    )


leaf = st.one_of(
    st.builds(lambda m: {"kind": "set", "kpa": m}, pmap()),
    st.builds(lambda m, d: {"kind": "ramp", "target_kpa": m, "duration_s": d}, pmap(), DUR),
    st.builds(lambda d: {"kind": "hold", "duration_s": d}, DUR),
    st.just({"kind": "capture"}),
    st.just({"kind": "vent"}),
)
steps = st.lists(
    st.one_of(
        leaf,
        st.builds(
            lambda n, body: {"kind": "repeat", "count": n, "steps": body},
            st.integers(1, 3),
            st.lists(leaf, min_size=1, max_size=3),
        ),
    ),
    min_size=1,
    max_size=8,
)


def flat(ss: list[dict]) -> list[dict]:
    out = []
    for s in ss:
        if s["kind"] == "repeat":
            for _ in range(s["count"]):
                out.extend(flat(s["steps"]))
        else:
            out.append(s)
    return out


def targets(s: dict) -> list[float]:
    m = s.get("kpa", s.get("target_kpa"))
    if isinstance(m, (int, float)):
        return [float(m)]
    if isinstance(m, list):
        return [float(x) for x in m]
    return [float(x) for x in m.values()]


@given(steps=steps, rate=RATES)
def test_commands_stay_within_segments_and_targets(arm, steps, rate):
    text = yaml.safe_dump({"name": "p", "rate_hz": rate, "limits": LOOSE, "steps": steps})
    c = compile_protocol(loads_protocol(text, "p.yaml"), arm)
    sch = c.schedule
    cmd = expand(sch)
    named = [x for s in flat(steps) if s["kind"] in ("set", "ramp") for x in targets(s)]
    given_max = max([0.0, *named])
    # nothing exceeds the largest pressure the protocol names, nothing goes negative
    assert cmd.min() >= 0.0
    assert cmd.max() <= given_max
    # within a segment every sample lies between its start and end; the last is the end
    i = 0
    for seg in sch.segments:
        part = cmd[i : i + seg.n_samples]
        lo = np.minimum(seg.start_kpa, seg.end_kpa)
        hi = np.maximum(seg.start_kpa, seg.end_kpa)
        assert np.all(part >= lo) and np.all(part <= hi)
        assert np.array_equal(part[-1], seg.end_kpa)
        i += seg.n_samples
    # segments chain: each starts where the previous ended, from 0 kPa
    prev = np.zeros(6)
    for seg in sch.segments:
        assert np.array_equal(seg.start_kpa, prev)
        prev = seg.end_kpa
    # durations add up: every timed step is its duration rounded to whole samples
    expect = 0
    for s in flat(steps):
        expect += math.floor(s["duration_s"] * rate + 0.5) if "duration_s" in s else 1
    assert sch.max_samples == expect
    s = summarize(c)
    assert s["n_samples"] == expect == sum(x["n_samples"] for x in s["steps"])
    assert s["total_duration_s"] == pytest.approx(expect / rate)
    np.testing.assert_array_equal(s["max_kpa"], cmd.max(axis=0))
    assert s["n_captures"] == sum(1 for x in flat(steps) if x["kind"] == "capture")


@given(steps=steps, scale=st.sampled_from([0.001, 0.01, 0.1, 0.5, 2.0]))
def test_time_scale_keeps_pressures_and_order(arm, steps, scale):
    text = yaml.safe_dump({"name": "p", "limits": LOOSE, "steps": steps})
    pf = loads_protocol(text, "p.yaml")
    full = compile_protocol(pf, arm)
    fast = compile_protocol(pf, arm, time_scale=scale)
    assert [s.label for s in fast.schedule.segments] == [s.label for s in full.schedule.segments]
    for a, b in zip(fast.schedule.segments, full.schedule.segments, strict=True):
        assert np.array_equal(a.end_kpa, b.end_kpa)
        assert a.n_samples >= 1
        if b.kind in ("ramp", "hold"):
            assert abs(a.n_samples - b.n_samples * scale) <= 1 + 1e-9 or a.n_samples == 1


@given(
    level=st.floats(1, 80).map(lambda x: round(x, 2)),
    dur=DUR,
    slew=st.floats(1, 500).map(lambda x: round(x, 2)),
)
def test_slew_limit_accepts_exactly_the_slow_enough_ramps(arm, level, dur, slew):
    text = yaml.safe_dump(
        {
            "name": "p",
            "limits": {"max_slew_kpa_s": slew},
            "steps": [{"kind": "ramp", "target_kpa": {"s1c1": level}, "duration_s": dur}],
        }
    )
    n = math.floor(dur * 100 + 0.5)
    slope = level / (n / 100)
    try:
        c = compile_protocol(loads_protocol(text, "p.yaml"), arm)
    except InputError as e:
        assert slope > slew
        line = next(i for i, t in enumerate(text.splitlines(), 1) if "duration_s:" in t)
        assert e.line == line and e.field == "steps[0].duration_s"
        return
    assert slope <= slew * (1 + 1e-9)
    steps_kpa = np.abs(np.diff(np.vstack([np.zeros(6), expand(c.schedule)]), axis=0))
    assert steps_kpa.max() * 100 <= slew * (1 + 1e-6)


@given(
    start=st.lists(KPA, min_size=6, max_size=6),
    end=st.lists(KPA, min_size=6, max_size=6),
    n=st.integers(1, 400),
)
def test_segment_command_is_exact_at_the_end_and_bounded(start, end, n):
    seg = Segment(0, "ramp", "r", np.array(start), np.array(end), n)
    lo, hi = np.minimum(start, end), np.maximum(start, end)
    for k in range(n):
        c = seg.command(k)
        assert np.all(c >= lo) and np.all(c <= hi)
    assert np.array_equal(seg.command(n - 1), np.array(end))
    mid = seg.command(n // 2 - 1) if n >= 2 else seg.command(0)
    f = (n // 2) / n if n >= 2 else 1.0
    np.testing.assert_allclose(mid, np.array(start) + (np.array(end) - np.array(start)) * f)


GROUPS = st.lists(
    st.lists(st.sampled_from(NAMES), min_size=1, max_size=3, unique=True),
    min_size=1,
    max_size=3,
)
PHASE = st.sampled_from([0, 0.05, 0.2])


@given(
    groups=GROUPS,
    levels=st.lists(st.integers(0, 80), min_size=1, max_size=4),
    reps=st.integers(1, 3),
    order=st.permutations(["group", "level", "repetition"]),
    rise=PHASE,
    hold=PHASE,
    vent=PHASE,
    rest=PHASE,
    settle=st.booleans(),
)
def test_sweeps_visit_every_point_once_and_capture_at_the_level(
    arm, groups, levels, reps, order, rise, hold, vent, rest, settle
):
    sweep = {
        "kind": "sweep",
        "name": "sw",
        "chambers": groups,
        "levels_kpa": levels,
        "repetitions": reps,
        "order": list(order),
        "rise_s": rise,
        "hold_s": hold,
        "vent_s": vent,
        "rest_s": rest,
    }
    if settle:
        sweep["settle"] = {"tol_kpa": 1, "settle_s": 0.05, "timeout_s": 0.3}
    text = yaml.safe_dump({"name": "p", "limits": LOOSE, "steps": [sweep]})
    c = compile_protocol(loads_protocol(text, "p.yaml"), arm)
    pts = [(s.tags["group"], s.tags["level_index"], s.tags["repetition"]) for s in c.steps]
    expect = {
        (g + 1, li + 1, r + 1)
        for g in range(len(groups))
        for li in range(len(levels))
        for r in range(reps)
    }
    assert len(pts) == len(expect) and set(pts) == expect
    # the outermost axis of `order` changes least often
    key = {"group": 0, "level": 1, "repetition": 2}
    seq = [tuple(p[key[a]] for a in order) for p in pts]
    assert seq == sorted(seq)
    caps = [s for s in c.schedule.segments if s.capture]
    assert len(caps) == len(expect)
    for seg in caps:
        want = np.zeros(6)
        want[[NAMES.index(n) for n in seg.tags["chambers"]]] = seg.tags["level_kpa"]
        np.testing.assert_array_equal(seg.start_kpa, want)
    per_point = (
        (math.floor(rise * 100 + 0.5) if rise else 1)
        + (30 if settle else 0)
        + 1
        + math.floor(hold * 100 + 0.5)
        + (math.floor(vent * 100 + 0.5) if vent else 1)
        + math.floor(rest * 100 + 0.5)
    )
    assert c.schedule.max_samples == per_point * len(expect)
    assert np.all(c.schedule.segments[-1].end_kpa == 0)


@given(
    groups=GROUPS,
    levels=st.lists(st.integers(1, 80), min_size=1, max_size=4),
    reps=st.integers(1, 2),
    mode=st.sampled_from(["hold", "down"]),
    rise=st.sampled_from([0.05, 0.2, 0.5, 1.0]),
    slew=st.sampled_from([None, 50, 100, 400]),
)
def test_staircases_and_loops_keep_the_slew_limit_and_vent_once_per_run(
    arm, groups, levels, reps, mode, rise, slew
):
    if mode == "down":
        levels = sorted(set(levels))
        assume(len(levels) >= 2)
    sweep = {
        "kind": "sweep",
        "name": "sw",
        "chambers": groups,
        "levels_kpa": levels,
        "repetitions": reps,
        "return": mode,
        "rise_s": rise,
        "hold_s": 0.05,
    }
    doc = {"name": "p", "steps": [sweep]}
    if slew is not None:
        doc["limits"] = {"max_slew_kpa_s": slew}
    text = yaml.safe_dump(doc, sort_keys=False)
    limit = 100.0 if slew is None else float(slew)  # None: the built-in rig's default
    run = list(levels) + (levels[-2::-1] if mode == "down" else [])
    moves = [abs(b - a) for a, b in zip([0, *run[:-1]], run, strict=True)]
    n = math.floor(rise * 100 + 0.5)
    fast = max(moves) * 100 / n > limit * (1 + 1e-9)
    try:
        c = compile_protocol(loads_protocol(text, "p.yaml"), arm)
    except InputError as e:
        assert fast and e.field == "steps[0].rise_s"
        return
    assert not fast
    # the points: group by group, repetition by repetition, the levels in a row
    pts = [(s.tags["group"], s.tags["repetition"], s.tags["level_kpa"]) for s in c.steps]
    assert pts == [
        (g + 1, r + 1, lv) for g in range(len(groups)) for r in range(reps) for lv in run
    ]
    if mode == "down":
        dirs = [s.tags["direction"] for s in c.steps[: len(run)]]
        assert dirs == ["up"] * len(levels) + ["down"] * (len(levels) - 1)
    segs = c.schedule.segments
    # one vent per run, as the last segment of the run's last point
    vents = [i for i, s in enumerate(segs) if s.kind == "vent"]
    last_points = [k * len(run) + len(run) - 1 for k in range(len(groups) * reps)]
    assert [segs[i].step_index for i in vents] == last_points
    # captures at the level, the group's other chambers at 0
    for seg in (s for s in segs if s.capture):
        want = np.zeros(6)
        want[[NAMES.index(x) for x in seg.tags["chambers"]]] = seg.tags["level_kpa"]
        np.testing.assert_array_equal(seg.start_kpa, want)
    # sample to sample, nothing but a vent changes faster than the limit (checked from the
    # commands the runner would send)
    prev = np.zeros(6)
    for seg in segs:
        for k in range(seg.n_samples):
            cmd = seg.command(k)
            if seg.kind != "vent":
                assert np.abs(cmd - prev).max() * 100 <= limit * (1 + 1e-9)
            prev = cmd
    assert np.all(prev == 0)


@given(
    level=st.floats(0.1, 80).map(lambda x: round(x, 2)),
    dur=st.one_of(st.none(), DUR),
    rate=RATES,
)
def test_without_a_slew_limit_the_rigs_default_decides(arm, level, dur, rate):
    """No limits.max_slew_kpa_s: a set jump (dur None) or a ramp is accepted exactly when it
    moves at most at the built-in rig's 100 kPa/s, and a refusal names the step's field."""
    step = (
        {"kind": "set", "kpa": {"s2c1": level}}
        if dur is None
        else {"kind": "ramp", "target_kpa": {"s2c1": level}, "duration_s": dur}
    )
    text = yaml.safe_dump({"name": "p", "rate_hz": rate, "steps": [step]})
    n = 1 if dur is None else math.floor(dur * rate + 0.5)
    assume(n >= 1)
    slope = level * rate / n
    try:
        c = compile_protocol(loads_protocol(text, "p.yaml"), arm)
    except InputError as e:
        assert slope > 100 * (1 + 1e-9)
        assert e.field == ("steps[0].kpa.s2c1" if dur is None else "steps[0].duration_s")
        assert "default slew limit (100 kPa/s" in str(e)
        return
    assert slope <= 100 * (1 + 1e-9)
    assert c.schedule.max_slew_kpa_s == 100.0 and "default slew limit" in c.warnings[0]
