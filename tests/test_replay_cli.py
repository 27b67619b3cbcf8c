"""The commands as a user runs them (subprocess): exit codes, one-line errors, --json."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
from _analysis_helpers import ROOT, synthetic_log
from _run_helpers import armctl_here

PY = os.environ.get("ARMCTL_TEST_PYTHON", sys.executable)


def armctl(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [PY, "-m", "armctl", *args], capture_output=True, text=True, timeout=180, cwd=ROOT
    )


def _one_line_error(r: subprocess.CompletedProcess, *needles: str) -> None:
    assert r.returncode == 2, (r.returncode, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    for n in needles:
        assert n in lines[0], lines[0]


def test_bad_inputs_exit_2_with_one_line(tmp_path: Path) -> None:
    """In this process (the refusals are the CLI's; a subprocess's exit and stderr are
    checked by the other tests of this file)."""
    txt = tmp_path / "notes.mcap"
    txt.write_text("hello\n")
    _one_line_error(armctl_here("replay", str(txt)), str(txt), "not an MCAP file")
    _one_line_error(armctl_here("analyze", str(txt)), str(txt))
    log = tmp_path / "run.mcap"
    synthetic_log(log, n_samples=200)
    _one_line_error(armctl_here("replay", str(log), "--rate", "20"), "--rate")
    # a sweep of hostile numbers: a billion loops were planned one by one (never ended),
    # a visual rate of 1e-300 Hz overflowed
    _one_line_error(armctl_here("replay", str(log), "--dry-run", "--loop", "10**9"), "--loop")
    _one_line_error(
        armctl_here("replay", str(log), "--dry-run", "--loop", "1000000000"), "--loop", "10000"
    )
    arm = str(Path(__file__).parents[1] / "armctl" / "data" / "default_arm.yaml")
    _one_line_error(
        armctl_here(
            "replay", str(log), "--predict-only", "--arm", arm, "--visual-rate", "1e-300",
            "--out", str(tmp_path / "p.mcap"),
        ),
        "--visual-rate",
        "0.01 Hz",
    )  # fmt: skip
    assert not (tmp_path / "p.mcap").exists()
    bad = tmp_path / "m.csv"
    bad.write_text("time_s,marker,x_mm,y_mm,z_mm\n0,tip,1,2,x\n")
    _one_line_error(
        armctl_here("import-markers", str(log), str(bad), "--align", "start"), f"{bad}:2", "z_mm"
    )
    lengths = tmp_path / "l.csv"
    lengths.write_text("segment,chamber,pressure_kpa,l1_mm,l2_mm,l3_mm\n1,1,-5,80,76,76\n")
    _one_line_error(
        armctl_here("calibrate", str(lengths), "-o", str(tmp_path / "a.yaml")),
        f"{lengths}:2",
        "pressure_kpa",
    )
    r = armctl_here("replay", str(txt), "--json")
    assert r.returncode == 2 and json.loads(r.stdout)["ok"] is False


def test_replay_json_end_to_end(tmp_path: Path) -> None:
    log = tmp_path / "run.mcap"
    synthetic_log(log, n_samples=300)
    out = tmp_path / "replayed.mcap"
    r = armctl("replay", str(log), "--rate", "5", "--out", str(out), "--json")
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout)
    assert rep["exit_code"] == 0 and rep["samples"] + rep["missed"] == 300
    assert rep["speed"] == 5.0 and len(rep["source_sha256"]) == 64
    assert rep["timing"]["compared_samples"] == rep["samples"]
    r = armctl("info", str(out), "--json")
    assert r.returncode == 0


def test_calibrated_arm_works_with_predict_run_and_predict_only(tmp_path: Path) -> None:
    from armctl.analysis.calibration_fit import IdentRecord, write_lengths_csv
    from armctl.model import load_arm

    arm = load_arm(None)
    seg, ch, p, ls = [], [], [], []
    for s in (1, 2):
        for lv in (0.0, 40.0, 60.0, 80.0):
            pk = np.zeros(6)
            pk[3 * (s - 1)] = lv
            seg.append(s)
            ch.append(1 if lv else 0)
            p.append(lv)
            ls.append(arm.lengths_from_pressures(pk)[3 * (s - 1) : 3 * s] * 1.02)
    csv = tmp_path / "lengths.csv"
    write_lengths_csv(csv, IdentRecord(np.array(seg), np.array(ch), np.array(p), np.array(ls)))
    fitted = tmp_path / "fitted.yaml"
    r = armctl("calibrate", str(csv), "-o", str(fitted), "--json")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["out"] == str(fitted)
    r = armctl("predict", "--pressures", "40,0,0,0,60,0", "--arm", str(fitted), "--json")
    assert r.returncode == 0, r.stderr
    tip = json.loads(r.stdout)["tip_mm"]
    assert np.all(np.isfinite(tip))
    r = armctl(
        "run",
        str(ROOT / "protocols" / "s-motion.yaml"),
        "--arm",
        str(fitted),
        "--dry-run",
        "--json",
    )
    assert r.returncode == 0, r.stderr
    log = tmp_path / "pred.mcap"
    synthetic_log(log, n_samples=200, predictions=True)
    r = armctl("replay", str(log), "--predict-only", "--arm", str(fitted), "--json")
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout)
    assert rep["samples"] == 200 and Path(rep["out"]).exists()
