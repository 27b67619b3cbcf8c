"""Workspace sampling, metrics on known clouds, and the PNG plot."""

from __future__ import annotations

import numpy as np
import pytest

from armctl.errors import InputError
from armctl.model import load_arm
from armctl.model import workspace as ws
from armctl.model.hollow import AXIS_REACHED_MM, profile_of, slice_index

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
    # the widest tip-free disc around the axis is the inner sphere's equator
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
    assert m["hollow"]["radius_mm"] > 10.0
    # every chamber at its top (actuated plus two passive elongations) is a corner, sampled
    top = float(ARM.tips_from_pressures(ARM.pressure_range_kpa()[1])[2])
    assert m["extent_mm"]["z"][1] == pytest.approx(top, abs=1e-9)
    assert m["outer_reach_radius_mm"] == pytest.approx(top, abs=1e-9)
    assert m["extremes"]["outer_reach"]["pressures_kpa"] == [80.0] * 6


def test_a_hollow_that_changes_with_height_is_found_slice_by_slice():
    # a thick tube whose bore widens with height (radius 10 + 0.1 z, z 0..100), closed on top
    # by a solid cap (z 100..110): the hollow is the bore, not a ball or a circle
    rng = np.random.default_rng(3)
    n = 120000
    z = rng.uniform(0.0, 100.0, n)
    rho = rng.uniform(10.0 + 0.1 * z, 30.0)
    zc = rng.uniform(100.0, 110.0, 30000)
    rc = rng.uniform(0.0, 30.0, 30000)  # dense near the axis: the cap reaches it
    a = rng.uniform(0.0, 2 * np.pi, n + 30000)
    r, zz = np.concatenate([rho, rc]), np.concatenate([z, zc])
    cloud = np.stack([r * np.cos(a), r * np.sin(a), zz], axis=1)
    h = ws.metrics(cloud, axis_span=(0.0, 110.0))["hollow"]
    assert h["z_range_mm"][0] == pytest.approx(0.0, abs=0.01)  # the lowest sample
    assert h["z_range_mm"][1] == pytest.approx(100.0, abs=2 * h["slice_mm"])
    assert h["slice_mm"] == pytest.approx(110.0 / 64, rel=1e-3)
    bore = [s for s in h["profile"] if s["z_mm"][1] <= 100.0]
    assert all(s["hollow"] and s["enclosed"] for s in bore)
    for s in bore:  # the narrowest bore of the slice is at its bottom
        assert s["radius_mm"] == pytest.approx(10.0 + 0.1 * s["z_mm"][0], abs=0.15)
    cap = [s for s in h["profile"] if s["z_mm"][0] >= 100.5]
    assert cap and not any(s["hollow"] for s in cap)
    assert all(s["radius_mm"] <= AXIS_REACHED_MM for s in cap)
    # the widest slice is the top of the bore
    assert h["radius_mm"] == pytest.approx(20.0, abs=0.3)
    assert h["centre_mm"][2] == pytest.approx(100.0, abs=2 * h["slice_mm"])


def _inside(h: dict, tips: np.ndarray) -> np.ndarray:
    """How deep (mm) each tip lies inside the reported hollow (<= 0: outside)."""
    edges, radius, hollow = profile_of(h)
    k = slice_index(edges, tips[:, 2])
    within = (tips[:, 2] >= edges[0]) & (tips[:, 2] <= edges[-1]) & hollow[k]
    depth = np.where(within, radius[k], 0.0) - np.hypot(tips[:, 0], tips[:, 1])
    return np.where(within, depth, -np.inf)


@pytest.mark.parametrize("arm_file", [None, "calibrated_arm.yaml"])
def test_no_workspace_sample_lies_inside_the_reported_hollow(arm_file):
    from pathlib import Path

    arm = load_arm(None if arm_file is None else Path(__file__).parent / "data" / arm_file)
    _, tips, m = ws.compute(arm, samples=20000, seed=4)
    h = m["hollow"]
    assert h["radius_mm"] > 10.0 and h["z_range_mm"][1] - h["z_range_mm"][0] > 50.0
    radii = [s["radius_mm"] for s in h["profile"] if s["hollow"]]
    assert max(radii) - min(radii) > 10.0  # a 3-D region: its radius changes with height
    assert _inside(h, tips).max() <= 0.0  # the samples it was computed from
    # and independent samples (another seed, 10x as many): the descent left no gap
    lo, hi = arm.pressure_range_kpa()
    p = ws.sample_pressures(arm, 200000, seed=99)
    assert _inside(h, arm.tips_from_pressures(p)).max() <= 0.05
    # the IK agrees: the axis inside the hollow is out of reach, right above it within reach
    edges, _, hollow = profile_of(h)
    mid = 0.5 * (edges[:-1] + edges[1:])
    for i in np.flatnonzero(hollow)[::6]:
        assert not arm.reach([0.0, 0.0, mid[i]], tol_mm=0.1).reachable
    top = h["z_range_mm"][1]
    assert arm.reach([0.0, 0.0, top + 2 * h["slice_mm"]], tol_mm=0.1).reachable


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
