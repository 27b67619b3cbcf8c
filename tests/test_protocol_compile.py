"""Compilation rules: pressure maps, each step kind, sweeps, limits, time scale, sources."""

from __future__ import annotations

import shutil
import textwrap
from importlib import resources

import numpy as np
import pytest

from armctl.errors import InputError
from armctl.protocol import compile_protocol, loads_protocol, summarize
from tests._protocol_helpers import expand


@pytest.fixture(scope="module")
def arm():
    from armctl.model import load_arm

    return load_arm(None)


def comp(text: str, arm, path="mem/p.yaml", **kw):
    return compile_protocol(loads_protocol(textwrap.dedent(text), path), arm, **kw)


def err(text: str, arm, **kw) -> InputError:
    with pytest.raises(InputError) as ei:
        comp(text, arm, **kw)
    return ei.value


def ends(c) -> list[list[float]]:
    return [seg.end_kpa.tolist() for seg in c.schedule.segments]


# -- pressure maps ---------------------------------------------------------------------------
@pytest.mark.parametrize(
    "spec, expect",
    [
        ("12", [12] * 6),
        ("[1, 2, 3, 4, 5, 6]", [1, 2, 3, 4, 5, 6]),
        ("{s2c3: 7}", [0, 0, 0, 0, 0, 7]),
        ("{4: 7, 1: 2}", [2, 0, 0, 7, 0, 0]),
        ("{s1: 5}", [5, 5, 5, 0, 0, 0]),
        ("{s2: [1, 2, 3]}", [0, 0, 0, 1, 2, 3]),
        ("{s2: {c2: 9, 3: 4}}", [0, 0, 0, 0, 9, 4]),
        ("{all: 3, s1c2: 30}", [3, 30, 3, 3, 3, 3]),
        ("{S1C1: 8}", [8, 0, 0, 0, 0, 0]),
    ],
)
def test_pressure_map_forms(arm, spec, expect):
    # max_step_kpa admits the deliberate one-sample jumps (set jumps are slew-tested below)
    text = f"name: t\nlimits: {{max_step_kpa: 30}}\nsteps:\n  - kind: set\n    kpa: {spec}\n"
    c = comp(text, arm)
    assert ends(c) == [[float(x) for x in expect]]


def test_set_keeps_chambers_it_does_not_name(arm):
    c = comp(
        """
        name: t
        limits: {max_step_kpa: 6}
        steps:
          - {kind: set, kpa: {s1c1: 5}}
          - {kind: set, kpa: {s2c2: 6}}
          - {kind: ramp, target_kpa: {s1c1: 0}, duration_s: 1}
        """,
        arm,
    )
    assert ends(c) == [[5, 0, 0, 0, 0, 0], [5, 0, 0, 0, 6, 0], [0, 0, 0, 0, 6, 0]]
    assert [s.kind for s in c.schedule.segments] == ["set", "set", "ramp"]
    assert [s.n_samples for s in c.schedule.segments] == [1, 1, 100]


def test_ramp_is_linear_and_reaches_its_target(arm):
    c = comp(
        "name: t\nsteps:\n  - {kind: ramp, target_kpa: {s1c2: 40}, duration_s: 0.5}\n",
        arm,
        rate_hz=20,
    )
    cmd = expand(c.schedule)
    assert cmd.shape == (10, 6)
    np.testing.assert_allclose(cmd[:, 1], np.arange(1, 11) * 4.0)
    assert np.all(cmd[:, [0, 2, 3, 4, 5]] == 0)


def test_ramp_by_rate_never_exceeds_the_rate(arm):
    c = comp(
        """
        name: t
        steps:
          - {kind: ramp, target_kpa: {s1c1: 10, s1c2: 25}, rate_kpa_s: 7}
        """,
        arm,
    )
    seg = c.schedule.segments[0]
    assert seg.n_samples == 358  # ceil(25 / 7 * 100)
    step = np.max(np.abs(np.diff(expand(c.schedule), axis=0)), axis=0)
    assert step.max() * 100 <= 7.0


