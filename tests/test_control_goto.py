"""Closed-loop goto on the fake rig with the simulated true arm (ballooning, marker offset,
Table I noise), through the library: convergence across the workspace, the log it leaves,
limits checked from the log, an unreachable target, a tracker that loses the tip."""

from __future__ import annotations

import numpy as np
import pytest
from _run_helpers import assert_safe_end, commands, read_log, validate_all

from armctl.control import goto
from armctl.errors import InputError

FAST = {"time_scale": 0.25, "rate_hz": 200.0}  # the fake rig 4x faster (regulators, tracker)


def _true_tip(p):
    from armctl.sim.truearm import load_true_arm

    ta = load_true_arm()
    pos = ta.positions(np.asarray(p, float))[-1]
    off = ta.config.tracker.marker_offset_mm
    assert off  # the target is where the tip marker is: a point the real arm reaches
    return pos


@pytest.mark.parametrize(
    "pressures",
    [
        [40, 0, 0, 0, 50, 0],  # low pressure, open-loop error a few mm
        [20, 60, 0, 0, 70, 30],  # far out to the side
        [78, 0, 0, 0, 78, 78],  # the 80 kPa region: ballooning the model does not know
    ],
)
def test_goto_converges_across_the_workspace(tmp_path, pressures):
    target = _true_tip(pressures)
    out = tmp_path / "g.mcap"
    res = goto(target, out=out, tolerance_mm=0.5, **FAST)
    d = res.to_dict()
    assert res.exit_code == 0, d["reason"]
    assert d["ok"] and d["converged"] and d["reachable"] and d["stopped"] == "converged"
    assert d["final_error_mm"] <= 0.5 < d["open_loop_error_mm"]
    assert d["iterations"] == len(d["errors_mm"]) - 1 <= 15
    assert np.linalg.norm(np.subtract(d["tip_mm"], target)) == pytest.approx(d["final_error_mm"])
    if max(pressures) >= 78:
        assert d["open_loop_error_mm"] > 5.0  # the region where open loop fails
    # the log: a complete run with one /control/error per iteration
    log, topics = assert_safe_end(out, 0)
    validate_all(out)
    errs = [o for _, o in topics["/control/error"]]
    assert [e["iteration"] for e in errs] == list(range(len(d["errors_mm"])))
    assert [e["error_norm_mm"] for e in errs] == pytest.approx(d["errors_mm"])
    assert errs[-1]["decision"] == "converged" and errs[-1]["next_command_kpa"] is None
    assert all(e["jacobian_condition"] > 1 for e in errs)
    (tgt,) = [o for _, o in topics["/control/target"]]
    assert tgt["target_mm"] == pytest.approx(list(target)) and tgt["reachable"]
    # limits, checked from what was commanded and measured
    cmds = commands(topics)
    kpa = np.array([c["kpa"] for c in cmds[:-1]])  # the final zero command is the vent
    assert kpa.min() >= 0.0 and kpa.max() <= 80.0 + 1e-9
    steps = np.abs(np.diff(np.vstack([np.zeros(6), kpa]), axis=0))
    assert steps.max() <= 2.0 + 1e-9
    measured = np.array([o["kpa"] for _, o in topics["/pressure/measured"]], dtype=float)
    assert np.nanmax(measured) < 100.0
    # every correction stayed inside the calibrated range and the per-iteration cap
    nxt = [e["next_command_kpa"] for e in errs[:-1]]
    for e, n in zip(errs[:-1], nxt, strict=True):
        assert min(n) >= 0.0 and max(n) <= 80.0
        assert np.max(np.abs(np.subtract(n, e["command_kpa"]))) <= 10.0 + 1e-9


def test_an_unreachable_target_gets_the_nearest_point_and_says_so(tmp_path):
    out = tmp_path / "far.mcap"
    res = goto([0.0, 0.0, 400.0], out=out, **FAST)
    d = res.to_dict()
    assert res.exit_code == 0 and d["ok"], d["reason"]
    assert d["reachable"] is False and d["converged"] is False and d["stopped"] == "nearest"
    assert d["final_error_mm"] > 50 and d["ik"]["reachable"] is False
    assert d["tip_mm"][2] > 300  # stretched straight up, as near as it gets
    assert_safe_end(out, 0)


