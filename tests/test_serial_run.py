"""`armctl run protocols/demo.yaml --backend itv0030 --port <pty>` end to end, clean, at 2 %
byte corruption and at 5 % dropped replies, against the emulator in its own process; and a
board that vanishes mid-run (safe-state path: exit 1, one clear message, log finished)."""

from __future__ import annotations

import json
import math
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
    peak = max(max(m["kpa"]) for m in ms if m.get("confirmed", True))
    assert peak > 30.0  # the regulators really moved
    assert res["unconfirmed"] <= 0.1 * res["samples"]  # a clean link (some CPU contention)
    assert last_command(log)["kpa"] == [0.0] * 6
    desc = json.loads(log.metadata()["run"]["backend_description"])
    assert desc["backend"] == "itv0030" and desc["protocol"] == "1.0"


@pytest.mark.slow
# corruption at 2 % (1 % proved nothing 2 % does not: one real-time demo run less) and drops
@pytest.mark.parametrize("fault", [("--corrupt-rate", "0.02"), ("--drop-rate", "0.05")])
def test_demo_completes_on_a_noisy_link_with_default_options(tmp_path, fault):
    out = tmp_path / "noisy.mcap"
    with emulator("--pty", *fault, "--seed", "7") as emu:
        p, res = run(emu.url, out)  # default options: the time budget rides it through
    assert p.returncode == 0, p.stderr
    assert res["exit_code"] == 0 and res["vented"] is True
    log, ms = measured(out)
    unconfirmed = [m for m in ms if m.get("confirmed") is False]
    assert len(unconfirmed) == res["unconfirmed"] > 0  # counted in the summary and the log
    # unknown, not invented (null in format 1, NaN in format 2's binary records)
    assert all(v is None or math.isnan(v) for m in unconfirmed for v in m["kpa"])
    assert log.metadata()["run_status"]["unconfirmed"] == str(res["unconfirmed"])
    assert last_command(log)["kpa"] == [0.0] * 6
    from armctl.cli.info_cmd import log_info

    assert log_info(out)["unconfirmed"] == res["unconfirmed"]


@pytest.mark.slow
def test_a_dying_board_ends_the_run_within_the_link_timeout(tmp_path):
    out = tmp_path / "dies.mcap"
    with emulator("--pty", "--die-after", "3") as emu:
        p, res = run(emu.url, out, "--backend-opt", "link_timeout_ms=100")
    assert p.returncode == 1, p.stderr
    assert "the link to the board" in res["reason"] and "is down" in res["reason"]
    assert p.stderr.count("\n") <= 4 and "Traceback" not in p.stderr
    import re

    silent_ms = float(re.search(r"no valid reply for (\d+) ms", res["reason"]).group(1))
    # link_timeout_ms (100) plus at most one sample (10 ms); slack for a loaded machine
    assert 100 <= silent_ms <= 100 + 10 + 40
    log = open_log(out)
    assert not log.truncated and log.metadata()["run_status"]["exit_code"] == "1"
    events = [m["event"] for _t, _s, m in log.iter_messages(["/run/event"])]
    assert "end" in events and "vent" in events  # through the safe state


@pytest.mark.slow
def test_board_vanishing_mid_run_aborts_through_the_safe_state_path(tmp_path):
    out = tmp_path / "vanish.mcap"
    with emulator("--pty", "--exit-after", "4") as emu:  # after the (loaded) start-up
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