def test_settle_hold_becomes_a_settle_segment(arm):
    c = comp(
        """
        name: t
        rate_hz: 200
        limits: {max_step_kpa: 1}
        steps:
          - kind: set
            kpa: 1
          - kind: hold
            settle: {tol_kpa: 1.5, settle_s: 0.25, timeout_s: 3}
        """,
        arm,
    )
    seg = c.schedule.segments[1]
    assert seg.kind == "settle"
    assert seg.n_samples == 600 and seg.settle_min_samples == 50
    assert seg.settle_tol_kpa == 1.5
    s = summarize(c)
    assert s["total_duration_s"] == pytest.approx(3.005)
    assert s["min_duration_s"] == pytest.approx(0.255)


def test_capture_marks_and_tags(arm):
    c = comp(
        """
        name: t
        limits: {max_step_kpa: 3}
        steps:
          - {kind: set, kpa: {s1c1: 3}}
          - {kind: capture, label: here, tags: {pose: bent}}
          - {kind: capture, label: longer, duration_s: 0.5}
        """,
        arm,
    )
    s = summarize(c)
    assert [(x["sample"], x["label"]) for x in s["captures"]] == [(1, "here"), (2, "longer")]
    assert s["captures"][0]["tags"] == {"pose": "bent"}
    assert s["captures"][0]["kpa"] == [3, 0, 0, 0, 0, 0]
    assert [seg.n_samples for seg in c.schedule.segments] == [1, 1, 50]


def test_vent_all_or_some_at_once_or_over_time(arm):
    c = comp(
        """
        name: t
        limits: {max_step_kpa: 4}
        steps:
          - {kind: set, kpa: 4}
          - {kind: vent, chambers: [s1c2, 6]}
          - {kind: vent, chambers: s2, duration_s: 0.2}
          - {kind: vent}
        """,
        arm,
    )
    assert ends(c)[1:] == [[4, 0, 4, 4, 4, 0], [4, 0, 4, 0, 0, 0], [0] * 6]
    assert [s.n_samples for s in c.schedule.segments] == [1, 1, 20, 1]
    assert [s.kind for s in c.schedule.segments] == ["set", "vent", "vent", "vent"]


def test_repeat_unrolls_with_labels_and_tags(arm):
    c = comp(
        """
        name: t
        steps:
          - kind: repeat
            count: 2
            steps:
              - kind: repeat
                count: 3
                steps:
                  - {kind: ramp, target_kpa: 2, duration_s: 0.1, label: up}
                  - {kind: vent}
        """,
        arm,
    )
    assert len(c.steps) == 12
    assert c.steps[0].label == "up [rep 1/2, rep 1/3]"
    assert c.steps[11].tags["repeat"] == [2, 3]
    assert [s.step_index for s in c.schedule.segments] == list(range(12))
    assert {s.line for s in c.steps} == {10, 11}


def test_sweep_order_phases_and_tags(arm):
    c = comp(
        """
        name: t
        steps:
          - kind: sweep
            name: sw
            chambers: [s1c2, [s2c1, s2c3]]
            levels_kpa: [10, 20]
            repetitions: 2
            order: [level, group, repetition]
            rise_s: 0.5
            settle: {tol_kpa: 1, settle_s: 0.1, timeout_s: 1}
            hold_s: 0.2
            vent_s: 0.3
            rest_s: 0.4
        """,
        arm,
    )
    pts = [(s.tags["level_kpa"], s.tags["group"], s.tags["repetition"]) for s in c.steps]
    assert pts == [(lv, g, r) for lv in (10, 20) for g in (1, 2) for r in (1, 2)]
    phases = [s.tags["phase"] for s in c.schedule.segments[:6]]
    assert phases == ["rise", "settle", "capture", "hold", "vent", "rest"]
    assert [s.n_samples for s in c.schedule.segments[:6]] == [50, 100, 1, 20, 30, 40]
    seg = c.schedule.segments[14]  # the capture of point 3: level 10, group 2, rep 1
    assert seg.capture and seg.tags["chambers"] == ["s2c1", "s2c3"]
    assert seg.tags["segment"] == 2 and seg.tags["segments"] == [2]
    np.testing.assert_array_equal(seg.start_kpa, [0, 0, 0, 10, 0, 10])
    assert seg.tags["sweep"] == "sw" and seg.tags["level_kpa"] == 10
    assert c.schedule.segments[4].kind == "vent"