def test_the_tracker_losing_the_tip_mid_loop_ends_in_the_safe_state(tmp_path):
    ta = tmp_path / "lossy.yaml"
    ta.write_text("tracker:\n  marker_offset_mm: [0, 0, 2.4]\n  lose_tip_after_s: 0.5\n")
    out = tmp_path / "lost.mcap"
    res = goto(_true_tip([20, 60, 0, 0, 70, 30]), out=out, true_arm=ta, **FAST)
    d = res.to_dict()
    assert res.exit_code == 1 and not d["ok"]
    assert "lost the tip" in d["reason"]
    log, topics = assert_safe_end(out, 1)
    assert "lost the tip" in log.metadata()["run_status"]["reason"]
    from armctl.log.topics import marker_names, markers_layout

    tip = marker_names(markers_layout(log)).index("tip")
    seen = ~np.isnan(log.table("/markers/measured")["position_mm"][:, 3 * tip])
    assert seen[0] and not seen.all()  # seen, then lost (NaN: not seen)


def test_the_iteration_limit_is_exit_1_with_the_best_point(tmp_path):
    out = tmp_path / "limit.mcap"
    res = goto(_true_tip([78, 0, 0, 0, 78, 78]), out=out, max_iterations=1,
               tolerance_mm=0.01, **FAST)
    d = res.to_dict()
    assert res.exit_code == 1 and d["stopped"] == "iteration limit" and not d["converged"]
    assert d["final_error_mm"] == pytest.approx(min(d["errors_mm"]))
    assert "did not converge" in d["reason"]
    assert_safe_end(out, 1)


@pytest.mark.parametrize(
    ("target", "opts", "field"),
    [
        ([0, 0, float("nan")], {}, "target_mm"),
        ([0, 0], {}, "target_mm"),
        ([0, 0, 150], {"tolerance_mm": 0}, "--tolerance-mm"),
        ([0, 0, 150], {"max_iterations": 0}, "--max-iterations"),
        ([0, 0, 150], {"tracker": "laser"}, "--tracker"),
        ([0, 0, 150], {"time_scale": 0.5, "backend": "itv0030"}, "--time-scale"),
        ([0, 0, 150], {"out": "x.txt"}, "--out"),
        ([0, 0, 150], {"max_pressure_kpa": -1}, "--max-pressure-kpa"),
    ],
)
def test_invalid_input_is_refused_before_anything_moves(tmp_path, target, opts, field):
    opts = {"out": tmp_path / "x.mcap", **opts}
    if isinstance(opts["out"], str):
        opts["out"] = tmp_path / opts["out"]
    with pytest.raises(InputError) as e:
        goto(target, **opts)
    assert e.value.field == field
    assert not list(tmp_path.iterdir())  # no log written


def test_an_existing_log_is_refused_unless_forced(tmp_path):
    out = tmp_path / "old.mcap"
    out.write_bytes(b"keep me")
    with pytest.raises(InputError, match="already exists"):
        goto([0.0, 0.0, 400.0], out=out, **FAST)
    assert out.read_bytes() == b"keep me"
    res = goto([0.0, 0.0, 400.0], out=out, force=True, **FAST)
    assert res.exit_code == 0
    read_log(out)  # replaced by a real log
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".part")]


def test_learn_writes_an_arm_whose_open_loop_starts_closer(tmp_path):
    from armctl.model import load_arm
    from armctl.sim.truearm import load_true_arm

    learned = tmp_path / "learned.yaml"
    res = goto(_true_tip([30, 30, 10, 10, 40, 25]), out=tmp_path / "a.mcap", learn=learned,
               **FAST)
    assert res.exit_code == 0, res.reason
    rep = res.to_dict()["learned"]
    assert rep["path"] == str(learned) and rep["observations"] == len(res.outcome.history)
    assert rep["rms_after_mm"] < rep["rms_before_mm"]
    new, old = load_arm(learned), load_arm()
    assert new.config.segments[1].dead_length_mm != old.config.segments[1].dead_length_mm
    # a nearby target the loop never visited: the learned model's IK lands the true arm closer
    ta = load_true_arm()
    other = _true_tip([20, 30, 10, 10, 30, 40])

    def open_loop_error(arm):
        p = arm.reach(other, tol_mm=1e-3).pressures_kpa
        return float(np.linalg.norm(ta.positions(p)[-1] - other))

    assert open_loop_error(new) < 0.5 * open_loop_error(old)
    # refused without --force the next time
    with pytest.raises(InputError, match="already exists"):
        goto(other, out=tmp_path / "b.mcap", learn=learned, **FAST)
