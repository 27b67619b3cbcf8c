"""Inverse kinematics: reachable targets, bounds, unreachable targets, against scipy; no false
"unreachable" (built-in and calibrated arms, goto and protocol checks); the min-pressure
objective."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from _run_helpers import armctl
from scipy.optimize import least_squares

from armctl.errors import InputError
from armctl.model import load_arm
from armctl.model.arm import arm_from_text

ARM = load_arm()


def _targets(n, seed):
    lo, hi = ARM.pressure_range_kpa()
    p = lo + (hi - lo) * np.random.default_rng(seed).random((n, 6))
    return p, ARM.tips_from_pressures(p)


def test_reachable_targets_are_solved_in_range():
    _, tips = _targets(60, 11)
    lo, hi = ARM.pressure_range_kpa()
    for t in tips:
        r = ARM.reach(t)
        assert r.reachable and r.residual_mm <= 1e-3
        assert np.all(r.pressures_kpa >= lo) and np.all(r.pressures_kpa <= hi)
        # the reported tip is the model's tip of the reported pressures
        np.testing.assert_allclose(ARM.tips_from_pressures(r.pressures_kpa), r.tip_mm, atol=1e-12)
        assert np.linalg.norm(r.tip_mm - t) == pytest.approx(r.residual_mm, abs=1e-12)
        assert r.iterations >= 0


def test_tolerance_is_configurable_and_respected():
    _, tips = _targets(5, 12)
    for t in tips:
        r = ARM.reach(t, tol_mm=1e-7)
        assert r.reachable and r.residual_mm <= 1e-7
        loose = ARM.reach(t, tol_mm=0.5)
        assert loose.reachable and loose.tol_mm == 0.5


def test_unreachable_target_gives_the_nearest_point_and_says_so():
    top = ARM.tips_from_pressures(np.full(6, 80.0))  # the longest, straight arm
    r = ARM.reach([0.0, 0.0, 400.0])
    assert not r.reachable
    np.testing.assert_allclose(r.tip_mm, top, atol=1e-6)
    assert r.residual_mm == pytest.approx(400.0 - top[2], abs=1e-6)
    # inside the hollow next to the base: nothing gets closer than scipy finds either
    target = np.array([0.0, 0.0, 10.0])
    r = ARM.reach(target, starts=8)
    assert not r.reachable
    lo, hi = ARM.pressure_range_kpa()
    best = np.inf
    for x0 in np.random.default_rng(0).uniform(lo, hi, (3, 6)):
        s = least_squares(lambda p: ARM.tips_from_pressures(p) - target, x0, bounds=(lo, hi))
        best = min(best, float(np.linalg.norm(s.fun)))
    assert r.residual_mm <= best + 1e-3


def test_an_explicit_start_is_used():
    p, tips = _targets(1, 13)
    r = ARM.reach(tips[0], initial_kpa=p[0], starts=1)
    assert r.reachable and r.iterations == 0
    np.testing.assert_allclose(r.pressures_kpa, p[0])


def test_bad_targets_are_input_errors():
    with pytest.raises(InputError, match="three"):
        ARM.reach([1.0, 2.0])
    with pytest.raises(InputError, match="finite"):
        ARM.reach([1.0, np.nan, 3.0])
    with pytest.raises(InputError, match="tolerance"):
        ARM.reach([0.0, 0.0, 100.0], tol_mm=0)


def test_result_dict_shape():
    d = ARM.reach([-12.5, 3.0, 150.0]).to_dict()
    assert set(d) >= {"pressures_kpa", "tip_mm", "residual_mm", "reachable", "iterations"}
    assert len(d["pressures_kpa"]) == 6 and len(d["tip_mm"]) == 3
    assert d["reachable"] is True


# -- no false "unreachable" ------------------------------------------------------------------

DATA = Path(__file__).parent / "data"

ASYMMETRIC_ARM = """name: asymmetric-calibrated-like
segments:
- chamber_offset_mm: 11.5
  chamber_angles_deg: [92.0, 207.0, 334.0]
  rest_lengths_mm: [78.1, 78.9, 78.5]
  dead_length_mm: 8.0
  calibration:
    actuated: {pressure_kpa: [0, 40, 50, 60, 70, 80],
               length_mm: [78.5, 83.6, 86.0, 91.1, 100.5, 114.3]}
    passive: {pressure_kpa: [0, 40, 50, 60, 70, 80],
              length_mm: [78.5, 78.9, 79.2, 79.8, 80.9, 84.0]}
- chamber_offset_mm: 12.4
  chamber_angles_deg: [88.0, 213.0, 329.0]
  rest_lengths_mm: [88.6, 89.4, 89.1]
  dead_length_mm: 7.5
  calibration:
    actuated: {pressure_kpa: [0, 40, 50, 60, 70, 80],
               length_mm: [89.0, 98.6, 103.1, 115.2, 138.4, 171.3]}
    passive: {pressure_kpa: [0, 40, 50, 60, 70, 80],
              length_mm: [89.0, 90.1, 90.6, 92.3, 96.6, 107.7]}
