"""`armctl run` end to end in real subprocesses: every shipped protocol sped up, read back and
checked topic by topic; dry runs; the default output path; interlock and link faults."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from _log_helpers import HALF_STEP
from _run_helpers import (
    PROTOCOLS,
    ROOT,
    armctl,
    assert_safe_end,
    commands,
    speed_args,
    validate_all,
)

from armctl.log import topics as lt

SHIPPED = sorted(PROTOCOLS.glob("*.yaml"))


def test_the_shipped_protocols_are_there():
    names = {p.name for p in SHIPPED}
    assert {"demo.yaml", "identification.yaml", "s-motion.yaml", "workspace-sweep.yaml"} <= names


def _compile(protocol: Path, args: list[str]):
    from armctl.protocol import compile_protocol, load_protocol

    ts = float(args[args.index("--time-scale") + 1])
    rate = float(args[args.index("--rate") + 1]) if "--rate" in args else None
    return compile_protocol(load_protocol(protocol), time_scale=ts, rate_hz=rate)


@pytest.mark.parametrize("protocol", SHIPPED, ids=lambda p: p.name)
def test_shipped_protocol_runs_end_to_end(tmp_path, protocol):
    out = tmp_path / "run.mcap"
    args = speed_args(protocol)
    r = armctl("run", str(protocol), "--out", str(out), "--json", *args)
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    assert res["ok"] is True and res["exit_code"] == 0 and res["reason"] == "done"
    assert res["out"] == str(out) and res["vented"] is True
    assert set(res["lateness_ns"]) == {"p50", "p99", "max"}

    # the demo (the README's run): every message; the long protocols: a stride of the big topics
    n_messages = validate_all(out, None if protocol.name == "demo.yaml" else 100)
    log, topics = assert_safe_end(out, 0)
    assert n_messages == sum(len(v) for v in topics.values())
    compiled = _compile(protocol, args)
    sch, arm = compiled.schedule, compiled.arm
    assert res["max_samples"] == sch.max_samples
    assert res["samples"] + res["missed"] <= sch.max_samples

    # every command is the schedule's command at its position (segment start from /protocol/step)
    steps = sorted((o for _, o in topics["/protocol/step"]), key=lambda o: o["sample"])
    assert [s["tags"]["segment_index"] for s in steps] == list(range(len(sch.segments)))
    starts = np.array([s["sample"] for s in steps])
    cmds = [c for c in commands(topics) if c["step_index"] >= 0]
    assert len(cmds) == res["samples"]
    by_sample = {}
    for c in cmds:
        i = int(np.searchsorted(starts, c["sample"], side="right")) - 1
        seg = sch.segments[i]
        assert c["step_index"] == seg.step_index
        np.testing.assert_allclose(c["kpa"], seg.command(c["sample"] - starts[i]), atol=1e-9)
        by_sample[c["sample"]] = np.array(c["kpa"])
    assert len(topics["/pressure/measured"]) == res["samples"]
    caps = topics.get("/protocol/capture", [])
    assert len(caps) == sum(s.capture for s in sch.segments) == res["captures"]

    # predictions match the arm's forward kinematics from the logged pressures
    meas = {o["sample"]: np.array(o["kpa"], float) for _, o in topics["/pressure/measured"]}
    lo, hi = arm.pressure_range_kpa()
    states = [o for _, o in topics["/prediction/state"]]
    # the measured state every predicted sample, the commanded one on the visual samples
    meas_k = [o["sample"] for o in states if o["source"] == lt.SOURCE["measured"]]
    cmd_k = [o["sample"] for o in states if o["source"] == lt.SOURCE["commanded"]]
    assert meas_k == sorted(set(meas_k)) and set(cmd_k) <= set(meas_k)
    assert 0 < len(cmd_k) < len(meas_k)
    for st in states[:: max(1, len(states) // 60)]:
        k = st["sample"]
        commanded = st["source"] == lt.SOURCE["commanded"]  # uint8 in log format 2
        p = by_sample[k] if commanded else np.clip(meas[k], lo, hi)
        want = arm.forward_pressures(p).tip_mm
        np.testing.assert_allclose(st["tip_mm"], want, rtol=0, atol=HALF_STEP["mm"])
    assert len(topics["/prediction/tip"]) == len(topics["/prediction/commanded/tip"]) == len(cmd_k)
    assert topics["/prediction/backbone"] and topics["/tf"]
    line = topics["/prediction/backbone"][0][1]["entities"][0]["lines"][0]
    assert line["type"] == 0 and len(line["points"]) > 2 * 3

    meta = log.metadata()
    assert meta["run"]["protocol"] == sch.name and meta["run"]["backend"] == "fake"
    assert float(meta["run"]["time_scale"]) == float(args[1])
    assert meta["run_status"]["samples"] == str(res["samples"])
    att = {a.name: a for a in log.attachments()}
    assert att[f"protocol/{protocol.name}"].data == protocol.read_bytes()
    assert any(n.startswith("arm/") for n in att) and any(n.startswith("rig/") for n in att)


def test_dry_run_touches_nothing(tmp_path):
    r = armctl("run", str(PROTOCOLS / "identification.yaml"), "--dry-run", "--json", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert s["protocol"] == "identification" and s["n_samples"] > 50_000
    assert s["n_captures"] == 200 and s["total_duration_s"] > 500
    assert not (tmp_path / "runs").exists()
    human = armctl("run", str(PROTOCOLS / "demo.yaml"), "--dry-run", cwd=tmp_path)
    assert human.returncode == 0 and "pressure envelope" in human.stdout
    assert "bend segment 1" in human.stdout
    assert list(tmp_path.iterdir()) == []


def test_default_out_is_timestamped_under_runs(tmp_path):
    r = armctl("run", str(PROTOCOLS / "demo.yaml"), "--time-scale", "0.05", "--quiet", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    files = list((tmp_path / "runs").glob("*.mcap"))
    assert len(files) == 1 and files[0].name.endswith("-demo.mcap")
    assert files[0].name[:8].isdigit() and "T" in files[0].name
    assert str(files[0].name) in r.stdout  # the human summary names the log
    assert_safe_end(files[0], 0)


def test_interlock_from_the_fake_rig_exits_1_vented(tmp_path):
    out = tmp_path / "x.mcap"
    r = armctl(
        "run",
        str(PROTOCOLS / "demo.yaml"),
        "--out",
        str(out),
        "--time-scale",
        "0.5",
        "--backend-opt",
        "fault_overpressure=s1c2@0.4",
        "--json",
    )
    assert r.returncode == 1, r.stderr
    res = json.loads(r.stdout)
    assert res["reason"].startswith("interlock: s1c2 measured") and res["vented"]
    _, topics = assert_safe_end(out, 1)
    levels = [o["level"] for _, o in topics["/log"]]
    assert 4 in levels  # foxglove.Log ERROR for the end of the run


def test_backend_fault_exits_1_in_safe_state(tmp_path):
    out = tmp_path / "x.mcap"
    r = armctl(
        "run",
        str(PROTOCOLS / "demo.yaml"),
        "--out",
        str(out),
        "--time-scale",
        "0.2",
        "--backend-opt",
        "fail_after=40",
    )
    assert r.returncode == 1
    assert "backend fault" in r.stderr and "simulated link failure" in r.stderr
    log, _ = assert_safe_end(out, 1)
    assert log.metadata()["run_status"]["samples"] == "40"


def test_progress_library_entry_point(tmp_path):
    """execute_protocol is the CLI's engine and importable as is."""
    from armctl.runner import execute_protocol

    seen = []
    res = execute_protocol(
        ROOT / "protocols" / "demo.yaml",
        out=tmp_path / "lib.mcap",
        time_scale=0.1,
        progress=seen.append,
        tracker="none",
    )
    assert res.exit_code == 0 and res.log_path == str(tmp_path / "lib.mcap")
    assert seen and seen[-1].position <= seen[-1].total and seen[-1].step_label
    assert all(a.position <= b.position for a, b in zip(seen, seen[1:], strict=False))
    assert_safe_end(tmp_path / "lib.mcap", 0)
