"""Inverse kinematics: reachable targets, bounds, unreachable targets, against scipy."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import least_squares

from armctl.errors import InputError
from armctl.model import load_arm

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