"""


def _arms():
    return {
        "built-in": ARM,
        "calibrated": load_arm(DATA / "calibrated_arm.yaml"),
        "asymmetric": arm_from_text(ASYMMETRIC_ARM, "asymmetric.yaml"),
    }


@pytest.mark.parametrize("name", ["built-in", "calibrated", "asymmetric"])
def test_every_random_reachable_target_is_reached(name):
    arm = _arms()[name]
    lo, hi = arm.pressure_range_kpa()
    p = lo + (hi - lo) * np.random.default_rng(2024).random((2000, arm.n_chambers))
    missed = [t for t in arm.tips_from_pressures(p) if not arm.reach(t).reachable]
    assert missed == []


# targets the first round (the 4 nearest table samples) misses by 13-16 mm: the tips of these
# pressures (hard-coded inputs, found by a search over random pressures)
HARD = [
    ("built-in", [67.9, 65.5, 32.4, 26.5, 24.7, 71.5]),
    ("calibrated", [37.3, 68.3, 4.2, 71.5, 14.3, 77.3]),
]


@pytest.mark.parametrize(("name", "pressures"), HARD)
def test_ik_tries_harder_before_calling_a_target_unreachable(name, pressures):
    arm = _arms()[name]
    target = arm.tips_from_pressures(np.array(pressures))
    first_round = arm.reach(target, tol_mm=0.01, retry_starts=0)
    assert not first_round.reachable and first_round.residual_mm > 5.0  # the old answer
    r = arm.reach(target, tol_mm=0.01)
    assert r.reachable and r.residual_mm <= 0.01
    np.testing.assert_allclose(arm.tips_from_pressures(r.pressures_kpa), target, atol=0.01)


def test_a_protocol_goto_to_a_hard_target_is_accepted_at_load(tmp_path):
    arm_file = DATA / "calibrated_arm.yaml"
    arm = load_arm(arm_file)
    tip = [round(float(v), 4) for v in arm.tips_from_pressures(np.array(HARD[1][1]))]
    assert not arm.reach(tip, tol_mm=0.01, retry_starts=0).reachable  # refused before
    p = tmp_path / "hard.yaml"
    p.write_text(f"name: hard\nsteps:\n  - kind: goto\n    tip_mm: {tip}\n")
    r = armctl("run", str(p), "--arm", str(arm_file), "--dry-run", "--json")
    assert r.returncode == 0, r.stderr


def test_goto_to_a_hard_target_converges_instead_of_stopping_at_nearest(tmp_path):
    from armctl.control import goto
    from armctl.sim.truearm import load_true_arm

    # the true arm's tip at these pressures: the model's first round misses it by 16 mm
    target = load_true_arm().positions(np.array([9.4, 61.1, 65.4, 69.5, 6.2, 0.9]))[-1]
    assert not ARM.reach(target, tol_mm=0.01, retry_starts=0).reachable
    # 1 mm: the point is a reachable verdict and convergence, not the loop's last 0.1 mm (on
    # a loaded machine the dead band can hold it at 0.52 mm after the iteration limit)
    res = goto(target, out=tmp_path / "g.mcap", tolerance_mm=1.0, time_scale=0.25, rate_hz=200.0)
    d = res.to_dict()
    assert res.exit_code == 0, d["reason"]
    assert d["ik"]["reachable"] and d["reachable"] and d["stopped"] == "converged"
    assert d["final_error_mm"] <= 1.0


# -- the min-pressure objective ----------------------------------------------------------------


def test_min_pressure_reaches_the_target_with_less_total_pressure():
    lo, hi = ARM.pressure_range_kpa()
    p = lo + (hi - lo) * np.random.default_rng(31).random((8, 6))
    for t in ARM.tips_from_pressures(p):
        default = ARM.reach(t)
        least = ARM.reach(t, objective="min-pressure")
        assert least.objective == "min-pressure" and default.objective == "any"
        assert least.reachable and least.residual_mm <= 1e-3
        np.testing.assert_allclose(ARM.tips_from_pressures(least.pressures_kpa), t, atol=1e-3)
        assert np.all(least.pressures_kpa >= lo) and np.all(least.pressures_kpa <= hi)
        assert least.total_pressure_kpa < default.total_pressure_kpa - 1.0
        assert least.total_pressure_kpa == pytest.approx(float(np.sum(least.pressures_kpa)))


@pytest.mark.parametrize("name", ["built-in", "calibrated"])
@pytest.mark.parametrize(
    "pressures", [[40, 0, 0, 0, 50, 0], [0, 60, 0, 0, 0, 70], [0, 0, 55, 0, 65, 0]]
)
def test_min_pressure_uses_one_chamber_per_segment_when_that_reaches(name, pressures):
    arm = _arms()[name]
    target = arm.tips_from_pressures(np.array(pressures, dtype=float))
    r = arm.reach(target, objective="min-pressure")
    assert r.reachable
    on = np.array(pressures) > 0
    assert np.all(r.pressures_kpa[~on] <= 0.05)  # the other chambers near 0 kPa
    assert r.total_pressure_kpa <= sum(pressures) + 0.05
    assert arm.reach(target).total_pressure_kpa > r.total_pressure_kpa + 5.0  # the default


def test_min_pressure_of_an_unreachable_target_is_the_nearest_point():
    r = ARM.reach([0.0, 0.0, 400.0], objective="min-pressure")
    assert not r.reachable and r.objective == "min-pressure"
    assert r.residual_mm == pytest.approx(ARM.reach([0.0, 0.0, 400.0]).residual_mm, abs=1e-6)


def test_an_unknown_objective_is_an_input_error():
    with pytest.raises(InputError, match="objective"):
        ARM.reach([0.0, 0.0, 150.0], objective="fastest")


def test_warm_builds_the_per_arm_caches_once():
    from armctl.model import ik

    arm = arm_from_text(ASYMMETRIC_ARM, "asymmetric.yaml")
    ik.warm(arm)
    table, cloud = ik._table(arm), ik._cloud(arm)
    ik.warm(arm)
    assert ik._table(arm) is table and ik._cloud(arm) is cloud
    assert cloud.pressures.shape == (ik.RETRY_SAMPLES, 6)
    lo, hi = arm.pressure_range_kpa()  # the workspace sampling: the box's corners included
    assert (cloud.pressures == lo).all(axis=1).any() and (cloud.pressures == hi).all(axis=1).any()
