"""The marker fit (armctl.analysis.identify_fit / identify): a known arm is recovered from
noiseless markers, noisy markers give SDs that cover the truth, folds never split a capture
group, and `armctl calibrate` on a fake-rig log writes an identified arm or refuses (exit 1,
nothing written) when a held-out group is worse than the base arm."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from armctl.analysis.identify import identify, spec_dict
from armctl.analysis.identify_data import Captures
from armctl.analysis.identify_fit import ParamSpace, fit, folds, predict_markers
from armctl.model import load_arm
from armctl.model.arm import Arm, arm_from_text

ROOT = Path(__file__).resolve().parents[1]


def _poses() -> tuple[np.ndarray, list[str]]:
    """Every chamber alone on a staircase, pairs of a segment, both segments together."""
    ps, gs = [], []
    for c in range(6):
        for lv in (10, 20, 30, 40, 50, 60, 70, 75, 80):
            p = np.zeros(6)
            p[c] = lv
            ps.append(p)
            gs.append(f"c{c + 1} {lv}")
        for lv in (30, 60, 80):
            p = np.zeros(6)
            p[c], p[3 * (c // 3) + (c + 1) % 3] = lv, lv / 2
            ps.append(p)
            gs.append(f"c{c + 1}+ {lv}")
    for lv in (40, 60, 80):
        for j in range(3):
            p = np.zeros(6)
            p[j], p[3 + (j + 1) % 3] = lv, lv
            ps.append(p)
            gs.append(f"both c{j + 1} {lv}")
    ps.append(np.zeros(6))
    gs.append("rest")
    return np.array(ps), gs


def _truth(space: ParamSpace) -> np.ndarray:
    rng = np.random.default_rng(4)
    v = space.base_values().copy()
    for i, p in enumerate(space.params):
        if p.kind == "rest":
            v[i] += rng.normal(0, 0.8)
        elif p.kind == "angle":
            v[i] += rng.normal(0, 3.0)
        elif p.kind == "marker":
            v[i] += (0.5, -0.4, 2.4)[p.index[0]]
        elif p.kind == "step":
            v[i] *= 1.0 + rng.normal(0, 0.05)
        elif p.kind == "balloon" and space.bknots[p.segment][p.index[0]] >= 70:
            v[i] = 0.04
    return v


def _captures(arm: Arm, poses, groups, n: int, sd: float, seed: int = 0) -> Captures:
    rng = np.random.default_rng(seed)
    m = predict_markers(arm, poses)  # (c, 2, 3)
    samples = np.repeat(m, n, axis=0) + rng.normal(0.0, sd, (len(poses) * n,) + m.shape[1:])
    return Captures(
        poses,
        list(groups),
        list(groups),
        np.repeat(np.arange(len(poses)), n),
        samples,
        ["s1_end", "tip"],
    )


@pytest.fixture(scope="module")
def known():
    base = load_arm()
    space = ParamSpace(base, gravity=False)
    truth = _truth(space)
    return base, space, truth, Arm(space.spec(truth), "truth")


def test_known_arm_recovered_from_noiseless_markers(known):
    base, space, truth, arm = known
    poses, groups = _poses()
    res = fit(_captures(arm, poses, groups, 1, 0.0), space)
    # the weak priors (toward the base arm, smooth curves) bias a noiseless fit a little
    tol = {"rest": 0.4, "angle": 0.1, "marker": 0.4, "step": 0.4, "passive": 0.4}
    checked = 0
    for i, p in enumerate(space.params):
        if p.name in res.held_reasons or p.kind not in tol:
            continue
        t = tol[p.kind]
        if p.kind == "step":  # the 80 kPa steps are 18-37 mm long: 2 %
            t = max(t, 0.02 * truth[i])
        if p.kind == "passive":  # what smoothness prior there is pulls most on these: 10 %
            t = max(t, 0.1 * abs(truth[i]))
            if space.knots[p.segment][p.index[1]] >= 75:
                # at the top knot, the passive curve, the actuated step and d(p) trade off;
                # only pairs at unequal levels tell them apart
                t = 1.5
        if p.name.startswith("s2.rest") or p.name == "s2.marker_z_mm":
            # the last segment's mean length and its marker's z along the tip axis move the
            # tip alike but for the bend: the weakest direction of the fit (SD ~1.3 mm at
            # 0.4 mm noise, next test)
            t = 1.0
        assert abs(res.values[i] - truth[i]) <= t, (p.name, res.values[i], truth[i])
        checked += 1
    assert checked >= 50  # rest lengths, angles, marker offsets, the curves' steps
    # the top of the ballooning (exercised at 75 and 80 kPa) is found
    d = {p.name: res.values[i] for i, p in enumerate(space.params)}
    assert d["s1.ballooning_step_80kPa"] == pytest.approx(0.04, abs=0.01)
    assert d["s2.ballooning_step_80kPa"] == pytest.approx(0.04, abs=0.01)
    assert res.rms_mm < 0.05
    # what no pose reaches is held at the base arm's value, and said so
    for name in res.held:
        i = space.names.index(name)
        assert res.values[i] == space.base_values()[i]


def test_the_ballooning_length_loss_is_fitted(known):
    """A true arm whose segments lose 2 % of their mean elongation at 70 kPa and 5 % at 80.
    Markers tell lambda(p) only through chambers of one segment at unequal levels, and then
    only up to a common factor of (1 - lambda) that the chambers' own curves absorb; so the
    test is the prediction: on unequal-level poses of both segments no fitted pose has, the
    arm fitted with lambda is within 0.15 mm of the truth and beats the same fit without it."""
    base, space, truth, _ = known
    truth = truth.copy()
    for i, p in enumerate(space.params):
        if p.kind == "loss":
            kn = space.bknots[p.segment][p.index[0]]
            truth[i] = {70.0: 0.02, 80.0: 0.03}.get(float(kn), 0.0)
    arm = Arm(space.spec(truth), "lossy")
    assert arm.terms.loss_segments == [0, 1]
    poses, groups = _poses()
    extra, names = [], []
    for s in (0, 3):  # uneven pairs, as protocols/identification.yaml has them
        for j in range(3):
            for hi, lo in ((80, 70), (80, 60), (70, 50)):
                p = np.zeros(6)
                p[s + j], p[s + (j + 1) % 3] = hi, lo
                extra.append(p)
                names.append(f"uneven c{s + j + 1} {hi}/{lo}")
    caps = _captures(arm, np.vstack([poses, extra]), groups + names, 1, 0.0)
    with_loss = fit(caps, space)
    without = fit(caps, space, free=np.array([p.kind != "loss" for p in space.params]))
    assert any(k.ballooning.length_loss for k in with_loss.spec.segments)
    assert all(k.ballooning.length_loss is None for k in without.spec.segments)
    test = np.array([[80, 55, 0, 0, 70, 35], [0, 72, 80, 80, 0, 50], [65, 0, 80, 20, 80, 60]])
    want = arm.tips_from_pressures(test)
    e_loss = np.linalg.norm(with_loss.arm.tips_from_pressures(test) - want, axis=-1)
    e_none = np.linalg.norm(without.arm.tips_from_pressures(test) - want, axis=-1)
    assert e_loss.max() < 0.15, e_loss
    assert e_loss.max() < e_none.max(), (e_loss, e_none)


def test_noise_gives_uncertainties_that_cover_the_truth(known):
    base, space, truth, arm = known
    poses, groups = _poses()
    res = fit(_captures(arm, poses, groups, 4, 0.4, seed=2), space)
    z = []
    for i, p in enumerate(space.params):
        if p.name in res.held_reasons or p.kind not in ("rest", "angle", "marker", "step"):
            continue
        assert np.isfinite(res.sd[i]) and res.sd[i] > 0
        z.append((res.values[i] - truth[i]) / res.sd[i])
    z = np.abs(np.array(z))
    assert len(z) >= 50
    assert np.mean(z <= 2.0) >= 0.8  # ~95 % expected within 2 SD; priors pull a little
    assert z.max() <= 5.0


def test_folds_never_split_a_capture_group():
    rng = np.random.default_rng(1)
    for trial in range(20):
        groups = [f"g{int(v)}" for v in rng.integers(0, 3 + trial, size=40)]
        f = folds(groups, 5)
        for g in set(groups):
            assert len({int(f[i]) for i in range(len(groups)) if groups[i] == g}) == 1
        assert f.max() + 1 == min(5, len(set(groups)))


def test_identify_reports_every_group_and_held_parameters(known):
    base, space, truth, arm = known
    poses, groups = _poses()
    caps = _captures(arm, poses, groups, 2, 0.3, seed=5)
    rep = identify(caps, base, k=3)
    assert {r["group"] for r in rep["per_group"]} == set(groups)
    for r in rep["per_group"]:
        for key in ("base", "in_sample", "held_out"):
            assert set(r[key]) == {"mean_mm", "p95_mm", "max_mm", "n"}
        above = r["held_out"]["mean_mm"] > r["base"]["mean_mm"]
        assert r["above_base"] == above
        assert r["worse_than_base"] == (
            above and r["held_out"]["mean_mm"] > r["base"]["mean_mm"] + r["noise_margin_mm"]
        )
    # the base arm lacks the 2.4 mm marker offset: the identified arm is far better
    assert rep["tip_error_mm"]["in_sample_mean"] < 0.5 * rep["tip_error_mm"]["base_mean"]
    held = [p for p in rep["parameters"] if p["held"]]
    assert {p["name"] for p in held} == set(rep["held_parameters"])
    assert all(p["sd"] is None and p["why_held"] for p in held)
    # the fitted spec is a valid arm file that predicts what the fit predicted
    written = arm_from_text(yaml.safe_dump(spec_dict(rep["_fit"].spec)), "fitted.yaml")
    np.testing.assert_allclose(
        written.tips_from_pressures(poses), rep["_fit"].arm.tips_from_pressures(poses), atol=1e-5
    )


# ------------------------------------------------------------------ the command on a real log
PROTOCOL = """\
name: tiny-identification
rate_hz: 100
limits: {max_pressure_kpa: 100, max_slew_kpa_s: 50}
steps:
  - {kind: vent}
  - {kind: hold, duration_s: 1.0}
  - kind: sweep
    name: single
    chambers: [s1c1, s1c2, s1c3, s2c1, s2c2, s2c3]
    levels_kpa: [40, 70, 80]
    rise_s: 2.0
    settle: {tol_kpa: 2.0, settle_s: 0.5, timeout_s: 5.0}
    hold_s: 1.0
    vent_s: 1.0
    rest_s: 1.0
  - kind: sweep
    name: both
    levels_kpa:
      s1c1+s2c2: [50, 80]
      s1c2+s2c3: [60, 80]
      s1c3+s2c1: [40, 75]
    rise_s: 2.0
    settle: {tol_kpa: 2.0, settle_s: 0.5, timeout_s: 5.0}
    hold_s: 1.0
    vent_s: 1.0
    rest_s: 1.0
