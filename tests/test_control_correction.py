"""The closed loop's numerical core: damped bounded steps, the Broyden update, conditioning."""

from __future__ import annotations

import numpy as np
import pytest

from armctl.control.correction import broyden_update, condition_number, damped_step

RNG = np.random.default_rng(7)


def _case():
    jac = RNG.normal(size=(3, 6)) * 3.0
    p = RNG.uniform(10, 70, size=6)
    return jac, p


def test_undamped_step_solves_the_linear_problem_with_minimum_norm():
    jac, p = _case()
    e = np.array([1.0, -2.0, 0.5])
    dp = damped_step(jac, e, p, np.zeros(6), np.full(6, 80.0), damping=1e-12)
    assert np.allclose(jac @ dp, e, atol=1e-8)
    # minimum norm: dp lies in the row space of J
    assert np.allclose(dp, jac.T @ np.linalg.lstsq(jac.T, dp, rcond=None)[0], atol=1e-8)


def test_damping_shortens_the_step_and_gain_scales_it():
    jac, p = _case()
    e = np.array([3.0, 1.0, -1.0])
    box = (np.zeros(6), np.full(6, 80.0))
    small = damped_step(jac, e, p, *box, damping=1.0)
    big = damped_step(jac, e, p, *box, damping=1e-9)
    half = damped_step(jac, e, p, *box, damping=1e-9, gain=0.5)
    assert np.linalg.norm(small) < np.linalg.norm(big)
    assert np.allclose(half, 0.5 * big, atol=1e-9)


@pytest.mark.parametrize("seed", range(20))
def test_steps_stay_in_the_box_and_under_the_max_change(seed):
    rng = np.random.default_rng(seed)
    jac = rng.normal(size=(3, 6)) * 4.0
    p = rng.uniform(0, 80, size=6)
    p[rng.integers(6)] = 80.0  # one chamber on its upper bound
    e = rng.normal(size=3) * 30.0
    lo, hi = np.zeros(6), np.full(6, 80.0)
    dp = damped_step(jac, e, p, lo, hi, damping=1e-3, max_kpa=5.0)
    assert np.all(p + dp >= lo - 1e-12) and np.all(p + dp <= hi + 1e-12)
    assert np.max(np.abs(dp)) <= 5.0 + 1e-12


def test_pinned_chambers_leave_the_others_to_do_the_work():
    jac = np.array([[1.0, 1.0, 0, 0, 0, 0], [0, 0, 1.0, 0, 0, 0], [0, 0, 0, 1.0, 0, 0]])
    p = np.array([80.0, 10.0, 10.0, 10.0, 0.0, 0.0])
    dp = damped_step(jac, np.array([2.0, 0.0, 0.0]), p, np.zeros(6), np.full(6, 80.0),
                     damping=1e-12)
    assert dp[0] == 0.0 and dp[1] == pytest.approx(2.0)


def test_broyden_satisfies_the_secant_condition_and_is_rank_one():
    jac, _ = _case()
    dp = RNG.normal(size=6)
    dy = RNG.normal(size=3)
    new = broyden_update(jac, dp, dy)
    assert np.allclose(new @ dp, dy)
    assert np.linalg.matrix_rank(new - jac) == 1
    # directions orthogonal to dp are untouched
    q = RNG.normal(size=6)
    q -= dp * (q @ dp) / (dp @ dp)
    assert np.allclose(new @ q, jac @ q)
    assert np.array_equal(broyden_update(jac, np.zeros(6), dy), jac)


def test_condition_number():
    assert condition_number(np.diag([4.0, 2.0, 1.0])) == pytest.approx(4.0)
    assert condition_number(np.zeros((3, 6))) == float("inf")


def test_the_floor_lift_moves_low_chambers_up_without_moving_the_tip():
    jac, _ = _case()
    p = np.array([0.0, 0.0, 30.0, 40.0, 50.0, 60.0])
    box = (np.zeros(6), np.full(6, 80.0))
    dp = damped_step(jac, np.zeros(3), p, *box, damping=1e-9, floor_kpa=5.0)
    assert np.allclose(jac @ dp, 0.0, atol=1e-9)  # in the null space: the tip stays
    assert dp[0] > 0 and dp[1] > 0
    assert np.all(p + dp >= 0.0)
