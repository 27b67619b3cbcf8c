"""Pressure <-> length calibration: PCHIP, superposition, inverse, range errors."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.interpolate import PchipInterpolator

from armctl.errors import InputError, OutOfRangeError
from armctl.model import load_arm
from armctl.model.calibration import Curve, pchip_slopes
from tests._model_helpers import TWO_SEG_YAML

ARM = load_arm()


@pytest.fixture(scope="module")
def test_arm(tmp_path_factory):
    p = tmp_path_factory.mktemp("arm") / "arm.yaml"
    p.write_text(TWO_SEG_YAML)
    return load_arm(p)


def test_pchip_matches_scipy_on_tables():
    rng = np.random.default_rng(0)
    tables = [
        (
            [0, 10, 20, 30, 40, 50, 60, 70, 80],
            [76.1, 77.1, 78.3, 79.7, 81.5, 84.1, 89.6, 99.6, 117.2],
        ),
        ([0, 5, 7, 30, 31, 80], [1, 1.5, 1.5, 4, 9, 9.5]),  # flat piece and a jump
        ([0, 1], [3.0, 5.0]),
        (np.cumsum(rng.uniform(0.5, 5, 12)) - 0.5, np.cumsum(rng.uniform(0, 3, 12))),
    ]
    for x, y in tables:
        x = np.asarray(x, float)
        x = x - x[0]
        c = Curve(x, y)
        ref = PchipInterpolator(x, y)
        xs = np.linspace(x[0], x[-1], 1001)
        np.testing.assert_allclose(c(xs), ref(xs), rtol=1e-13, atol=1e-12)
        np.testing.assert_allclose(c(xs, nu=1), ref(xs, 1), rtol=1e-11, atol=1e-11)
        np.testing.assert_allclose(pchip_slopes(x, np.asarray(y, float)), ref(x, 1), atol=1e-12)
        np.testing.assert_allclose(c(x), y, atol=1e-13)  # interpolates


def test_pchip_is_monotone_and_never_overshoots():
    x = np.array([0, 10, 20, 30, 40, 50, 60, 70, 80.0])
    y = np.array([89.0, 90.8, 92.9, 95.4, 98.6, 103.5, 116.0, 138.5, 174.0])
    c = Curve(x, y)
    xs = np.linspace(0, 80, 20001)
    ys = c(xs)
    assert np.all(np.diff(ys) > 0)
    assert ys.min() >= y[0] and ys.max() <= y[-1]


def test_curve_inverse_round_trip():
    x = np.array([0, 10, 20, 30, 40, 50, 60, 70, 80.0])
    y = np.array([76.1, 77.1, 78.3, 79.7, 81.5, 84.1, 89.6, 99.6, 117.2])
    c = Curve(x, y)
    ps = np.concatenate([np.linspace(0, 80, 5001), x])
    np.testing.assert_allclose(c.inverse(c(ps)), ps, rtol=0, atol=1e-10)
    ys = np.linspace(y[0], y[-1], 777)
    np.testing.assert_allclose(c(c.inverse(ys)), ys, rtol=0, atol=1e-12)


def test_default_arm_goes_through_the_papers_80_kpa_points():
    p = np.zeros(6)
    p[0] = 80.0
    assert ARM.lengths_from_pressures(p)[0] == pytest.approx(117.2)
    p = np.zeros(6)
    p[4] = 80.0
    assert ARM.lengths_from_pressures(p)[4] == pytest.approx(174.0)
    rest = ARM.lengths_from_pressures(np.zeros(6))
    np.testing.assert_allclose(rest, [76.1] * 3 + [89.0] * 3)
    # slow below 50 kPa, fast above: average slope over 50..80 at least 3x that over 0..50
    for ch, seg in ((0, 0), (3, 1)):
        pp = np.zeros(6)
        lens = []
        for v in (0.0, 50.0, 80.0):
            pp[ch] = v
            lens.append(ARM.lengths_from_pressures(pp)[ch])
        low = (lens[1] - lens[0]) / 50
        high = (lens[2] - lens[1]) / 30
        assert high > 3 * low, (seg, low, high)


def test_superposition_of_actuated_and_passive_curves(test_arm):
    cal = test_arm.config.segments[0].calibration
    act = PchipInterpolator(cal.actuated.pressure_kpa, cal.actuated.length_mm)
    pas = PchipInterpolator(cal.passive.pressure_kpa, cal.passive.length_mm)
    p = np.array([12.0, 33.0, 50.0, 10.0, 0.0, 45.0])
    lens = test_arm.lengths_from_pressures(p)
    da = act(p[:3]) - act(0)
    dp = pas(p[:3]) - pas(0)
    expect = 80.0 + da + (dp.sum() - dp)
    np.testing.assert_allclose(lens[:3], expect, rtol=1e-13)
    # segment 2 has no passive curve: the other chambers keep their length
    act2 = PchipInterpolator([0, 30, 60], [90.0, 99.0, 130.0])
    np.testing.assert_allclose(lens[3:], act2(p[3:]), rtol=1e-13)


def test_pressure_length_pressure_round_trip_on_both_arms(test_arm):
    rng = np.random.default_rng(1)
    for arm in (ARM, test_arm):
        lo, hi = arm.pressure_range_kpa()
        p = lo + (hi - lo) * rng.random((300, arm.n_chambers))
        p[0] = lo
        p[1] = hi
        back = arm.pressures_from_lengths(arm.lengths_from_pressures(p))
        np.testing.assert_allclose(back, p, rtol=0, atol=1e-7)


@given(st.lists(st.floats(0.0, 80.0), min_size=6, max_size=6))
def test_property_round_trip_default_arm(p):
    p = np.array(p)
    np.testing.assert_allclose(
        ARM.pressures_from_lengths(ARM.lengths_from_pressures(p)), p, atol=1e-7
    )


def test_out_of_range_pressure_names_the_chamber_and_range():
    with pytest.raises(OutOfRangeError) as e:
        ARM.lengths_from_pressures([0, 0, 0, 0, 80.5, 0])
    msg = str(e.value)
    assert "s2c2" in msg and "80.5" in msg and "0..80 kPa" in msg
    with pytest.raises(OutOfRangeError, match="s1c1 pressure -1"):
        ARM.forward_pressures([-1, 0, 0, 0, 0, 0])
    with pytest.raises(OutOfRangeError, match="configuration"):
        ARM.lengths_from_pressures(np.array([[0.0] * 6, [0, 0, 99, 0, 0, 0]]))
    with pytest.raises(OutOfRangeError, match="not"):
        ARM.lengths_from_pressures([np.nan, 0, 0, 0, 0, 0])
    with pytest.raises(InputError, match="expected 6"):
        ARM.lengths_from_pressures([1, 2, 3])
    # OutOfRangeError is an InputError (exit code 2 in the CLI)
    assert issubclass(OutOfRangeError, InputError)


def test_lengths_outside_the_calibration_are_errors_not_extrapolations():
    with pytest.raises(OutOfRangeError, match="s1c1") as e:
        ARM.pressures_from_lengths([120.0, 76.1, 76.1, 89.0, 89.0, 89.0])  # > 117.2 + coupling
    assert "0..80 kPa" in str(e.value)
    with pytest.raises(OutOfRangeError, match="segment 2"):
        ARM.pressures_from_lengths([76.1, 76.1, 76.1, 80.0, 89.0, 89.0])  # shorter than rest
    with pytest.raises(InputError, match="positive"):
        ARM.pressures_from_lengths([76.1, -1, 76.1, 89.0, 89.0, 89.0])


def test_curves_on_a_shared_finer_knot_set_are_the_same_curves(tmp_path):
    a = Curve([0, 20, 40, 60], [80.0, 84.0, 92.0, 110.0])
    knots = np.union1d(a.x, [0, 7.5, 33.3, 59.0, 60])
    pieces = a.on_knots(knots)
    xs = np.linspace(0, 60, 3001)
    k = np.clip(np.searchsorted(knots, xs, side="right") - 1, 0, knots.size - 2)
    t = xs - knots[k]
    c = pieces.coef[k]
    y = c[:, 0] + t * (c[:, 1] + t * (c[:, 2] + t * c[:, 3]))
    np.testing.assert_allclose(y, a(xs), rtol=1e-14)
    # an arm whose passive table has other knots (and a wider range) than the actuated one
    text = TWO_SEG_YAML.replace(
        "        pressure_kpa: [0, 20, 40, 60]\n        length_mm: [80.0, 80.4, 81.2, 83.0]",
        "        pressure_kpa: [0, 15, 45, 70]\n        length_mm: [80.0, 80.3, 81.5, 84.0]",
    )
    assert text != TWO_SEG_YAML
    path = tmp_path / "arm.yaml"
    path.write_text(text)
    arm = load_arm(path)
    act = PchipInterpolator([0, 20, 40, 60], [80.0, 84.0, 92.0, 110.0])
    pas = PchipInterpolator([0, 15, 45, 70], [80.0, 80.3, 81.5, 84.0])
    rng = np.random.default_rng(5)
    p = rng.uniform(0, 60, (500, 6))
    lens = arm.lengths_from_pressures(p)
    dp = pas(p[:, :3]) - 80.0
    expect = 80.0 + act(p[:, :3]) - 80.0 + (dp.sum(axis=1, keepdims=True) - dp)
    np.testing.assert_allclose(lens[:, :3], expect, rtol=1e-13)
    for i in range(5):  # the single-configuration path too
        np.testing.assert_allclose(arm.lengths_from_pressures(p[i]), lens[i], rtol=1e-13)
    np.testing.assert_allclose(arm.pressures_from_lengths(lens), p, atol=1e-7)
