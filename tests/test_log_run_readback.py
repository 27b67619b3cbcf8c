"""A real `armctl run` log (fake rig, demo protocol sped up): every topic read back, every
JSON message valid against its stored schema and every binary one of its layout, the same
counts and the same decoded values through npm @mcap/core with Foxglove's CDR decoder, and
`armctl info` on it."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from _log_helpers import ROOT, run_js, validation_errors

from armctl.log.reader import open_log
from armctl.log.schemas import SCHEMAS

REQUIRED = {
    "/pressure/command": "armctl/msg/PressureCommand",  # binary (log format 2)
    "/pressure/measured": "armctl/msg/PressureMeasured",
    "/protocol/step": "armctl.ProtocolStep",
    "/prediction/state": "armctl/msg/ArmState",
    "/prediction/tip": "foxglove_msgs/msg/PoseInFrame",  # the well-known ROS 2 name
    "/prediction/backbone": "foxglove.SceneUpdate",
    "/tf": "foxglove.FrameTransforms",
    "/log": "foxglove.Log",
}


@pytest.fixture(scope="module")
def run_log(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("run") / "demo.mcap"
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "armctl",
            "run",
            str(ROOT / "protocols" / "demo.yaml"),
            "--out",
            str(out),
            "--time-scale",
            "0.2",
            "--json",
        ],
        capture_output=True,
        text=True,
        timeout=180,
        cwd=ROOT,
    )
    assert r.returncode == 0, r.stderr
    return out


def test_every_topic_reads_back_and_validates(run_log):
    log = open_log(run_log)
    assert log.complete and log.profile == "armctl"
    topics = log.topics()
    for topic, schema in REQUIRED.items():
        assert topics[topic].schema_name == schema, topic
        assert topics[topic].count > 0, topic
    stored = log.schemas()
    for name, schema in stored.items():
        if name in SCHEMAS:
            assert schema == SCHEMAS[name], name  # built-in schemas stored verbatim
    assert log.format == 2
    counts = dict.fromkeys(topics, 0)
    for topic, _, obj in log.iter_messages():
        lay = log.layout(topic)
        if lay is None:
            errs = validation_errors(stored[topics[topic].schema_name], obj)
            assert not errs, (topic, errs[:3])
        else:
            assert set(obj) == {f.name for f in lay.members}, topic  # nested: pose.position
        counts[topic] += 1
    assert counts == {t: i.count for t, i in topics.items()}
    # the backbone is one entity with one line strip Foxglove can draw
    _, scene = log.messages("/prediction/backbone")[0]
    (entity,) = scene["entities"]
    assert entity["lines"][0]["type"] == 0 and len(entity["lines"][0]["points"]) >= 3
    n_seg = len(log.messages("/tf")[0][1]["transforms"])
    assert n_seg >= 2
    # sequence numbers per channel are gap-free
    seqs: dict[str, list[int]] = {}
    for m in log.iter_raw():
        seqs.setdefault(m.topic, []).append(m.sequence)
    for topic, s in seqs.items():
        assert sorted(s) == list(range(1, len(s) + 1)), topic


def test_run_metadata_and_attachments(run_log):
    log = open_log(run_log)
    meta = log.metadata()
    run = meta["run"]
    for key in ("armctl_version", "backend", "host", "start_utc", "protocol"):
        assert run.get(key), key
    assert meta["run_status"]["exit_code"] == "0"
    names = [a.name for a in log.attachments()]
    assert any(n.startswith("protocol/") for n in names)
    assert any(n.startswith("arm/") for n in names)
    proto = next(a for a in log.attachments() if a.name.startswith("protocol/"))
    assert proto.data == (ROOT / "protocols" / "demo.yaml").read_bytes()


def test_js_reader_and_info_agree(run_log):
    log = open_log(run_log)
    ours = {t: i.count for t, i in log.topics().items()}
    js = run_js("read.mjs", str(run_log))
    assert {t: v["count"] for t, v in js["topics"].items()} == ours
    assert all(v["sequence_errors"] == 0 and v["decode_errors"] == 0 for v in js["topics"].values())
    assert js["metadata"] == log.metadata()
    for topic in ("/pressure/command", "/pressure/measured"):  # Foxglove's CDR decoder agrees
        (_, _, ours_first), *_ = log.iter_messages([topic])
        theirs = js["topics"][topic]["first"]
        assert set(theirs) == set(ours_first), topic
        for k, v in ours_first.items():
            got = theirs[k]
            if isinstance(v, list):
                exact = pytest.approx(v, rel=0, abs=0, nan_ok=True)
                assert [float(x) for x in got] == exact, (topic, k)
            elif isinstance(v, bool):
                assert got is v, (topic, k)
            else:
                assert int(got) == v, (topic, k)
    r = subprocess.run(
        [sys.executable, "-m", "armctl", "info", str(run_log), "--json"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 0, r.stderr
    info = json.loads(r.stdout)
    assert info["exit_code"] == 0 and info["protocol"] == log.metadata()["run"]["protocol"]
    assert {t["topic"]: t["count"] for t in info["topics"]} == ours
    rates = {t["topic"]: t["rate_hz"] for t in info["topics"]}
    run_rate = float(log.metadata()["run"]["rate_hz"])
    assert rates["/pressure/command"] == pytest.approx(run_rate, rel=0.05)
