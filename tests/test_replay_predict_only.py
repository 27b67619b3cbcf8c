"""``replay --predict-only``: predictions recomputed with another arm agree with predict."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest
import typer
import yaml
from _analysis_helpers import synthetic_log
from _log_helpers import HALF_STEP
from typer.testing import CliRunner

from armctl.analysis.logdata import load_run
from armctl.cli import replay_cmd
from armctl.log import topics
from armctl.log.reader import open_log
from armctl.model import load_arm
from armctl.predict.messages import BACKBONE_POINTS, RESOLUTION
from armctl.replay.predict_only import predict_only


@pytest.fixture(scope="module")
def other_arm(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from armctl.model.arm import builtin_arm_text

    data = yaml.safe_load(builtin_arm_text())
    for seg in data["segments"]:
        seg["chamber_offset_mm"] = 9.0
        seg["dead_length_mm"] = 11.0
    p = tmp_path_factory.mktemp("arm") / "other_arm.yaml"
    p.write_text(yaml.safe_dump(data))
    return p


def _states(path: Path) -> dict[tuple[int, str], np.void]:
    """(sample, source) -> that ArmState's row of ``Log.table``."""
    t = open_log(path).table("/prediction/state")
    names = {v: k for k, v in topics.SOURCE.items()}
    return {(int(r["sample"]), names[int(r["source"])]): r for r in t}


def test_predict_only_matches_predict(tmp_path: Path, other_arm: Path) -> None:
    src = tmp_path / "run.mcap"
    synthetic_log(src, n_samples=1000, predictions=True, seed=4)
    before = hashlib.sha256(Path(src).read_bytes()).hexdigest()
    out = tmp_path / "repredicted.mcap"
    arm = load_arm(other_arm)
    rep = predict_only(src, out, arm, source_sha256=before, batch=300)  # batch edges inside
    assert hashlib.sha256(Path(src).read_bytes()).hexdigest() == before
    assert rep["samples"] == 1000
    data, _ = load_run(src)
    new = _states(out)
    old = _states(src)
    # the measured state every sample, the commanded one on the visual samples (10 Hz)
    assert sorted(k for k, src in new if src == "commanded") == list(range(0, 1000, 10))
    assert sorted(k for k, src in new if src == "measured") == list(range(1000))
    idx = np.random.default_rng(0).choice(1000, 30, replace=False).tolist() + [0, 299, 300, 999]
    for k in idx:
        p = np.clip(data.measured.values[k], 0, 80)
        want = arm.predict_dict(p)  # what `armctl predict --pressures ... --arm` prints
        got = new[(k, "measured")]
        # the log holds each number rounded to its resolution: within half a step of it
        np.testing.assert_allclose(got["tip_mm"], want["tip_mm"], rtol=0, atol=HALF_STEP["mm"])
        for s, ws in enumerate(want["segments"]):
            for key, res in (("kappa_per_mm", "kappa_per_mm"), ("phi_rad", "rad"),
                             ("theta_rad", "rad"), ("length_mm", "mm")):  # fmt: skip
                assert got[key][s] == pytest.approx(ws[key], rel=0, abs=HALF_STEP[res])
            np.testing.assert_allclose(
                got["chamber_lengths_mm"][3 * s : 3 * s + 3], ws["chamber_lengths_mm"], rtol=0,
                atol=HALF_STEP["mm"],
            )  # fmt: skip
            np.testing.assert_allclose(
                got["end_mm"][3 * s : 3 * s + 3], ws["end_mm"], rtol=0, atol=HALF_STEP["mm"]
            )
        k_c = k - k % 10  # the commanded state of this sample's visual one
        wc = arm.predict_dict(data.command.values[k_c])
        np.testing.assert_allclose(
            new[(k_c, "commanded")]["tip_mm"], wc["tip_mm"], rtol=0, atol=HALF_STEP["mm"]
        )
        # and it is a different arm from the recorded one
        assert np.linalg.norm(np.subtract(old[(k, "measured")]["tip_mm"], got["tip_mm"])) > 0.1
    # everything else is copied; the new log names its source
    log = open_log(out)
    assert log.topics()["/pressure/command"].count == 1000
    assert log.metadata()["replay"]["source_sha256"] == before
    assert any(a.name == "arm/other_arm.yaml" for a in log.attachments())
    assert log.topics()["/prediction/tip"].count == 100  # the visual samples


def test_predict_only_cli(tmp_path: Path, other_arm: Path) -> None:
    src = tmp_path / "run.mcap"
    synthetic_log(src, n_samples=300, predictions=True)
    app = typer.Typer()
    replay_cmd.register(app)
    app.command("noop")(lambda: None)
    out = tmp_path / "p.mcap"
    r = CliRunner().invoke(
        app,
        [
            "replay",
            str(src),
            "--predict-only",
            "--arm",
            str(other_arm),
            "--out",
            str(out),
            "--json",
        ],
    )
    assert r.exit_code == 0, r.output
    assert '"mode": "predict-only"' in r.output and out.exists()
    r = CliRunner().invoke(app, ["replay", str(src), "--predict-only"])
    assert r.exit_code != 0 and "--arm" in str(r.exception)


def test_predict_only_backbone_matches_the_model(tmp_path: Path, other_arm: Path) -> None:
    src = tmp_path / "run.mcap"
    synthetic_log(src, n_samples=50, predictions=True, seed=2)
    out = tmp_path / "bb.mcap"
    arm = load_arm(other_arm)
    predict_only(src, out, arm, source_sha256="x", visual_rate_hz=20.0)
    data, _ = load_run(src)
    msgs = [o for _, _, o in open_log(out).iter_messages(["/prediction/backbone"])]
    assert len(msgs) == 10  # 100 Hz log, backbone at 20 Hz: every 5th sample
    for o in msgs:
        ent = o["entities"][0]
        k = int({m["key"]: m["value"] for m in ent["metadata"]}["sample"])
        assert k % 5 == 0
        p = np.clip(data.measured.values[k], 0, 80)
        want = np.asarray(arm.backbone_mm(arm.lengths_from_pressures(p), BACKBONE_POINTS))
        want = want.reshape(-1, 3)
        got = np.array([[q["x"], q["y"], q["z"]] for q in ent["lines"][0]["points"]]) * 1e3
        # rounded to the backbone's step (10 um): within half of it
        np.testing.assert_allclose(
            got, want, rtol=0, atol=RESOLUTION["backbone_m"] * 1e3 / 2 + 1e-9
        )