def test_sweep_by_segments(arm):
    c = comp(
        """
        name: t
        steps:
          - kind: sweep
            name: sw
            segments: [2, 1]
            segment_chambers: [2, 3]
            levels_kpa: [30]
            rise_s: 0.5
        """,
        arm,
    )
    caps = [s for s in c.schedule.segments if s.capture]
    assert [s.tags["chambers"] for s in caps] == [["s2c2", "s2c3"], ["s1c2", "s1c3"]]
    assert [s.tags["segment"] for s in caps] == [2, 1]


# -- limits ----------------------------------------------------------------------------------
def test_set_jump_under_slew_needs_max_step(arm):
    text = """
    name: t
    limits: {max_slew_kpa_s: 50%s}
    steps:
      - {kind: set, kpa: {s1c1: 4}}
    """
    e = err(text % "", arm)
    assert "jump of 4 kPa" in str(e) and e.line == 5
    ok = comp(text % ", max_step_kpa: 4", arm)
    assert ends(ok) == [[4, 0, 0, 0, 0, 0]]
    e = err(text % ", max_step_kpa: 3.9", arm)
    assert "max_step_kpa" in str(e)
    # a jump small enough for the slew alone: 0.5 kPa in 10 ms = 50 kPa/s
    ok = comp((text % "").replace("s1c1: 4", "s1c1: 0.5"), arm)
    assert ends(ok) == [[0.5, 0, 0, 0, 0, 0]]


def test_slew_boundary_is_inclusive_and_checked_per_sample(arm):
    text = """
    name: t
    limits: {max_slew_kpa_s: 20}
    steps:
      - {kind: ramp, target_kpa: {s2c2: 40}, duration_s: %s}
    """
    comp(text % "2", arm)
    e = err(text % "1.99", arm)
    assert "slews at 20.1005 kPa/s" in str(e) and e.field == "steps[0].duration_s"


def test_max_step_bounds_ramps_too(arm):
    e = err(
        """
        name: t
        rate_hz: 10
        limits: {max_step_kpa: 2}
        steps:
          - {kind: ramp, target_kpa: 30, duration_s: 1}
        """,
        arm,
    )
    assert "changes by 3 kPa in one sample" in str(e)


def test_vent_is_exempt_from_slew(arm):
    c = comp(
        """
        name: t
        limits: {max_slew_kpa_s: 10, max_step_kpa: 0.1}
        steps:
          - {kind: ramp, target_kpa: 60, duration_s: 6}
          - {kind: vent}
        """,
        arm,
    )
    assert ends(c)[-1] == [0] * 6


def test_rate_override_changes_the_set_jump_slew(arm):
    text = """
    name: t
    limits: {max_slew_kpa_s: 100}
    steps:
      - {kind: set, kpa: {s1c1: 1}}
    """
    comp(text, arm, rate_hz=100)
    e = err(text, arm, rate_hz=200)
    assert "200 kPa/s" in str(e)


def test_limits_are_checked_at_nominal_timing(arm):
    text = """
    name: t
    limits: {max_slew_kpa_s: 10}
    steps:
      - {kind: ramp, target_kpa: 40, duration_s: 4}
      - {kind: hold, duration_s: 0.004}
    """
    # fine at nominal timing ...
    c = comp(text.replace("0.004", "1"), arm, time_scale=0.001)
    assert [s.n_samples for s in c.schedule.segments] == [1, 1]  # one-sample minimum
    assert c.schedule.meta["time_scale"] == 0.001
    # ... and a duration below one sample is refused at nominal timing, whatever the scale
    e = err(text, arm, time_scale=10)
    assert "shorter than one sample" in str(e) and e.line == 6


def test_per_chamber_limits_become_the_interlock_vector(arm):
    c = comp(
        """
        name: t
        limits:
          max_pressure_kpa: {all: 70, s2: 50, s2c3: 45}
        steps:
          - {kind: vent}
        """,
        arm,
    )
    np.testing.assert_array_equal(c.schedule.max_pressure_kpa, [70, 70, 70, 50, 50, 45])
    assert summarize(c)["limits"]["max_pressure_kpa"] == [70, 70, 70, 50, 50, 45]


def test_unspecified_chambers_get_the_default_limit(arm):
    c = comp("name: t\nlimits: {max_pressure_kpa: {s1c1: 30}}\nsteps: [{kind: vent}]\n", arm)
    np.testing.assert_array_equal(c.schedule.max_pressure_kpa, [30, 100, 100, 100, 100, 100])


