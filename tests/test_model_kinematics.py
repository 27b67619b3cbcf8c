"""PCC kinematics against independent oracles (ODE, expm, literal paper equations)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from armctl.model import kinematics as kin
from tests._model_helpers import (
    arc_from_lengths,
    eq2,
    expm_frames,
    lengths_for,
    ode_tip,
)

D = (10.0, 9.0, 11.0)
DEAD = (5.0, 8.0, 3.0)
GEOM3 = kin.Geometry.build(D, DEAD, [[90, 210, 330]] * 3)


def _random_segments(rng, n, theta_max=2 * math.pi):
    """(kappa, phi, L) per segment with positive chamber lengths, theta up to theta_max."""
    segs = []
    for k in range(n):
        length = rng.uniform(70.0, 140.0)
        theta = rng.uniform(0.0, min(theta_max, 0.95 * length / D[k]))
        segs.append((theta / length, rng.uniform(-math.pi, math.pi), length))
    return segs


def _lengths(segs):
    return np.concatenate([lengths_for(k, p, L, D[i]) for i, (k, p, L) in enumerate(segs)])


def test_arc_parameters_match_paper_eq_7_to_9():
    rng = np.random.default_rng(1)
    for _ in range(200):
        ls = rng.uniform(60.0, 120.0, 3)
        kappa, phi, theta, length = kin.arc_parameters(ls, GEOM3_1)
        ek, ep, et, el = arc_from_lengths(*ls, d=D[0])
        assert kappa[0] == pytest.approx(ek, rel=1e-12)
        assert theta[0] == pytest.approx(et, rel=1e-12)
        assert length[0] == pytest.approx(el, rel=1e-14)
        assert math.cos(phi[0] - ep) == pytest.approx(1.0, abs=1e-12)


GEOM3_1 = kin.Geometry.build(D[:1], DEAD[:1], [[90, 210, 330]])


def test_lengths_arc_lengths_round_trip():
    rng = np.random.default_rng(2)
    ls = rng.uniform(60.0, 130.0, (500, 9))
    kappa, phi, _theta, length = kin.arc_parameters(ls, GEOM3)
    back = kin.lengths_from_arc(kappa, phi, length, GEOM3)
    np.testing.assert_allclose(back, ls, rtol=0, atol=1e-11)


def test_against_ode_and_expm_oracles_up_to_two_pi():
    rng = np.random.default_rng(3)
    worst = 0.0
    thetas = []
    for i in range(24):
        segs = _random_segments(rng, 3)
        if i == 0:  # exactly straight segment in the chain
            segs[1] = (0.0, 0.0, 100.0)
        if i == 1:  # a full turn
            segs[0] = (2 * math.pi / 120.0, 0.3, 120.0)
        lengths = _lengths(segs)
        frames = kin.frames_from_lengths(lengths, GEOM3)
        tip = kin.tips_from_lengths(lengths, GEOM3)
        chain = [(k, p, L, DEAD[j]) for j, (k, p, L) in enumerate(segs)]
        ode, ode_frames = ode_tip(chain)
        ex = expm_frames(chain)
        for j in range(3):
            np.testing.assert_allclose(frames[j], ex[j], rtol=0, atol=1e-9)
            np.testing.assert_allclose(frames[j], ode_frames[j], rtol=0, atol=1e-8)
        np.testing.assert_allclose(tip, ode, rtol=0, atol=1e-8)
        np.testing.assert_allclose(tip, frames[-1][:3, 3], rtol=0, atol=1e-10)
        worst = max(worst, float(np.abs(tip - ode).max()))
        thetas += [k * L for k, _p, L in segs]
    assert max(thetas) > 6.0  # the sample really went up to ~2 pi
    assert worst < 1e-8


def test_exactly_straight_has_no_nan_and_is_exact():
    lengths = np.array([80.0] * 3 + [95.5] * 3 + [70.25] * 3)
    f = kin.frames_from_lengths(lengths, GEOM3)
    assert np.all(np.isfinite(f))
    np.testing.assert_array_equal(f[-1][:3, :3], np.eye(3))
    assert f[-1][:3, 3].tolist() == [0.0, 0.0, 80.0 + 95.5 + 70.25 + sum(DEAD)]
    kappa, phi, theta, _ = kin.arc_parameters(lengths, GEOM3)
    assert kappa.tolist() == [0.0] * 3 and theta.tolist() == [0.0] * 3
    assert phi.tolist() == [0.0] * 3
    tip, jac = kin.tip_jacobian_lengths(lengths, GEOM3)
    assert np.all(np.isfinite(jac))


def _series(t: float, offset: int) -> float:
    """sum_k (-1)^k t^2k / (2k + offset)!  (a: offset 1, b: offset 2), 10 terms."""
    return sum((-1) ** k * t ** (2 * k) / math.factorial(2 * k + offset) for k in range(10))


@pytest.mark.parametrize("theta", [1e-8, 3e-8, 1e-7, 1e-6, 1e-5, 1e-4, 3e-4, 1e-3, 0.01, 0.2])
def test_series_accuracy_near_straight(theta):
    # reference: the Taylor series (10 terms: exact to ~1 ulp for theta <= 0.2)
    t2 = theta * theta
    a_ref = _series(theta, 1)
    b_ref = _series(theta, 2)
    a, b, cz = kin.bend_coefficients(np.array([theta]))
    assert a[0] == pytest.approx(a_ref, rel=1e-14)
    assert b[0] == pytest.approx(b_ref, rel=1e-14)
    assert 1.0 - cz[0] == pytest.approx(b_ref * t2, rel=1e-12)
    # the lateral deflection of a whole segment keeps full relative accuracy
    geom = kin.Geometry.build([10.0], [0.0], [[90, 210, 330]])
    length = 100.0
    ls = lengths_for(theta / length, 0.7, length, 10.0)
    tip = kin.tips_from_lengths(ls, geom)
    kappa, phi, th, L = kin.arc_parameters(ls, geom)
    ux, uy = th[0] * math.cos(phi[0]), th[0] * math.sin(phi[0])
    b2 = _series(th[0], 2)
    assert tip[0] == pytest.approx(L[0] * b2 * ux, rel=1e-12)
    assert tip[1] == pytest.approx(L[0] * b2 * uy, rel=1e-12)
    # and the chamber-length difference really encodes that theta
    assert th[0] == pytest.approx(theta, rel=1e-6 if theta < 1e-6 else 1e-9)


def test_naive_eq2_agrees_where_defined_and_frames_carry_no_twist():
    rng = np.random.default_rng(4)
    geom = kin.Geometry.build([10.0], [0.0], [[90, 210, 330]])
    for _ in range(100):
        length = rng.uniform(70, 130)
        theta = rng.uniform(0.05, 6.0)
        phi = rng.uniform(-math.pi, math.pi)
        ls = lengths_for(theta / length, phi, length, 10.0)
        f = kin.frames_from_lengths(ls, geom)[0]
        np.testing.assert_allclose(f, eq2(phi, theta, theta / length), atol=1e-9)
        # Rz(phi) Ry(theta) Rz(-phi)
        cz, sz = math.cos(phi), math.sin(phi)
        rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
        ry = np.array(
            [
                [math.cos(theta), 0, math.sin(theta)],
                [0, 1, 0],
                [-math.sin(theta), 0, math.cos(theta)],
            ]
        )
        np.testing.assert_allclose(f[:3, :3], rz @ ry @ rz.T, atol=1e-12)


def test_pressurised_chamber_bends_away_from_itself():
    geom = kin.Geometry.build([10.0], [0.0], [[90, 210, 330]])
    tip = kin.tips_from_lengths(np.array([90.0, 80.0, 80.0]), geom)
    assert tip[1] < -1.0 and abs(tip[0]) < 1e-12  # chamber 1 sits on +y
    _, phi, _, _ = kin.arc_parameters(np.array([90.0, 80.0, 80.0]), geom)
    assert phi[0] == pytest.approx(-math.pi / 2)


def test_batches_any_leading_shape_match_single_calls():
    rng = np.random.default_rng(5)
    ls = rng.uniform(70, 120, (4, 5, 9))
    tips = kin.tips_from_lengths(ls, GEOM3)
    frames = kin.frames_from_lengths(ls, GEOM3)
    tj, jac = kin.tip_jacobian_lengths(ls, GEOM3)
    bb = kin.backbone_points(ls, GEOM3, 8)
    assert tips.shape == (4, 5, 3) and frames.shape == (4, 5, 3, 4, 4)
    assert jac.shape == (4, 5, 3, 9) and bb.shape == (4, 5, 1 + 3 * 9, 3)
    for i, j in [(0, 0), (3, 4), (2, 1)]:
        np.testing.assert_array_equal(tips[i, j], kin.tips_from_lengths(ls[i, j], GEOM3))
        np.testing.assert_allclose(frames[i, j, -1, :3, 3], tips[i, j], atol=1e-10)
        np.testing.assert_allclose(tj[i, j], tips[i, j], atol=1e-10)
    # the blocked path (more rows than one block) equals the direct one
    big = rng.uniform(70, 120, (10000, 9))
    np.testing.assert_allclose(
        kin.tips_from_lengths(big, GEOM3, block=1024),
        kin.tips_from_lengths(big, GEOM3, block=20000),
        atol=0,
    )


def test_backbone_passes_through_segment_ends_and_lies_on_the_arc():
    rng = np.random.default_rng(6)
    ls = rng.uniform(70, 120, 9)
    bb = kin.backbone_points(ls, GEOM3, 10)
    frames = kin.frames_from_lengths(ls, GEOM3)
    np.testing.assert_array_equal(bb[0], [0, 0, 0])
    for k in range(3):
        np.testing.assert_allclose(bb[(k + 1) * 11], frames[k][:3, 3], atol=1e-10)
    # bending section of segment 1: points at constant distance 1/kappa from the centre
    kappa, phi, _, _ = kin.arc_parameters(ls, GEOM3)
    centre = np.array([math.cos(phi[0]), math.sin(phi[0]), 0.0]) / kappa[0]
    r = np.linalg.norm(bb[1:11] - centre, axis=1)
    np.testing.assert_allclose(r, 1.0 / kappa[0], rtol=1e-10)


def test_jacobian_matches_finite_differences():
    rng = np.random.default_rng(7)
    cases = [rng.uniform(70, 120, 9) for _ in range(20)]
    cases.append(np.array([80.0] * 9))  # straight
    cases.append(np.array([80.0, 80.0, 80.0 + 1e-6, 90, 91, 92, 70, 70, 70]))  # nearly
    geom = kin.Geometry.build(D, DEAD, [[90, 210, 330], [0, 100, 250], [90, 210, 330]])
    for ls in cases:
        _, jac = kin.tip_jacobian_lengths(ls, geom)
        h = 1e-5
        num = np.empty((3, 9))
        for i in range(9):
            e = np.zeros(9)
            e[i] = h
            num[:, i] = (
                kin.tips_from_lengths(ls + e, geom) - kin.tips_from_lengths(ls - e, geom)
            ) / (2 * h)
        np.testing.assert_allclose(jac, num, rtol=0, atol=1e-7 * max(1.0, np.abs(num).max()))


def test_bend_derivative_series_and_closed_form_meet():
    t = np.array([0.3 - 1e-12, 0.3 + 1e-12])
    a, b, _ = kin.bend_coefficients(t)
    big_a, big_b = kin.bend_derivatives(t, a, b)
    assert big_a[0] == pytest.approx(big_a[1], rel=1e-12)
    assert big_b[0] == pytest.approx(big_b[1], rel=1e-12)
    z = np.array([0.0])
    a0, b0, _ = kin.bend_coefficients(z)
    assert kin.bend_derivatives(z, a0, b0)[0][0] == pytest.approx(-1.0 / 3.0, rel=1e-15)
    assert kin.bend_derivatives(z, a0, b0)[1][0] == pytest.approx(-1.0 / 12.0, rel=1e-15)


lengths_st = st.lists(st.floats(60.0, 130.0, allow_nan=False), min_size=9, max_size=9)


@given(lengths_st)
def test_property_rotations_are_rotations(ls):
    f = kin.frames_from_lengths(np.array(ls), GEOM3)
    for k in range(3):
        r = f[k][:3, :3]
        np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(r) == pytest.approx(1.0, abs=1e-12)


@given(lengths_st)
def test_property_cyclic_chamber_shift_rotates_the_arm_by_120_deg(ls):
    ls = np.array(ls)
    shifted = ls.reshape(3, 3)[:, [2, 0, 1]].ravel()  # chamber j takes chamber j-1's length
    c, s = math.cos(2 * math.pi / 3), math.sin(2 * math.pi / 3)
    rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    np.testing.assert_allclose(
        kin.tips_from_lengths(shifted, GEOM3), rz @ kin.tips_from_lengths(ls, GEOM3), atol=1e-9
    )


@given(lengths_st, st.floats(0.5, 2.0))
def test_property_uniform_scaling_scales_the_tip(ls, k):
    # scaling every length, offset and dead section by k scales the whole arm by k
    ls = np.array(ls)
    g2 = kin.Geometry.build(np.array(D) * k, np.array(DEAD) * k, [[90, 210, 330]] * 3)
    np.testing.assert_allclose(
        kin.tips_from_lengths(ls * k, g2),
        k * kin.tips_from_lengths(ls, GEOM3),
        rtol=1e-11,
        atol=1e-9,
    )


def test_polynomial_half_angle_equals_the_trigonometric_one():
    # the batch tip kernel evaluates sin(h)/h and cos(h) as polynomials up to theta ~ 2 pi
    theta = np.concatenate([[0.0, 1e-12, 1e-8, 1e-4], np.linspace(0.0, 6.32, 20001)])
    q, ch = kin._half_angle_sq(theta * theta)
    tl = theta.astype(np.longdouble) / 2  # reference in extended precision
    q_ref = np.where(tl == 0, 1, np.sin(tl) / np.where(tl == 0, 1, tl))
    ch_ref = np.cos(tl)
    assert np.abs(q - q_ref).max() <= 5e-16
    assert np.abs((q - q_ref) / q_ref)[:10000].max() <= 5e-16  # full relative accuracy near 0
    assert np.abs(ch - ch_ref).max() <= 1.5e-15
    assert q[0] == 1.0 and ch[0] == 1.0
    # beyond the polynomial range the trigonometric path takes over
    big = np.array([0.5, 7.0, 9.0, 20.0, 40.0])
    q, ch = kin._half_angle_sq(big * big)
    q_ref, ch_ref, _ = kin._half_angle(big)
    np.testing.assert_array_equal(q, q_ref)
    np.testing.assert_array_equal(ch, ch_ref)


def test_backbone_many_rows_equal_the_same_rows_one_by_one():
    """Backbone points of many sections (the angle-addition recurrence, RECURRENCE_ROWS and
    up) equal those of the same sections one at a time (the bending functions at every
    fraction), straight, nearly straight and random bends, to 1e-12 mm."""
    rng = np.random.default_rng(11)
    n = kin.RECURRENCE_ROWS + 44
    base = rng.uniform(70, 120, (n, 9))
    base[:5] = 95.0  # straight sections: exactly on the axis both ways
    base[5:10] = base[5:10].mean(axis=1, keepdims=True) + rng.normal(0, 1e-7, (5, 9))
    many = kin.backbone_points(base, GEOM3, 16)
    for i in range(n):
        one = kin.backbone_points(base[i], GEOM3, 16)
        np.testing.assert_allclose(many[i], one, rtol=0, atol=1e-12)
    assert (many[:5, :, :2] == 0.0).all()


@pytest.mark.parametrize(
    "angles", [[[90, 210, 330]] * 3, [[90, 210, 330], [0, 100, 250], [10, 140, 260]]]
)
def test_segment_ends_are_the_chained_frames_origins(angles):
    """The closed-form ends (no 4x4 matrices) and arcs are the frames' origins and the arc
    coordinates, for 3 segments (a third segment takes the rotation product), any batch
    shape, straight rows included."""
    geom = kin.Geometry.build(D, DEAD, angles)
    rng = np.random.default_rng(7)
    ls = np.stack([_lengths(_random_segments(rng, 3)) for _ in range(60)]).reshape(3, 20, 9)
    ls[0, 0] = 150.0  # exactly straight
    arc, ends = kin.segment_ends(ls, geom)
    length, ux, uy = kin.arc_coordinates(ls, geom)
    frames = kin.chain(kin.segment_transforms(length, ux, uy, geom))
    assert ends.shape == (3, 20, 3, 3) and arc.shape == (4, 3, 3, 20)
    np.testing.assert_allclose(ends, frames[..., :3, 3], rtol=0, atol=1e-10)
    for got, want in zip(arc, (length, ux, uy, ux * ux + uy * uy), strict=True):
        np.testing.assert_allclose(np.moveaxis(got, 0, -1), want, rtol=1e-13, atol=1e-15)
    straight = [[0, 0, 150 + DEAD[0]], [0, 0, 300 + DEAD[0] + DEAD[1]], [0, 0, 450 + sum(DEAD)]]
    np.testing.assert_array_equal(ends[0, 0], straight)