"""


def _armctl(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "armctl", *args], capture_output=True, text=True, cwd=ROOT
    )


@pytest.fixture(scope="module")
def rig_log(tmp_path_factory):
    d = tmp_path_factory.mktemp("ident")
    (d / "p.yaml").write_text(PROTOCOL)
    log = d / "ident.mcap"
    r = _armctl("run", str(d / "p.yaml"), "--out", str(log), "--time-scale", "0.05", "-q")
    assert r.returncode == 0, r.stderr
    return d, log


def test_calibrate_fits_the_markers_of_a_rig_log(rig_log):
    d, log = rig_log
    out = d / "identified.yaml"
    r = _armctl("calibrate", str(log), "-o", str(out), "--json", "--plot", str(d / "p.png"))
    assert r.returncode in (0, 1), r.stderr
    rep = json.loads(r.stdout)
    assert rep["source_kind"] == "log-markers"
    assert rep["captures"] >= 20 and rep["folds"] == 5
    assert rep["tip_error_mm"]["in_sample_mean"] < 0.3 * rep["tip_error_mm"]["base_mean"]
    if r.returncode == 0:
        arm = load_arm(out)
        assert arm.terms.active  # marker offsets, ballooning
        assert (d / "p.png").stat().st_size > 10_000
    else:  # refused: nothing written, the groups named
        assert rep["refused"] and rep["worse_groups"] and not out.exists()


def test_calibrate_json_is_the_documented_shape(rig_log):
    import re

    d, log = rig_log
    r = _armctl("calibrate", str(log), "-o", str(d / "shape.yaml"), "--json", "--force")
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout)
    doc = (ROOT / "docs" / "json.md").read_text()
    row = next(ln for ln in doc.splitlines() if ln.startswith("| `calibrate` (a log"))
    text = row.split("|")[2].strip().split("`")[1]
    nested = dict(re.findall(r"(\w+)\[?\]? \{([^}]*)\}", text))
    top = {k.strip().removesuffix("[]") for k in re.sub(r"\{[^}]*\}", "", text).split(",")}
    assert set(rep) == top
    for key, inner in nested.items():
        got = rep[key][0] if isinstance(rep[key], list) else rep[key]
        assert set(got) == {k.strip() for k in inner.split(",")}, key


def test_calibrate_refuses_when_held_out_is_worse_than_the_base(rig_log):
    """Base arm = the fake rig's own true arm without its noise (its markers and ballooning
    as model terms): nothing can beat it on held-out groups, so calibrate refuses."""
    d, log = rig_log
    from armctl.sim.truearm import load_true_arm

    ta = load_true_arm()
    cfg = load_arm().config.model_dump(mode="json", exclude_none=True)
    lo, hi = ta.arm.pressure_range_kpa()
    grid = np.linspace(0, float(hi[0]), 81)
    for seg in cfg["segments"]:
        dd = seg["chamber_offset_mm"]
        g = np.array([float(ta.offset_growth(np.array([p]))[0]) for p in grid])
        seg["ballooning"] = {
            "pressure_kpa": grid.tolist(),
            "offset_mm": (dd * (1 + g - g[0])).tolist(),
        }
        seg["marker_offset_mm"] = [0.0, 0.0, 2.4]
    truth = d / "truth.yaml"
    truth.write_text(yaml.safe_dump(cfg))
    out = d / "refused.yaml"
    r = _armctl("calibrate", str(log), "-o", str(out), "--arm", str(truth))
    assert r.returncode == 1, (r.stdout, r.stderr)
    assert "WORSE THAN THE BASE ARM" in r.stdout
    assert "nothing written" in r.stdout
    assert not out.exists()
    r = _armctl("calibrate", str(log), "-o", str(out), "--arm", str(truth), "--force", "--json")
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout)
    assert rep["worse_groups"] and rep["written"] and out.exists()


@pytest.mark.timed  # goto runs on the real clock: beside the xdist workers (load 4-5) a loop
# once ran to its iteration limit within its error bounds; scripts/test runs it alone
def test_fig6_redone_with_the_identified_model(tmp_path):
    """experiments/fig6_identified.py --quick: the shipped identification protocol on the fake
    rig, calibrate, then the S-motion (never fitted): better than the paper's model at every
    level, and no collapse at 80 kPa; the closed loop (goto with the identified arm) ends
    no farther from its target than its open-loop start, within about 1 mm (2.5 at 80 kPa)."""
    r = subprocess.run(
        [sys.executable, str(ROOT / "experiments" / "fig6_identified.py"), "--quick", "--out",
         str(tmp_path)],
        capture_output=True, text=True, timeout=600, cwd=ROOT,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr[-3000:]
    res = json.loads((tmp_path / "fig6_identified.json").read_text())
    levels = {lv["level_kpa"]: lv for lv in res["levels"]}
    assert set(levels) == {40.0, 50.0, 60.0, 70.0, 80.0}
    for lv in levels.values():
        assert lv["identified_mean_mm"] < lv["paper_model_mean_mm"]
        # the true arm at the same measured pressures: the noise floor, below both models
        assert 0.0 < lv["floor_mean_mm"] < lv["paper_model_mean_mm"]
    assert levels[80.0]["paper_model_mean_mm"] > 20.0  # the paper's model collapses there
    assert levels[80.0]["identified_mean_mm"] < 5.8
    for k, lv in levels.items():  # the tracker's noise keeps some loops above 0.5 mm (the
        # most at 80 kPa, where the tip moves ~5 mm per kPa of the pressure sensor's noise)
        assert lv["closed_loop_mm"] <= lv["closed_loop_open_loop_mm"] + 1e-9
        assert lv["closed_loop_mm"] < (2.5 if k == 80.0 else 1.2)
        # at 80 kPa the target sits on the workspace's edge (a chamber at its limit): the
        # loop may end there as "nearest" (control/loop.py), by the noise of the run
        ok = ("converged", "stalled", "nearest") if k == 80.0 else ("converged", "stalled")
        assert lv["closed_loop_stopped"] in ok
    for lv in (70.0, 80.0):  # where the start is mm away, the loop corrects it
        assert levels[lv]["closed_loop_mm"] < 0.5 * levels[lv]["closed_loop_open_loop_mm"]
    assert (tmp_path / "fig6_identified.png").stat().st_size > 10_000
    assert load_arm(tmp_path / "fig6_identified_arm.yaml").terms.active


def test_gravity_sag_is_fitted_with_its_sign():
    """--gravity: a sag toward +z (an arm hanging down) is a negative coefficient along the
    default -z; the file written has it positive with the direction flipped."""
    base = load_arm()
    space = ParamSpace(base, gravity=True)
    truth = _truth(space)
    truth[space.names.index("gravity_per_mm2")] = -5e-4
    arm = Arm(space.spec(truth), "truth")
    poses, groups = _poses()
    res = fit(_captures(arm, poses, groups, 2, 0.3, seed=7), space)
    c = res.values[space.names.index("gravity_per_mm2")]
    assert c == pytest.approx(-5e-4, rel=0.1)
    d = spec_dict(res.spec)
    assert d["gravity_sag"]["per_mm2"] == pytest.approx(-c)
    assert d["gravity_sag"]["direction"] == [0.0, 0.0, 1.0]
    written = arm_from_text(yaml.safe_dump(d), "g.yaml")
    np.testing.assert_allclose(
        written.tips_from_pressures(poses), res.arm.tips_from_pressures(poses), atol=1e-5
    )
