"""Workspace sampling, metrics on known clouds, and the PNG plot."""

from __future__ import annotations

import numpy as np
import pytest

from armctl.errors import InputError
from armctl.model import load_arm
from armctl.model import workspace as ws

ARM = load_arm()


def test_metrics_of_a_known_hollow_sphere():
    rng = np.random.default_rng(0)
    v = rng.normal(size=(40000, 3))
    v /= np.linalg.norm(v, axis=1)[:, None]
    r = rng.uniform(14.0, 20.0, 40000)[:, None]
    cloud = v * r + np.array([0.0, 0.0, 50.0])
    m = ws.metrics(cloud, axis_span=(0.0, 100.0))
    assert m["count"] == 40000
    for k in "xy":
        assert m["extent_mm"][k][0] == pytest.approx(-20.0, abs=0.3)
        assert m["extent_mm"][k][1] == pytest.approx(20.0, abs=0.3)
    assert m["extent_mm"]["z"] == [pytest.approx(30.0, abs=0.3), pytest.approx(70.0, abs=0.3)]
    assert m["hollow"]["radius_mm"] == pytest.approx(14.0, abs=0.3)
    assert m["hollow"]["centre_mm"][2] == pytest.approx(50.0, abs=1.0)
    assert m["outer_reach_radius_mm"] == pytest.approx(np.linalg.norm(cloud, axis=1).max())
    assert m["radial_reach_mm"] == pytest.approx(20.0, abs=0.3)


def test_default_arm_workspace_is_seeded_and_hollow():
    _, tips, m = ws.compute(ARM, samples=3000, seed=1)
    _, tips2, m2 = ws.compute(ARM, samples=3000, seed=1)
    np.testing.assert_array_equal(tips, tips2)
    assert m == m2
    _, _, m3 = ws.compute(ARM, samples=3000, seed=2)
    assert m3 != m
    assert m["count"] == 3000
    # no tip comes within the hollow, and the straight arm is the highest point reachable
    h = m["hollow"]
    d = np.linalg.norm(tips - np.array(h["centre_mm"]), axis=1)
    assert d.min() >= h["radius_mm"] - 1e-9 and h["radius_mm"] > 10.0
    # every chamber at its top (actuated plus two passive elongations) is a corner, sampled
    top = float(ARM.tips_from_pressures(ARM.pressure_range_kpa()[1])[2])
    assert m["extent_mm"]["z"][1] == pytest.approx(top, abs=1e-9)
    assert m["outer_reach_radius_mm"] == pytest.approx(top, abs=1e-9)
    assert m["extremes"]["outer_reach"]["pressures_kpa"] == [80.0] * 6


def test_grid_sampling_covers_the_corners():
    p = ws.sample_pressures(ARM, 729, method="grid")
    assert p.shape == (3**6, 6)
    lo, hi = ARM.pressure_range_kpa()
    assert (p == lo).all(axis=1).any() and (p == hi).all(axis=1).any()
    with pytest.raises(InputError):
        ws.sample_pressures(ARM, 10, method="sobol")
    with pytest.raises(InputError):
        ws.sample_pressures(ARM, 0)


def test_plot_writes_a_small_png(tmp_path):
    _, tips, m = ws.compute(ARM, samples=4000)
    out = ws.plot(tips, tmp_path / "sub" / "ws.png", m)
    data = out.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    assert 10_000 < len(data) < 300_000
    with pytest.raises(InputError, match="png"):
        ws.plot(tips, tmp_path / "ws.jpg", m)
