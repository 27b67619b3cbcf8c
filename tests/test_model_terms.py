"""The model's terms beyond PCC (armctl.model.terms): per-chamber curves, ballooning d(p) and
its length loss, marker offsets, gravity sag. Old arm files never take the new path and
predict as before."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from armctl.errors import InputError
from armctl.model import load_arm
from armctl.model.arm import arm_from_text


def _yaml(cfg: dict) -> str:
    import yaml

    return yaml.safe_dump(cfg, sort_keys=False)


def _base_cfg() -> dict:
    return load_arm().config.model_dump(mode="json", exclude_none=True)


def _terms_cfg() -> dict:
    cfg = _base_cfg()
    for k, seg in enumerate(cfg["segments"]):
        cal = seg.pop("calibration")
        per = []
        for j in range(3):
            c = copy.deepcopy(cal)
            c["actuated"]["length_mm"] = [
                v * (1.0 + 0.03 * (j - 1) * i / len(c["actuated"]["length_mm"]))
                for i, v in enumerate(c["actuated"]["length_mm"])
            ]
            per.append(c)
        seg["chamber_calibration"] = per
        d = seg["chamber_offset_mm"]
        seg["ballooning"] = {
            "pressure_kpa": [0, 40, 70, 80],
            "offset_mm": [d, d * 1.02, d * 1.06, d * 1.2],
            "length_loss": [0.0, 0.004, 0.03, 0.09],
        }
        seg["marker_offset_mm"] = [0.5 * k, -0.3, 2.0 + k]
        seg["chamber_angles_deg"] = [92.0, 205.0, 333.0]
    cfg["gravity_sag"] = {"per_mm2": 2e-5, "direction": [0.1, 0.0, -1.0]}
    return cfg


def _rand_p(arm, n: int, seed: int = 3) -> np.ndarray:
    lo, hi = arm.pressure_range_kpa()
    return lo + (hi - lo) * np.random.default_rng(seed).random((n, arm.n_chambers))


def test_old_arm_files_take_no_new_path():
    arm = load_arm()
    assert not arm.terms.active
    fixture = load_arm("tests/data/calibrated_arm.yaml")
    assert not fixture.terms.active
    assert arm.forward_pressures(_rand_p(arm, 5)).markers_mm is None


def test_neutral_terms_predict_as_the_paper_model():
    """Flat ballooning (d(p) = d), zero marker offsets, zero sag: the new code path gives the
    old tips, frames and Jacobians."""
    cfg = _base_cfg()
    for seg in cfg["segments"]:
        d = seg["chamber_offset_mm"]
        seg["ballooning"] = {"pressure_kpa": [0, 80], "offset_mm": [d, d]}
        seg["marker_offset_mm"] = [0.0, 0.0, 0.0]
    cfg["gravity_sag"] = {"per_mm2": 0.0}
    new = arm_from_text(_yaml(cfg), "neutral.yaml")
    old = load_arm()
    assert new.terms.active
    p = _rand_p(old, 300)
    np.testing.assert_allclose(new.tips_from_pressures(p), old.tips_from_pressures(p), rtol=1e-12)
    np.testing.assert_allclose(
        new.forward_pressures(p).frames, old.forward_pressures(p).frames, rtol=1e-12, atol=1e-12
    )
    np.testing.assert_allclose(
        new.jacobian_pressures(p)[1], old.jacobian_pressures(p)[1], rtol=1e-10, atol=1e-10
    )
    np.testing.assert_allclose(new.tips_from_pressures(p[0]), old.tips_from_pressures(p[0]))


def test_terms_batch_single_and_forward_agree():
    arm = arm_from_text(_yaml(_terms_cfg()), "terms.yaml")
    assert arm.terms.active
    p = _rand_p(arm, 200)
    tips = arm.tips_from_pressures(p)
    fw = arm.forward_pressures(p)
    np.testing.assert_allclose(fw.tip_mm, tips, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(fw.marker_points_mm[:, -1], tips, rtol=1e-12, atol=1e-9)
    big = arm.tips_from_pressures(np.tile(p, (30, 1)), block=512)  # blocked path
    np.testing.assert_allclose(big[:200], tips, rtol=1e-12, atol=1e-9)
    for i in range(0, 200, 17):
        one = arm.forward_pressures(p[i].tolist())
        np.testing.assert_allclose(one.tip_mm, tips[i], rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(one.markers_mm, fw.markers_mm[i], rtol=1e-12, atol=1e-9)
        t1, j1 = arm.jacobian_pressures(p[i].tolist())
        tb, jb = arm.jacobian_pressures(p[i : i + 1])
        np.testing.assert_allclose(t1, tb[0], rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(j1, jb[0], rtol=1e-9, atol=1e-9)


def test_terms_change_the_prediction_as_documented():
    cfg = _base_cfg()
    base = load_arm()
    p = np.zeros(6)
    p[0] = 80.0
    # a larger effective offset at 80 kPa: the segment bends less by d / d(80)
    for seg in cfg["segments"]:
        d = seg["chamber_offset_mm"]
        seg["ballooning"] = {"pressure_kpa": [0, 80], "offset_mm": [d, 2 * d]}
    arm = arm_from_text(_yaml(cfg), "b.yaml")
    fb, fa = base.forward_pressures(p), arm.forward_pressures(p)
    assert fa.theta_rad[0] == pytest.approx(0.5 * fb.theta_rad[0], rel=1e-12)
    assert fa.length_mm[0] == pytest.approx(fb.length_mm[0], rel=1e-12)
    # a length loss of 10 % at 80 kPa: the mean elongation drops by 10 %, the bend does not
    for seg in cfg["segments"]:
        seg["ballooning"]["length_loss"] = [0.0, 0.1]
    arm = arm_from_text(_yaml(cfg), "l.yaml")
    q = p.copy()
    q[1] = 40.0  # a second chamber below the highest: its elongation loses 10 % too
    fq, fl = base.forward_pressures(q), arm.forward_pressures(q)
    rest = float(np.mean(cfg["segments"][0]["rest_lengths_mm"]))
    assert fl.length_mm[0] == pytest.approx(rest + 0.9 * (fq.length_mm[0] - rest), rel=1e-12)
    assert fl.theta_rad[0] == pytest.approx(0.5 * fq.theta_rad[0], rel=1e-12)
    assert fl.length_mm[1] == pytest.approx(fq.length_mm[1], rel=1e-12)  # segment 2 vented
    # a marker offset of 5 mm along the tip axis: the tip moves 5 mm along the end frame's z
    cfg = _base_cfg()
    cfg["segments"][-1]["marker_offset_mm"] = [0.0, 0.0, 5.0]
    arm = arm_from_text(_yaml(cfg), "m.yaml")
    fm = arm.forward_pressures(p)
    np.testing.assert_allclose(fm.tip_mm, fb.tip_mm + 5.0 * fb.frames[-1, :3, 2], rtol=1e-12)
    np.testing.assert_allclose(fm.frames, fb.frames, rtol=1e-12)
    # sag: each marker moves along g by c r^2
    cfg = _base_cfg()
    cfg["gravity_sag"] = {"per_mm2": 1e-4}
    arm = arm_from_text(_yaml(cfg), "g.yaml")
    t = fb.tip_mm
    want = t + 1e-4 * (t[0] ** 2 + t[1] ** 2) * np.array([0, 0, -1.0])
    np.testing.assert_allclose(arm.tips_from_pressures(p), want, rtol=1e-12)


def test_terms_jacobian_matches_finite_differences():
    arm = arm_from_text(_yaml(_terms_cfg()), "terms.yaml")
    lo, hi = arm.pressure_range_kpa()
    p = _rand_p(arm, 20, seed=5)
    p = np.clip(p, lo + 1e-3, hi - 1e-3)
    _, jac = arm.jacobian_pressures(p)
    h = 1e-5
    for c in range(arm.n_chambers):
        dp = np.zeros(arm.n_chambers)
        dp[c] = h
        fd = (arm.tips_from_pressures(p + dp) - arm.tips_from_pressures(p - dp)) / (2 * h)
        np.testing.assert_allclose(jac[:, :, c], fd, atol=2e-5, rtol=1e-5)
    ls = arm.lengths_from_pressures(p)
    _, jl = arm.jacobian_lengths(ls)
    for c in range(arm.n_chambers):
        dl = np.zeros(arm.n_chambers)
        dl[c] = h
        fd = (arm.tips_from_lengths(ls + dl) - arm.tips_from_lengths(ls - dl)) / (2 * h)
        np.testing.assert_allclose(jl[:, :, c], fd, atol=2e-5, rtol=1e-5)


def test_per_chamber_curves_override_the_segments():
    cfg = _terms_cfg()
    arm = arm_from_text(_yaml(cfg), "terms.yaml")
    p = np.zeros(6)
    for j in range(3):
        q = p.copy()
        q[j] = 80.0
        ls = arm.lengths_from_pressures(q)
        want = cfg["segments"][0]["chamber_calibration"][j]["actuated"]["length_mm"][-1]
        assert ls[j] == pytest.approx(want, rel=1e-12)
    np.testing.assert_allclose(
        arm.pressures_from_lengths(arm.lengths_from_pressures(q)), q, atol=1e-6
    )
    # the reach solves on the new model
    target = arm.tips_from_pressures(np.array([30.0, 60, 10, 0, 70, 20]))
    res = arm.reach(target)
    assert res.reachable and res.residual_mm <= 1e-3


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda s: s["ballooning"].update(offset_mm=[1.0, 2.0]), "starts at"),
        (lambda s: s["ballooning"].update(offset_mm=[s["chamber_offset_mm"], 1.0]), "decrease"),
        (lambda s: s["ballooning"].update(pressure_kpa=[0, 50]), "cover the range"),
        (lambda s: s["ballooning"].update(length_loss=[0.1, 0.2]), "start at 0"),
        (lambda s: s["ballooning"].update(length_loss=[0.0, 0.2, 0.3]), "length_loss has"),
        (lambda s: s["ballooning"].update(length_loss=[0.0, 1.2]), "below 1"),
        (lambda s: s.update(marker_offset_mm=[0.0, 1.0]), "marker_offset_mm"),
        (lambda s: s.pop("chamber_calibration"), "needs calibration"),
    ],
)
def test_bad_terms_name_the_field(edit, message):
    cfg = _terms_cfg()
    seg = cfg["segments"][1]
    seg["ballooning"] = {"pressure_kpa": [0, 80], "offset_mm": [seg["chamber_offset_mm"]] * 2}
    edit(seg)
    with pytest.raises(InputError) as e:
        arm_from_text(_yaml(cfg), "bad.yaml")
    assert message in str(e.value)
    assert "bad.yaml" in str(e.value)


def test_an_identified_arm_file_predicts_and_reaches():
    """tests/data/identified_arm.yaml: `armctl calibrate` on a fake-rig identification run
    (per-chamber curves, ballooning, marker offsets)."""
    arm = load_arm("tests/data/identified_arm.yaml")
    assert arm.terms.active and arm.terms.balloon_segments == [0, 1] and arm.terms.has_markers
    p = _rand_p(arm, 50, seed=9)
    tips = arm.tips_from_pressures(p)
    for i in range(0, 50, 7):
        res = arm.reach(tips[i])
        assert res.reachable and res.residual_mm <= 1e-3
        np.testing.assert_allclose(arm.tips_from_pressures(res.pressures_kpa), tips[i], atol=2e-3)