def test_zero_limit_is_refused(arm):
    e = err("name: t\nlimits: {max_pressure_kpa: 0}\nsteps: [{kind: vent}]\n", arm)
    assert "above 0" in str(e) and e.line == 2


def test_bad_flags(arm):
    text = "name: t\nsteps: [{kind: vent}]\n"
    for kw in ({"time_scale": 0}, {"time_scale": float("nan")}, {"rate_hz": -1}):
        e = err(text, arm, **kw)
        assert e.field in ("time_scale", "rate_hz") and e.exit_code == 2
    assert err(text, arm, rate_hz=20000).field == "rate_hz"


# -- warnings --------------------------------------------------------------------------------
def test_warnings(arm):
    c = comp(
        """
        name: t
        limits: {max_pressure_kpa: 60, max_step_kpa: 58}
        steps:
          - {kind: set, kpa: {s1c1: 58, s2c1: 0.5}}
        """,
        arm,
    )
    w = " | ".join(c.warnings)
    assert "s1c1 is commanded up to 58 kPa, within 5%" in w
    assert "s2c1 is commanded between 0 and 1 kPa" in w
    assert "ends pressurised" in w
    assert summarize(c)["warnings"] == c.warnings


# -- files and sources -----------------------------------------------------------------------
def test_arm_and_rig_paths_are_relative_to_the_protocol(tmp_path):
    src = resources.files("armctl.data").joinpath("default_arm.yaml")
    (tmp_path / "arms").mkdir()
    with resources.as_file(src) as f:
        shutil.copy(f, tmp_path / "arms" / "mine.yaml")
    rig = tmp_path / "rig.yaml"
    rig.write_text("name: r\ndefaults: {part: ITV0010-2BL}\nchannels: [{}, {}, {}, {}, {}, {}]\n")
    p = tmp_path / "sub" / "p.yaml"
    p.parent.mkdir()
    p.write_text("name: t\narm: ../arms/mine.yaml\nrig: ../rig.yaml\nsteps: [{kind: vent}]\n")
    from armctl.protocol import load_protocol

    c = compile_protocol(load_protocol(p))
    assert str(c.arm.source).endswith("mine.yaml")
    assert c.rig.channels[0].max_kpa == 100
    s = summarize(c)
    assert s["arm"].endswith("mine.yaml") and s["rig"].endswith("rig.yaml")
    # an explicit arm path or rig wins over the protocol's
    c2 = compile_protocol(load_protocol(p), arm_path=tmp_path / "arms" / "mine.yaml", rig=None)
    assert c2.arm.n_chambers == 6


def test_bad_arm_file_is_named(tmp_path):
    (tmp_path / "arm.yaml").write_text("segments: nope\n")
    p = tmp_path / "p.yaml"
    p.write_text("name: t\narm: arm.yaml\nsteps: [{kind: vent}]\n")
    from armctl.protocol import load_protocol

    with pytest.raises(InputError) as ei:
        compile_protocol(load_protocol(p))
    assert "arm.yaml" in str(ei.value) and ei.value.exit_code == 2


def test_segment_sources_point_at_the_yaml(arm):
    c = comp(
        """
        name: t
        steps:
          - kind: ramp
            target_kpa: 2
            duration_s: 1
          - kind: sweep
            name: s
            chambers: [s1c1]
            levels_kpa: [5]
            rise_s: 0.5
        """,
        arm,
    )
    file, line, fld = c.segment_source(0)
    assert (file, line, fld) == ("mem/p.yaml", 6, "steps[0].duration_s")
    assert c.segment_source(1)[1:] == (11, "steps[1].rise_s")
    assert c.segment_source(2)[1] == 7  # capture: the sweep step itself


