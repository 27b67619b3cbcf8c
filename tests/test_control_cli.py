"""`armctl goto` as a user runs it (real subprocesses): the JSON object, negative coordinates
as typed, SIGINT mid-loop (exit 130, vented), refused outputs and bad input (exit 2)."""

from __future__ import annotations

import json
import signal
import subprocess
import time

import numpy as np
import pytest
from _run_helpers import PY, ROOT, armctl, assert_safe_end, read_log

KEYS = {"target_mm", "tip_mm", "pressures_kpa", "open_loop_error_mm", "final_error_mm",
        "iterations", "converged", "reachable", "log", "ok", "exit_code"}


def _documented_keys() -> set[str]:
    """Top-level keys of goto's row in docs/json.md."""
    import re

    doc = (ROOT / "docs" / "json.md").read_text()
    row = next(ln for ln in doc.splitlines() if ln.startswith("| `goto` |"))
    keys = re.sub(r"\{[^}]*\}|\([^)]*\)", "", row.split("|")[2].strip().split("`")[1])
    return {k.strip() for k in keys.split(",") if k.strip()}


def test_goto_json_with_negative_coordinates(tmp_path):
    out = tmp_path / "g.mcap"
    r = armctl("goto", "-40", "30", "150", "--time-scale", "0.25", "--rate", "200",
               "--out", str(out), "--json")
    assert r.returncode == 0, r.stderr
    obj = json.loads(r.stdout)
    assert set(obj) == _documented_keys() and set(obj) >= KEYS
    assert obj["ok"] and obj["converged"]
    assert obj["target_mm"] == [-40.0, 30.0, 150.0] and obj["log"] == str(out)
    assert obj["final_error_mm"] <= 0.5
    err = np.linalg.norm(np.subtract(obj["tip_mm"], obj["target_mm"]))
    assert err == pytest.approx(obj["final_error_mm"])
    _, topics = assert_safe_end(out, 0)
    assert len(topics["/control/error"]) == obj["iterations"] + 1


def test_sigint_mid_loop_vents_and_exits_130(tmp_path):
    out = tmp_path / "int.mcap"
    proc = subprocess.Popen(
        [PY, "-m", "armctl", "goto", "0", "-50", "145", "--out", str(out), "--json"],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:  # wait for the first iteration: the loop is running
        assert proc.poll() is None, proc.stderr.read()
        try:
            if any(m.topic == "/control/error" for m in read_log(out)[0].iter_raw()):
                break
        except Exception:  # noqa: BLE001 - the log is being written
            pass
        time.sleep(0.1)
    else:
        raise AssertionError("no iteration logged")
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=20)
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr
    obj = json.loads(stdout)
    assert obj["exit_code"] == 130 and not obj["ok"] and obj["run"]["signal"] == "SIGINT"
    assert obj["run"]["vented"]
    assert_safe_end(out, 130)


def test_existing_out_and_bad_input_exit_2_without_moving(tmp_path):
    out = tmp_path / "old.mcap"
    out.write_bytes(b"x")
    r = armctl("goto", "0", "0", "150", "--out", str(out), "--json")
    assert r.returncode == 2 and "already exists" in r.stderr
    assert json.loads(r.stdout)["ok"] is False and out.read_bytes() == b"x"
    # --rate: 1e300 Hz never ended, 1e-300 Hz raised, before the loop rate had its bounds
    for args in (["0", "0", "abc"], ["0", "0"], ["0", "0", "150", "--tolerance-mm", "-1"],
                 ["0", "0", "150", "--tracker", "laser"], ["0", "0", "150", "--rate", "1e300"],
                 ["0", "0", "150", "--rate", "1e-300"]):
        r = armctl("goto", *args, "--out", str(tmp_path / "new.mcap"))
        assert r.returncode == 2, (args, r.stderr)
        assert r.stderr.startswith("armctl: error:") and "Traceback" not in r.stderr
        assert len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "new.mcap").exists()


def test_a_whole_number_too_big_for_a_float_check_is_a_number_or_refused():
    # --max-iterations 1e20 was a TypeError in np.isfinite (an int beyond int64); big is
    # allowed (the timeout bounds the loop), beyond a float is one line
    from armctl.control.run import _number
    from armctl.errors import InputError

    assert _number(10**20, "--max-iterations", 1, lo_open=False, integer=True) == 10**20
    with pytest.raises(InputError, match="must be a number"):
        _number(10**400, "--max-iterations", 1, lo_open=False, integer=True)
