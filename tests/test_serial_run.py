"""`armctl run protocols/demo.yaml --backend itv0030 --port <pty>` end to end, clean and at
1 % byte corruption, against the emulator in its own process; and a board that vanishes
mid-run (safe-state path: exit 1, one clear message, log finished)."""

from __future__ import annotations

import json
import subprocess

import pytest
from _hardware_helpers import PY, ROOT, emulator

from armctl.log.reader import open_log

DEMO = str(ROOT / "protocols" / "demo.yaml")


def run(port: str, out, *opts: str) -> tuple[subprocess.CompletedProcess, dict]:
    cmd = [PY, "-m", "armctl", "run", DEMO, "--backend", "itv0030", "--port", port]
    cmd += ["--out", str(out), "--json", "-q", *opts]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=120, cwd=out.parent)
    return p, json.loads(p.stdout.strip().splitlines()[-1])


def measured(out):
    log = open_log(out)
    assert not log.truncated
    return log, [m for _t, _ts, m in log.iter_messages(topics=["/pressure/measured"])]


def last_command(log):
    last = None
    for _t, _ts, m in log.iter_messages(topics=["/pressure/command"]):
        last = m
    return last


@pytest.mark.slow
def test_demo_runs_end_to_end_on_the_serial_backend(tmp_path):
    out = tmp_path / "demo.mcap"
    with emulator("--pty") as emu:
        p, res = run(emu.url, out)
    assert p.returncode == 0, p.stderr
    assert res["exit_code"] == 0 and res["vented"] is True
    log, ms = measured(out)
    assert len(ms) == res["samples"] > 500
    peak = max(max(m["kpa"]) for m in ms)
    assert peak > 30.0  # the regulators really moved
    assert last_command(log)["kpa"] == [0.0] * 6
    desc = json.loads(log.metadata()["run"]["backend_description"])
    assert desc["backend"] == "itv0030" and desc["protocol"] == "1.0"


@pytest.mark.slow
def test_demo_completes_at_one_percent_byte_corruption_with_retries_logged(tmp_path):
    out = tmp_path / "noisy.mcap"
    with emulator("--pty", "--corrupt-rate", "0.01", "--seed", "7") as emu:
        p, res = run(emu.url, out, "--backend-opt", "retries=15")
    assert p.returncode == 0, p.stderr
    log, ms = measured(out)
    retried = [m for m in ms if m["retries"] > 0]
    assert len(retried) >= 20  # about a third of the exchanges meet a damaged byte
    assert sum(m["retries"] for m in ms) >= len(retried)
    assert last_command(log)["kpa"] == [0.0] * 6


@pytest.mark.slow
def test_board_vanishing_mid_run_aborts_through_the_safe_state_path(tmp_path):
    out = tmp_path / "vanish.mcap"
    with emulator("--pty", "--exit-after", "1.5") as emu:
        p, res = run(emu.url, out)
    assert p.returncode == 1, p.stderr
    assert res["exit_code"] == 1 and "vanished" in (res.get("error") or "")
    assert "Traceback" not in p.stderr
    log = open_log(out)
    assert not log.truncated
    assert log.metadata()["run_status"]["exit_code"] == "1"


@pytest.mark.parametrize(
    ("opts", "needle"),
    [
        (["--port", "/dev/armctl-no-such-port"], "serial port /dev/armctl-no-such-port does not"),
        ([], "backend itv0030 needs --port"),
        (["--port", "loop://", "--backend-opt", "retries=many"], "retries='many'"),
    ],
)
def test_bad_serial_choices_exit_2_without_a_log(tmp_path, opts, needle):
    out = tmp_path / "never.mcap"
    cmd = [PY, "-m", "armctl", "run", DEMO, "--backend", "itv0030", "--out", str(out), *opts]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], p.stderr
    assert not out.exists()
