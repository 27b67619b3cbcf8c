"""The shipped protocols compile against the built-in arm and do what their files say."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest

from armctl.protocol import compile_protocol, load_protocol, summarize
from tests._protocol_helpers import NAMES, expand, reference, shipped


@pytest.fixture(scope="module")
def arm():
    from armctl.model import load_arm

    return load_arm(None)


@pytest.fixture(scope="module")
def compiled(arm):
    return {p.name: compile_protocol(load_protocol(p), arm) for p in shipped()}


def test_the_five_protocols_ship():
    names = {p.name for p in shipped()}
    assert {
        "demo.yaml",
        "identification.yaml",
        "s-motion.yaml",
        "workspace-sweep.yaml",
        "hysteresis.yaml",
    } <= names


@pytest.mark.parametrize("path", shipped(), ids=lambda p: p.name)
def test_compiles_and_summary_matches_an_independent_walk(path, compiled):
    c = compiled[path.name]
    s = summarize(c)
    ref = reference(path)
    assert s["n_samples"] == ref["n_samples"] == c.schedule.max_samples
    assert s["total_duration_s"] == pytest.approx(ref["duration_s"])
    assert s["n_captures"] == ref["captures"]
    for name in NAMES:
        assert s["envelope_kpa"][name]["max"] == pytest.approx(ref["max_kpa"][name])
    # the envelope is also what the samples themselves reach
    cmd = expand(c.schedule)
    assert cmd.shape == (s["n_samples"], 6)
    np.testing.assert_allclose(cmd.max(axis=0), s["max_kpa"])
    np.testing.assert_allclose(cmd.min(axis=0), s["min_kpa"])
    assert cmd.min() >= 0
    # step durations add up to the total, and every step names a line of the file
    assert sum(st["n_samples"] for st in s["steps"]) == s["n_samples"]
    n_lines = len(path.read_text().splitlines())
    assert all(1 <= st["line"] <= n_lines for st in s["steps"])
    # no shipped protocol needs a warning (margin to the interlock, ends vented)
    assert s["warnings"] == []
    assert np.all(cmd[-1] == 0)


def test_demo_is_under_15_s(compiled):
    s = summarize(compiled["demo.yaml"])
    assert s["total_duration_s"] < 15.0
    assert s["n_captures"] >= 3


def _points(c, sweep: str):
    """(segment tags per sweep point) from the compiled schedule."""
    return [st for st in c.steps if st.kind == "sweep" and st.tags["sweep"] == sweep]


def test_identification_keeps_the_papers_design(compiled):
    c = compiled["identification.yaml"]
    pts = _points(c, "identification")
    assert len(pts) == 2 * 5 * 5
    seen = Counter((p.tags["segment"], p.tags["level_kpa"]) for p in pts)
    assert set(seen) == {(s, lv) for s in (1, 2) for lv in (40, 50, 60, 70, 80)}
    assert set(seen.values()) == {5}
    # segments are actuated separately: all of segment 1 before any of segment 2
    segs = [p.tags["segment"] for p in pts]
    assert segs == sorted(segs)
    assert {tuple(p.tags["chambers"]) for p in pts} == {("s1c1",), ("s2c1",)}
    reps = [p.tags["repetition"] for p in pts[:5]]
    assert reps == [1, 2, 3, 4, 5]
    # at each point's capture only that segment's chamber is at the level, others vented
    caps = [
        seg
        for seg in c.schedule.segments
        if seg.capture and seg.tags.get("sweep") == "identification"
    ]
    assert len(caps) == 50
    for seg in caps:
        ch = NAMES.index(seg.tags["chambers"][0])
        expect = np.zeros(6)
        expect[ch] = seg.tags["level_kpa"]
        np.testing.assert_array_equal(seg.start_kpa, expect)
        assert seg.tags["phase"] == "capture"


def _capture_kpa(c) -> list[tuple[dict, np.ndarray]]:
    return [(seg.tags, np.asarray(seg.start_kpa)) for seg in c.schedule.segments if seg.capture]


def test_identification_identifies_the_whole_arm(compiled):
    """At most 200 capture poses, up to 80 kPa: rest, every chamber alone (dense where the
    chambers balloon), pairs, whole segments, both segments together, mixed levels; every
    capture still and settled."""
    c = compiled["identification.yaml"]
    caps = _capture_kpa(c)
    assert 150 <= len(caps) <= 200
    kpa = np.array([k for _, k in caps])
    assert kpa.max() == 80.0 and kpa.min() == 0.0
    on = kpa > 0
    # rest poses, at the start and at the end
    rest = [i for i, (t, k) in enumerate(caps) if not k.any()]
    assert len(rest) >= 4 and rest[0] < 5 and rest[-1] == len(caps) - 1
    # every chamber alone at 10 or more levels, at least 6 of them from 60 kPa up
    for ch in range(6):
        levels = {float(k[ch]) for k, o in zip(kpa, on, strict=True) if o.sum() == 1 and o[ch]}
        assert len(levels) >= 10 and len({lv for lv in levels if lv >= 60}) >= 6, (ch, levels)
        # the steepest part of the ballooning (a level settles ~1.3 kPa under its command):
        # two levels between 76 and 79 kPa, 2 kPa apart (each gets a d(p) knot)
        assert len({lv for lv in levels if 76 <= lv < 80}) >= 2, (ch, levels)
    # two chambers of one segment together, each pair of each segment
    pairs = {
        tuple(np.flatnonzero(o))
        for o in on
        if o.sum() == 2 and len({int(i) // 3 for i in np.flatnonzero(o)}) == 1
    }
    assert len(pairs) == 6
    # ... and at unequal levels in each segment, the higher at 80 kPa and below it: what
    # ties d(p) at one level to d(p) at another (docs/analysis.md)
    uneven = [
        k
        for k, o in zip(kpa, on, strict=True)
        if o.sum() == 2 and len({int(i) // 3 for i in np.flatnonzero(o)}) == 1
        and len(set(k[o].tolist())) == 2
    ]
    for s in (0, 1):
        mine = [k[3 * s : 3 * s + 3] for k in uneven if k[3 * s : 3 * s + 3].any()]
        assert len(mine) >= 4 and {float(k.max()) for k in mine} >= {80.0, 77.0}, s
    # a whole segment at once
    assert {tuple(np.flatnonzero(o)) for o in on if o.sum() == 3} >= {(0, 1, 2), (3, 4, 5)}
    # both segments pressurised together: at equal and at different levels, at 80 kPa too
    both = [(o, k) for o, k in zip(on, kpa, strict=True) if o[:3].any() and o[3:].any()]
    assert len(both) >= 25  # 19 two-segment + 10 mixed (once: docs/analysis.md)
    assert any(len(set(k[o].tolist())) > 2 for o, k in both)  # mixed levels
    assert any(k.max() == 80.0 for _, k in both)
    # repeats: some poses are captured several times (noise, repeatability)
    reps = Counter(tuple(k.tolist()) for k in kpa)
    assert sum(n >= 2 for n in reps.values()) >= 10 and max(reps.values()) >= 5
    # every sweep capture follows a settle; every capture outside one a hold or settle
    segs = c.schedule.segments
    for i, seg in enumerate(segs):
        if seg.capture:
            assert segs[i - 1].kind in ("settle", "hold"), seg.label
            np.testing.assert_array_equal(segs[i - 1].end_kpa, seg.start_kpa)


def test_identification_staircases_rise_only(compiled):
    """The single-chamber sweep reaches every level from below (return: hold), so a
    hysteretic arm is measured on one branch; it vents after each chamber's 80 kPa."""
    c = compiled["identification.yaml"]
    pts = _points(c, "single-chamber")
    assert len(pts) == 6 * 12
    assert {p.tags["direction"] for p in pts} == {"up"}
    for k in range(6):
        run = pts[k * 12 : (k + 1) * 12]
        levels = [p.tags["level_kpa"] for p in run]
        assert levels == sorted(levels) and levels[-1] == 80
        assert len({tuple(p.tags["chambers"]) for p in run}) == 1


