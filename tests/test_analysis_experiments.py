"""The experiment scripts run (reduced mode) and write their figure, table and numbers."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from armctl.model import load_arm

ROOT = Path(__file__).resolve().parents[1]
PY = os.environ.get("ARMCTL_TEST_PYTHON", sys.executable)


def _run(script: str, out: Path, *extra: str) -> str:
    r = subprocess.run(
        [PY, str(ROOT / "experiments" / script), "--quick", "--out", str(out), *extra],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=ROOT,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    return r.stdout


@pytest.fixture(scope="module")
def out(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("experiments")


def test_fig5_then_fig6_with_the_calibrated_arm(out: Path) -> None:
    text = _run("fig5_identification.py", out)
    assert "paper: 117.2 mm" in text and "paper: 174.0 mm" in text
    arm = load_arm(out / "fig5_calibrated_arm.yaml")  # usable as an arm file
    assert arm.n_segments == 2
    assert (out / "fig5_identification.png").stat().st_size > 1000
    text = _run("fig6_location_error.py", out, "--arm", str(out / "fig5_calibrated_arm.yaml"))
    res = json.loads((out / "fig6_location_error.json").read_text())
    by = {lv["level_kpa"]: lv for lv in res["levels"]}
    assert set(by) == {40.0, 50.0, 60.0, 70.0, 80.0} and by[40.0]["n"] == 2
    assert max(by[k]["mean_mm"] for k in (40.0, 50.0, 60.0, 70.0)) < 8.0
    assert by[80.0]["mean_mm"] > 3 * by[70.0]["mean_mm"]  # the steep rise at 80 kPa
    re80 = {lv["level_kpa"]: lv for lv in res["repredicted"]}[80.0]["mean_mm"]
    assert re80 < by[80.0]["mean_mm"]  # calibrating on the rig absorbs part of the ballooning
    assert "| 80 |" in (out / "fig6_location_error.md").read_text()
    assert "paper: 39.5 mm" in text


def test_fig3_workspace(out: Path) -> None:
    text = _run("fig3_workspace.py", out)
    res = json.loads((out / "fig3_workspace.json").read_text())
    assert res["model_two_segments"]["hollow"]["radius_mm"] > 0
    assert res["measured"]["count"] > 10
    assert (out / "fig3_workspace.png").stat().st_size > 1000
    assert "paper: about 40 mm across" in text


def test_fig6_with_one_trial_per_level_shows_no_sd(tmp_path: Path) -> None:
    """n = 1: analyze's sd_mm is null; the script's table shows '-' and says so, no crash."""
    text = _run("fig6_location_error.py", tmp_path, "--repetitions", "1")
    res = json.loads((tmp_path / "fig6_location_error.json").read_text())
    assert res["levels"] and all(lv["n"] == 1 for lv in res["levels"])
    assert all(lv["sd_mm"] is None for lv in res["levels"])
    rows = [
        r
        for r in (tmp_path / "fig6_location_error.md").read_text().splitlines()
        if r.startswith("| 80 |")
    ]
    assert rows and rows[0].split("|")[4].strip() == "-"  # the SD column
    assert "SD undefined" in text and "SD - mm" in text