def test_schedule_meta_and_summary_shape(arm):
    c = comp(
        """
        name: meta
        description: d
        metadata: {operator: ada, run: 3}
        steps:
          - {kind: set, kpa: 1, label: one}
          - {kind: vent}
        """,
        arm,
    )
    m = c.schedule.meta
    assert m["protocol"] == "meta" and m["metadata"] == {"operator": "ada", "run": 3}
    assert m["chambers"] == ["s1c1", "s1c2", "s1c3", "s2c1", "s2c2", "s2c3"]
    assert [s["label"] for s in m["steps"]] == ["one", "vent all"]
    s = summarize(c)
    for key in (
        "steps",
        "total_duration_s",
        "envelope_kpa",
        "n_samples",
        "captures",
        "rate_hz",
        "chambers",
    ):
        assert key in s
    assert s["steps"][0] == {
        "index": 0,
        "kind": "set",
        "label": "one",
        "line": 6,
        "field": "steps[0]",
        "start_sample": 0,
        "n_samples": 1,
        "duration_s": 0.01,
        "min_duration_s": 0.01,
        "nominal_duration_s": 0.01,
        "tags": {},
    }
    import json

    json.dumps(s, allow_nan=False)


def test_size_bound_is_checked_before_unrolling(arm):
    from armctl.protocol.compiler import MAX_SEGMENTS

    text = """
    name: t
    steps:
      - kind: vent
      - kind: repeat
        count: %d
        steps: [{kind: set, kpa: 1}, {kind: vent}]
    """
    e = err(text % (MAX_SEGMENTS // 2), arm)  # one more than the bound with the first vent
    assert e.line == 6 and f"more than {MAX_SEGMENTS}" in str(e)
    c = comp(text % 500, arm)
    assert len(c.schedule.segments) == 1001


# -- the rig's default slew limit ------------------------------------------------------------
def _rig_file(tmp_path, slew: str) -> str:
    p = tmp_path / "rig.yaml"
    p.write_text(
        f"name: r\ndefault_max_slew_kpa_s: {slew}\nchannels: [{{}}, {{}}, {{}}, {{}}, {{}}, {{}}]\n"
    )
    return str(p)


def test_a_protocol_without_a_slew_limit_gets_the_rigs_default(arm):
    c = comp("name: t\nsteps:\n  - {kind: ramp, target_kpa: {s1c1: 50}, duration_s: 0.5}\n", arm)
    assert c.rig.default_max_slew_kpa_s == 100.0
    assert c.schedule.max_slew_kpa_s == 100.0
    lim = c.schedule.meta["limits"]
    assert (lim["max_slew_kpa_s"], lim["max_slew_from"]) == (100.0, "rig")
    s = summarize(c)
    assert (s["limits"]["max_slew_kpa_s"], s["limits"]["max_slew_from"]) == (100.0, "rig")
    assert "no limits.max_slew_kpa_s" in c.warnings[0]
    assert "100 kPa/s" in c.warnings[0] and "rig built-in" in c.warnings[0]
    # the protocol's own limit wins, with no warning
    c = comp(
        "name: t\nlimits: {max_slew_kpa_s: 400}\n"
        "steps:\n  - {kind: ramp, target_kpa: {s1c1: 50}, duration_s: 0.125}\n",
        arm,
    )
    assert c.schedule.max_slew_kpa_s == 400.0
    assert c.schedule.meta["limits"]["max_slew_from"] == "protocol"
    assert not any("max_slew_kpa_s" in w for w in c.warnings)


def test_the_default_refuses_a_one_sample_jump_and_fast_ramps(arm):
    e = err("name: t\nsteps:\n  - {kind: set, kpa: {s1c1: 60}}\n", arm)
    assert "6000 kPa/s" in str(e) and "default_max_slew_kpa_s" in str(e)
    assert e.field == "steps[0].kpa.s1c1" and e.line == 3 and e.exit_code == 2
    e = err("name: t\nsteps:\n  - {kind: ramp, target_kpa: {s1c1: 50}, duration_s: 0.49}\n", arm)
    assert "102.041 kPa/s" in str(e) and e.field == "steps[0].duration_s"
    # max_step_kpa keeps its meaning: set jumps up to it are accepted whatever the slew
    c = comp("name: t\nlimits: {max_step_kpa: 5}\nsteps:\n  - {kind: set, kpa: {s1c1: 5}}\n", arm)
    assert ends(c) == [[5, 0, 0, 0, 0, 0]]
    assert "max_step_kpa" in str(
        err("name: t\nlimits: {max_step_kpa: 5}\nsteps:\n  - {kind: set, kpa: {s1c1: 6}}\n", arm)
    )
    # venting stays exempt
    c = comp(
        "name: t\nsteps:\n  - {kind: ramp, target_kpa: 80, duration_s: 0.8}\n  - {kind: vent}\n",
        arm,
    )
    assert ends(c)[-1] == [0] * 6


def test_the_default_comes_from_the_rig_file(arm, tmp_path):
    rig = _rig_file(tmp_path, "20")
    text = "name: t\nsteps:\n  - {kind: ramp, target_kpa: {s2c2: 40}, duration_s: %s}\n"
    c = comp(text % "2", arm, rig=rig)
    assert c.schedule.max_slew_kpa_s == 20.0 and rig in c.warnings[0]
    e = err(text % "1.5", arm, rig=rig)
    assert "26.6667 kPa/s" in str(e) and f"rig {rig}" in str(e)


@pytest.mark.parametrize("value", ["-5", "0", ".nan", ".inf", "fast", "true"])
def test_bad_rig_defaults_are_exit_2_naming_the_rig_field(arm, tmp_path, value, capsys):
    rig = _rig_file(tmp_path, value)
    e = err("name: t\nsteps: [{kind: vent}]\n", arm, rig=rig)
    assert e.exit_code == 2 and e.file == rig and e.line == 2
    assert e.field == "default_max_slew_kpa_s"
    from armctl.cli.main import main

    p = tmp_path / "p.yaml"
    p.write_text("name: t\nsteps: [{kind: vent}]\n")
    with pytest.raises(SystemExit) as ei:
        main(["run", str(p), "--rig", rig, "--dry-run"])
    assert ei.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and f"{rig}:2:" in lines[0] and "default_max_slew_kpa_s" in lines[0]


def test_a_rig_object_with_a_bad_default_is_refused(arm):
    from armctl.hal.rig import load_rig

    rig = load_rig(None)
    rig.default_max_slew_kpa_s = float("nan")  # assigned after validation
    e = err("name: t\nsteps: [{kind: vent}]\n", arm, rig=rig)
    assert e.field == "default_max_slew_kpa_s" and e.exit_code == 2


# -- sweeps: staircase, hysteresis loop, per-group levels ------------------------------------
def _sweep_points(c) -> list[tuple]:
    return [
        (s.tags["chambers"], s.tags["level_kpa"], s.tags.get("direction"), s.tags["repetition"])
        for s in c.steps
    ]


def test_staircase_goes_level_to_level_and_vents_at_the_end(arm):
    c = comp(
        """
        name: t
        limits: {max_slew_kpa_s: 50}
        steps:
          - kind: sweep
            name: stairs
            chambers: [s1c2]
            levels_kpa: [10, 30, 20]
            return: hold
            repetitions: 2
            rise_s: 0.6
            hold_s: 0.2
            vent_s: 0.3
            rest_s: 0.4
        """,
        arm,
    )
    assert _sweep_points(c) == [
        (["s1c2"], lv, d, r) for r in (1, 2) for lv, d in ((10, "up"), (30, "up"), (20, "down"))
    ]
    phases = [(s.step_index, s.tags["phase"]) for s in c.schedule.segments]
    # no vent inside a staircase: rise, capture, hold per level, then vent and rest once
    assert phases[:11] == [
        (0, "rise"), (0, "capture"), (0, "hold"),
        (1, "rise"), (1, "capture"), (1, "hold"),
        (2, "fall"), (2, "capture"), (2, "hold"), (2, "vent"), (2, "rest"),
    ]  # fmt: skip
    moves = [s for s in c.schedule.segments if s.tags["phase"] in ("rise", "fall")]
    assert [(s.start_kpa[1], s.end_kpa[1], s.n_samples) for s in moves[:3]] == [
        (0, 10, 60),
        (10, 30, 60),
        (30, 20, 60),
    ]
    caps = [s for s in c.schedule.segments if s.capture]
    assert [s.start_kpa[1] for s in caps] == [10, 30, 20] * 2
    assert [s.label for s in c.steps[:3]] == [
        "stairs s1c2 10 kPa up rep 1/2",
        "stairs s1c2 30 kPa up rep 1/2",
        "stairs s1c2 20 kPa down rep 1/2",
    ]
    # per step: 60 + 1 + 20 samples, plus vent and rest on the last of each run
    assert c.schedule.max_samples == 2 * (3 * 81 + 30 + 40)


def test_hysteresis_loop_goes_up_and_back_down(arm):
    c = comp(
        """
        name: t
        limits: {max_slew_kpa_s: 50}
        steps:
          - kind: sweep
            name: loop
            segments: [2, 1]
            levels_kpa: [20, 40, 60]
            return: down
            rise_s: 0.4
            settle: {tol_kpa: 1, settle_s: 0.1, timeout_s: 1}
        """,
        arm,
    )
    loop = [(20, "up"), (40, "up"), (60, "up"), (40, "down"), (20, "down")]
    assert _sweep_points(c) == [([g], lv, d, 1) for g in ("s2c1", "s1c1") for lv, d in loop]
    assert [s.tags["level_index"] for s in c.steps[:5]] == [1, 2, 3, 2, 1]
    vents = [s for s in c.schedule.segments if s.kind == "vent"]
    assert [s.step_index for s in vents] == [4, 9]  # one vent per loop, after its last point
    cmd = expand(c.schedule)
    n_loop = sum(s.n_samples for s in c.schedule.segments if s.step_index < 5)
    assert cmd[39 : n_loop - 1, 3].min() == pytest.approx(20.0)  # s2c1 never vented in its loop
    assert np.all(cmd[:n_loop, :3] == 0)
    # the rise from 0 kPa and each move of 20 kPa take rise_s: 50 kPa/s
    steps_kpa = np.abs(np.diff(np.vstack([np.zeros(6), cmd]), axis=0))
    vent_rows = np.concatenate(
        [
            np.arange(a, a + s.n_samples)
            for a, s in zip(
                np.cumsum([0] + [s.n_samples for s in c.schedule.segments])[:-1],
                c.schedule.segments,
                strict=True,
            )
            if s.kind == "vent"
        ]
    )
    steps_kpa[vent_rows] = 0
    assert steps_kpa.max() * 100 <= 50 * (1 + 1e-9)


def test_hysteresis_needs_rising_levels_and_level_last(arm):
    text = """
    name: t
    limits: {max_slew_kpa_s: 50}
    steps:
      - kind: sweep
        name: loop
        chambers: [s1c1]
        levels_kpa: [20, 40, 30]
        return: down
        rise_s: 1
    """
    e = err(text, arm)
    assert e.field == "steps[0].levels_kpa[2]" and "must rise" in str(e) and e.line == 8
    e = err(text.replace("[20, 40, 30]", "[20]"), arm)
    assert "at least two levels" in str(e) and e.field == "steps[0].levels_kpa"
    e = err(
        text.replace("[20, 40, 30]", "[20, 40]").rstrip()
        + "\n        order: [level, group, repetition]\n",
        arm,
    )
    assert e.field == "steps[0].order" and "order must end with level" in str(e)
    # an explicit order that ends with level is fine: repetition outermost here
    c = comp(
        text.replace("[20, 40, 30]", "[20, 40]")
        .replace("chambers: [s1c1]", "chambers: [s1c1, s1c2]")
        .rstrip()
        + "\n        repetitions: 2\n        order: [repetition, group, level]\n",
        arm,
    )
    assert [(p[0][0], p[3]) for p in _sweep_points(c)] == [
        (ch, r) for r in (1, 2) for ch in ("s1c1", "s1c2") for _ in range(3)
    ]


def test_moves_between_levels_are_slew_checked(arm):
    text = """
    name: t
    limits: {max_slew_kpa_s: 50%s}
    steps:
      - kind: sweep
        name: stairs
        chambers: [s1c1]
        levels_kpa: [20, 60]
        return: hold
        rise_s: %s
    """
    comp(text % ("", "0.8"), arm)  # 40 kPa in 0.8 s
    e = err(text % ("", "0.5"), arm)  # 40 kPa in 0.5 s: the move between the levels
    assert "80 kPa/s (40 kPa in 0.5 s)" in str(e) and e.field == "steps[0].rise_s"
    # rise_s: 0 moves in one sample, checked as a set jump: named at the level
    e = err(text % (", max_step_kpa: 30", "0"), arm)
    assert "changes by 40 kPa in one sample" in str(e) and e.field == "steps[0].levels_kpa[1]"
    c = comp(text % (", max_step_kpa: 40", "0"), arm)
    assert [s.n_samples for s in c.schedule.segments if s.tags["phase"] in ("rise", "fall")] == [
        1,
        1,
    ]


def test_per_group_levels(arm):
    c = comp(
        """
        name: t
        limits: {max_slew_kpa_s: 100}
        steps:
          - kind: sweep
            name: own
            levels_kpa:
              s1c1: [20, 40]
              s2c2+s2c3: [10, 30, 50]
              4: [15]
            rise_s: 1
        """,
        arm,
    )
    assert [(p[0], p[1]) for p in _sweep_points(c)] == [
        (["s1c1"], 20),
        (["s1c1"], 40),
        (["s2c2", "s2c3"], 10),
        (["s2c2", "s2c3"], 30),
        (["s2c2", "s2c3"], 50),
        (["s2c1"], 15),
    ]
    assert [s.tags["group"] for s in c.steps] == [1, 1, 2, 2, 2, 3]
    assert [s.tags["level_index"] for s in c.steps] == [1, 2, 1, 2, 3, 1]
    assert all("direction" not in s.tags for s in c.steps)  # return: vent, as before
    caps = [s for s in c.schedule.segments if s.capture]
    np.testing.assert_array_equal(caps[3].start_kpa, [0, 0, 0, 0, 30, 30])
    assert c.steps[3].label == "own s2c2+s2c3 30 kPa rep 1/1"


def test_per_group_levels_with_the_level_axis_outermost(arm):
    c = comp(
        """
        name: t
        steps:
          - kind: sweep
            name: own
            levels_kpa: {s1c1: [20, 40], s2c1: [10, 30, 50]}
            order: [level, group, repetition]
            rise_s: 1
        """,
        arm,
    )
    assert [(p[0][0], p[1]) for p in _sweep_points(c)] == [
        ("s1c1", 20), ("s2c1", 10), ("s1c1", 40), ("s2c1", 30), ("s2c1", 50)
    ]  # fmt: skip


def test_per_group_level_errors_name_the_entry(arm):
    base = """
    name: t
    steps:
      - kind: sweep
        name: own
        levels_kpa:
          s1c1: [20, 40]
          %s
        rise_s: 1
    """
    e = err(base % "s3c1: [10]", arm)
    assert e.field == "steps[0].levels_kpa.s3c1" and e.line == 8 and "unknown chamber" in str(e)
    e = err(base % "s2c1: [10, 90]", arm)
    assert e.field == "steps[0].levels_kpa.s2c1[1]" and "90 kPa" in str(e)
    e = err(base % "s2c1: []", arm)
    assert e.field == "steps[0].levels_kpa.s2c1" and e.line == 8
    e = err(base % "s2c1+: [10]", arm)
    assert "joins chambers with '+'" in str(e)
    e = err(
        base.replace("levels_kpa:", "chambers: [s1c1]\n        levels_kpa:") % "s2c1: [10]", arm
    )
    assert "leave out chambers and segments" in str(e)
    e = err(
        base.replace("levels_kpa:\n          s1c1: [20, 40]\n          %s", "levels_kpa: 20"), arm
    )
    assert e.field == "steps[0].levels_kpa" and "a list of levels" in str(e)


def test_unknown_return_mode_is_named(arm):
    e = err(
        "name: t\nsteps:\n  - kind: sweep\n    name: s\n    chambers: [s1c1]\n"
        "    levels_kpa: [1]\n    return: up\n",
        arm,
    )
    assert e.field == "steps[0].return" and e.line == 7 and "'vent', 'hold' or 'down'" in str(e)


def test_sweep_labels_do_not_repeat_the_group(arm):
    c = comp(
        """
        name: t
        steps:
          - kind: sweep
            name: s2c1
            chambers: [s2c1]
            levels_kpa: [20]
            rise_s: 1
          - kind: sweep
            name: each
            label: s1c1 sweep
            chambers: [s1c1, s1c2]
            levels_kpa: [20]
            rise_s: 1
        """,
        arm,
    )
    assert [s.label for s in c.steps] == [
        "s2c1 20 kPa rep 1/1",
        "s1c1 sweep 20 kPa rep 1/1",
        "s1c1 sweep s1c2 20 kPa rep 1/1",
    ]
    seg_labels = [s.label for s in c.schedule.segments]
    assert seg_labels[:2] == ["s2c1 20 kPa rep 1/1 rise", "s2c1 20 kPa rep 1/1 capture"]
    assert not any("s2c1 s2c1" in lb for lb in seg_labels)