def test_s_motion_bends_the_segments_opposite_ways(compiled, arm):
    c = compiled["s-motion.yaml"]
    pts = _points(c, "s-motion")
    assert sorted(Counter(p.tags["level_kpa"] for p in pts).items()) == [
        (lv, 5) for lv in (40, 50, 60, 70, 80)
    ]
    caps = [seg for seg in c.schedule.segments if seg.capture]
    assert len(caps) == 25
    for seg in caps:
        fwd = arm.forward_pressures(seg.start_kpa)
        # bending directions in each segment's own frame point opposite ways
        phi = np.asarray(fwd.phi_rad)
        gap = abs((phi[1] - phi[0] + np.pi) % (2 * np.pi) - np.pi)
        assert gap == pytest.approx(np.pi, abs=1e-6)
        assert min(np.asarray(fwd.theta_rad)) > 0.05


def test_workspace_sweep_covers_each_segment_and_both(compiled):
    c = compiled["workspace-sweep.yaml"]
    single = _points(c, "single-segment")
    both = _points(c, "two-segment")
    assert len(single) == 12 * 4 and len(both) == 9 * 3
    assert {p.tags["segment"] for p in single} == {1, 2}
    assert all(p.tags["segments"] == [1, 2] and p.tags["segment"] is None for p in both)


