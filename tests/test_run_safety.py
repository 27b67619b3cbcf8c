"""The safe state from outside: signals to a running `armctl run` (real subprocesses), kill -9,
and invalid input that must exit 2 before anything moves, without writing a log."""

from __future__ import annotations

import json
import re
import signal
import time
from pathlib import Path

import pytest
from _run_helpers import (
    PROTOCOLS,
    SIGNALS,
    armctl,
    assert_safe_end,
    commands,
    interrupt,
    read_log,
    start_run,
    wait_for_commands,
)

DEMO = PROTOCOLS / "demo.yaml"


@pytest.mark.parametrize("name", list(SIGNALS))
def test_signal_mid_run_vents_and_finishes_the_log(tmp_path, name):
    sig, code = SIGNALS[name]
    out = tmp_path / "sig.mcap"
    proc = start_run(str(DEMO), "--out", str(out), "--json")
    wait_for_commands(out, 1, proc)  # the first chunk is on disk: the arm is moving
    rc, stdout, stderr = interrupt(proc, sig)
    assert rc == code, stderr
    assert "Traceback" not in stderr
    res = json.loads(stdout)
    assert res["exit_code"] == code and res["signal"] == name and res["vented"]
    assert res["reason"] == f"interrupted by {name}"
    log, topics = assert_safe_end(out, code)
    status = log.metadata()["run_status"]
    assert status["signal"] == name and 0 < int(status["samples"]) < res["max_samples"]
    cmds = commands(topics)
    assert any(max(c["kpa"]) > 0 for c in cmds)  # it was moving when interrupted


def test_second_ctrl_c_cannot_cut_the_finalizer_short(tmp_path):
    out = tmp_path / "twice.mcap"
    proc = start_run(str(DEMO), "--out", str(out), "--quiet")
    wait_for_commands(out, 1, proc)
    proc.send_signal(signal.SIGINT)
    time.sleep(0.05)  # the second one lands while venting and closing (or just after)
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=20)
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr
    assert_safe_end(out, 130)


def test_kill_9_leaves_a_readable_truncated_log(tmp_path):
    out = tmp_path / "killed.mcap"
    proc = start_run(str(DEMO), "--out", str(out), "--quiet")
    n = wait_for_commands(out, 1, proc)
    proc.kill()
    proc.wait(timeout=10)
    log, topics = read_log(out)
    assert log.truncated and "run_status" not in log.metadata()
    assert len(topics["/pressure/command"]) >= n and "run" in log.metadata()
    r = armctl("info", str(out), "--json")
    assert r.returncode == 0, r.stderr


def _protocol(tmp_path: Path, text: str, name: str = "p.yaml") -> str:
    p = tmp_path / name
    p.write_text(text)
    return str(p)


DEMO_TEXT = DEMO.read_text()


def _line_of(text: str, fragment: str) -> int:
    return next(i for i, ln in enumerate(text.splitlines(), 1) if fragment in ln)