def test_hysteresis_loops_up_and_down_without_venting(compiled):
    c = compiled["hysteresis.yaml"]
    pts = _points(c, "hysteresis")
    loop = [20, 40, 60, 80, 60, 40, 20]
    assert len(pts) == 2 * 3 * len(loop)
    # s1c1's three loops, then s2c1's: each loop up through the levels and back down
    for k in range(6):
        run = pts[k * 7 : (k + 1) * 7]
        assert [p.tags["level_kpa"] for p in run] == loop
        assert [p.tags["direction"] for p in run] == ["up"] * 4 + ["down"] * 3
        assert {p.tags["repetition"] for p in run} == {k % 3 + 1}
        assert {tuple(p.tags["chambers"]) for p in run} == {("s1c1",) if k < 3 else ("s2c1",)}
    assert "hysteresis s1c1 60 kPa down rep 1/3" in pts[4].label
    # the chamber is never vented inside a loop: one vent (and rest) per loop
    segs = [s for s in c.schedule.segments if s.tags.get("sweep") == "hysteresis"]
    assert sum(s.tags["phase"] == "vent" for s in segs) == 6
    assert sum(s.tags["phase"] == "fall" for s in segs) == 6 * 3
    cmd = expand(c.schedule)
    ch = [NAMES.index("s1c1"), NAMES.index("s2c1")]
    first_vent = next(i for i, s in enumerate(c.schedule.segments) if s.tags.get("phase") == "vent")
    before = sum(s.n_samples for s in c.schedule.segments[:first_vent])
    start = sum(s.n_samples for s in c.schedule.segments[:3])  # vent, rest, first rise
    assert cmd[start:before, ch[0]].min() >= 20.0  # the first loop stays at or above 20 kPa
    # at each capture only the group's chamber is at the point's level
    for seg in (s for s in segs if s.capture):
        expect = np.zeros(6)
        expect[NAMES.index(seg.tags["chambers"][0])] = seg.tags["level_kpa"]
        np.testing.assert_array_equal(seg.start_kpa, expect)
    # every move between levels respects the protocol's 50 kPa/s
    moving = [s for s in segs if s.tags["phase"] in ("rise", "fall")]
    for seg in moving:
        slope = np.abs(seg.end_kpa - seg.start_kpa).max() * c.schedule.rate_hz / seg.n_samples
        assert slope <= 50.0 * (1 + 1e-9)


@pytest.mark.parametrize("path", shipped(), ids=lambda p: p.name)
def test_time_scale_shrinks_every_duration(path, arm, compiled):
    fast = compile_protocol(load_protocol(path), arm, time_scale=0.01)
    full = compiled[path.name]
    assert len(fast.schedule.segments) == len(full.schedule.segments)
    for a, b in zip(fast.schedule.segments, full.schedule.segments, strict=True):
        assert a.n_samples == max(1, int(np.floor(b.n_samples * 0.01 + 0.5)))
        np.testing.assert_array_equal(a.end_kpa, b.end_kpa)
    # each segment shrinks 100x, up to rounding and the one-sample minimum
    slack = len(full.schedule.segments)
    assert fast.schedule.max_samples <= 0.01 * full.schedule.max_samples + slack
    assert summarize(fast)["nominal_duration_s"] == summarize(full)["total_duration_s"]


@pytest.mark.parametrize("path", shipped(), ids=lambda p: p.name)
def test_shipped_protocols_pass_the_rigs_default_slew_limit(path):
    """Without their own max_slew_kpa_s, every shipped protocol still compiles under the
    built-in rig's default (so the default protects without refusing the lab's protocols)."""
    import yaml

    from armctl.protocol import loads_protocol

    doc = yaml.safe_load(path.read_text(encoding="utf-8"))
    doc.setdefault("limits", {}).pop("max_slew_kpa_s", None)
    c = compile_protocol(loads_protocol(yaml.safe_dump(doc), path))
    assert c.schedule.meta["limits"]["max_slew_from"] == "rig"
    assert c.schedule.max_slew_kpa_s == 100.0