def _cases(tmp_path: Path) -> dict[str, tuple[list[str], str]]:
    existing = tmp_path / "exists.mcap"
    existing.write_bytes(b"")
    return {
        "missing-protocol": ([str(tmp_path / "nope.yaml")], "nope.yaml"),
        "yaml-syntax": (
            [_protocol(tmp_path, "name: x\nsteps: [\n  {kind: hold\n")],
            r"p\.yaml:\d+",
        ),
        "unknown-key": (
            [
                _protocol(
                    tmp_path, DEMO_TEXT.replace("rate_hz: 100", "rate_hz: 100\nbogus: 1"), "k.yaml"
                )
            ],
            rf"k\.yaml:{_line_of(DEMO_TEXT, 'rate_hz: 100') + 1}:\d+: bogus",
        ),
        "over-limit": (
            [
                _protocol(
                    tmp_path,
                    DEMO_TEXT.replace("target_kpa: {s1c1: 50}", "target_kpa: {s1c1: 150}", 1),
                )
            ],
            rf"p\.yaml:{_line_of(DEMO_TEXT, 'target_kpa: {s1c1: 50}')}:",
        ),
        "time-scale-zero": ([str(DEMO), "--time-scale", "0"], "--time-scale"),
        "fast-on-real-hw": (
            [str(DEMO), "--time-scale", "0.5", "--backend", "itv0030", "--port", "loop://"],
            "only allowed on the fake backend",
        ),
        "unknown-backend": ([str(DEMO), "--backend", "nosuch"], "unknown backend 'nosuch'"),
        "unknown-backend-opt": (
            [str(DEMO), "--backend-opt", "nosuch=1"],
            "unknown option 'nosuch'",
        ),
        "bad-backend-opt": ([str(DEMO), "--backend-opt", "seed=abc"], "seed"),
        "not-key-value": ([str(DEMO), "--backend-opt", "seed"], "is not KEY=VALUE"),
        "port-on-fake": ([str(DEMO), "--port", "/dev/ttyUSB0"], "--port"),
        "out-exists": ([str(DEMO), "--out", str(existing)], "already exists"),
        "out-not-mcap": ([str(DEMO), "--out", str(tmp_path / "x.txt")], ".mcap"),
        "bad-cameras": ([str(DEMO), "--cameras", "webcam"], "--cameras"),
        "bad-tracker": ([str(DEMO), "--tracker", "vicon"], "--tracker"),
        "true-arm-without-tracker": (
            [str(DEMO), "--tracker", "none", "--true-arm", str(DEMO)],
            "--true-arm",
        ),
        "negative-rate": ([str(DEMO), "--rate", "-5"], "rate"),
        "missing-arm": ([str(DEMO), "--arm", str(tmp_path / "arm.yaml")], "arm.yaml"),
        "missing-rig": ([str(DEMO), "--rig", str(tmp_path / "rig.yaml")], "rig.yaml"),
        "missing-serial-port": (
            [str(DEMO), "--backend", "itv0030", "--port", str(tmp_path / "ttyNOPE")],
            "--port: .*ttyNOPE",
        ),
    }


CASES = [
    "missing-protocol",
    "yaml-syntax",
    "unknown-key",
    "over-limit",
    "time-scale-zero",
    "fast-on-real-hw",
    "unknown-backend",
    "unknown-backend-opt",
    "bad-backend-opt",
    "not-key-value",
    "port-on-fake",
    "out-exists",
    "out-not-mcap",
    "bad-cameras",
    "bad-tracker",
    "true-arm-without-tracker",
    "negative-rate",
    "missing-arm",
    "missing-rig",
]


@pytest.mark.parametrize("case", CASES)
def test_invalid_input_exits_2_and_writes_no_log(tmp_path, monkeypatch, capsys, case):
    from armctl.cli.main import main

    args, pattern = _cases(tmp_path)[case]
    monkeypatch.chdir(tmp_path)
    before = {p.name for p in tmp_path.rglob("*")}
    out_args = [] if "--out" in args else ["--out", str(tmp_path / "should-not-exist.mcap")]
    with pytest.raises(SystemExit) as exc:
        main(["run", *args, *out_args, "--json"])
    assert exc.value.code == 2
    cap = capsys.readouterr()
    lines = [ln for ln in cap.err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("armctl: error:"), cap.err
    assert re.search(pattern, lines[0]), lines[0]
    assert "Traceback" not in cap.err
    obj = json.loads(cap.out.strip().splitlines()[-1])
    assert obj["ok"] is False and obj["exit_code"] == 2
    after = {p.name for p in tmp_path.rglob("*")}
    assert after == before, f"files written: {sorted(after - before)}"


def test_invalid_input_in_a_real_subprocess(tmp_path):
    out = tmp_path / "x.mcap"
    r = armctl("run", str(DEMO), "--out", str(out), "--backend-opt", "fault_stuck=9")
    assert r.returncode == 2
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "--backend-opt" in lines[0], r.stderr
    assert not out.exists() and not (tmp_path / "runs").exists()
