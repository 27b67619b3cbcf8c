"""Frames of a capture step just before the end of a run are waited for (bounded)."""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path

from armctl.cameras import make_observer
from armctl.cameras.frame_messages import read_frames
from armctl.log.reader import open_log
from armctl.runner.observers import RunClock, RunContext
from tests._camera_helpers import check_frames_at_captures, run_armctl, sha256_file

# the last step is a capture: the run ends one sample (10 ms, 5 ms at --time-scale 0.5)
# after it, well before the frame (30 ms latency) reaches the host
PROTOCOL = """\
name: capture-at-the-end
description: the last step is a capture, no hold after it
rate_hz: 100
limits:
  max_pressure_kpa: 100
  max_slew_kpa_s: 400
steps:
  - kind: ramp
    target_kpa: {s1c1: 20}
    duration_s: 0.2
  - kind: capture
    label: first
  - kind: hold
    duration_s: 0.1
  - kind: capture
    label: last
"""


def test_last_capture_frames_are_in_the_log(tmp_path):
    proto = tmp_path / "end.yaml"
    proto.write_text(PROTOCOL, encoding="utf-8")
    out = tmp_path / "run.mcap"
    p = run_armctl(
        [
            "run",
            str(proto),
            "--cameras",
            "fake",
            "--camera-opt",
            "latency_ms=30",
            "--camera-opt",
            "width=320",
            "--camera-opt",
            "height=240",
            "--time-scale",
            "0.5",
            "--tracker",
            "none",
            "--out",
            str(out),
            "--json",
        ]
    )
    assert p.returncode == 0, p.stderr
    res = json.loads([ln for ln in p.stdout.splitlines() if ln.strip()][-1])
    assert res["captures"] == 2
    got = check_frames_at_captures(out, ("left", "right"), period_ns=int(1e9 / res["rate_hz"]))
    assert got["frames"] == {"left": 2, "right": 2}
    log = open_log(out)
    assert not log.truncated
    pairs = [o for _, o in log.messages("/camera/trigger")]
    frames = {c: read_frames(log, c) for c in ("left", "right")}
    status = log.metadata()["camera_status"]
    assert [q["label"] for q in pairs] == ["first", "last"]
    last = pairs[-1]
    assert last["complete"], last
    assert {f["camera"]: f["status"] for f in last["frames"]} == {"left": "ok", "right": "ok"}
    for c in ("left", "right"):
        assert status[f"camera_{c}_missed"] == "0"
        f = [x for x in frames[c] if x.label == "last"]
        assert len(f) == 1 and f[0].file and not f[0].dropped
        assert sha256_file(out.parent / f[0].file) == f[0].sha256
    assert status["camera_pairs_complete"] == "2"


class _Log:
    def __init__(self, path: Path) -> None:
        self.path = path
        self.msgs: list[tuple[str, dict]] = []
        self.meta: dict[str, dict] = {}
        self._lock = threading.Lock()

    def register(self, *a, **k) -> None:
        pass

    def register_layout(self, *a, **k) -> None:
        pass

    def write_encoded(self, topic, data, t) -> None:
        with self._lock:
            self.msgs.append((topic, data))

    def write(self, topic, msg, t) -> None:
        with self._lock:
            self.msgs.append((topic, msg))

    def metadata(self, name, data) -> None:
        self.meta[name] = data


def _observer(tmp_path, opts):
    obs = make_observer("fake", None, {"width": "64", "height": "48", **opts})
    log = _Log(tmp_path / "x.mcap")
    now = time.monotonic_ns()
    ctx = RunContext(
        log=log,
        run_dir=tmp_path / "x",
        clock=RunClock(now, time.time_ns()),
        rate_hz=100.0,
        arm=None,
        schedule=None,
    )
    obs.start(ctx)
    return obs, log


def test_stop_waits_for_an_in_flight_frame(tmp_path):
    obs, log = _observer(tmp_path, {"latency_ms": "100", "stop_grace_s": "0.5"})
    obs.on_capture(time.monotonic_ns(), 0, "end", {})
    t0 = time.monotonic()
    obs.stop()
    dt = time.monotonic() - t0
    assert 0.05 < dt < 1.0, dt
    st = obs.status()
    assert st["camera_left_frames"] == st["camera_right_frames"] == 1
    assert st["camera_left_missed"] == st["camera_right_missed"] == 0
    assert st["camera_pairs_complete"] == 1 and st["camera_files"] == 2


def test_stop_is_bounded_when_a_frame_never_arrives(tmp_path):
    # drop_every=2: the 2nd frame of each camera is lost; trigger_timeout_s alone would
    # keep stop() waiting 5 s, the grace period bounds it
    opts = {"drop_every": "2", "trigger_timeout_s": "5", "stop_grace_s": "0.3"}
    obs, log = _observer(tmp_path, opts)
    obs.on_capture(time.monotonic_ns(), 0, "ok", {})
    time.sleep(0.1)
    obs.on_capture(time.monotonic_ns(), 1, "lost", {})
    t0 = time.monotonic()
    obs.stop()
    dt = time.monotonic() - t0
    assert 0.25 < dt < 0.3 + 0.5, dt
    st = obs.status()
    assert st["camera_left_frames"] == st["camera_right_frames"] == 1
    assert st["camera_left_missed"] == st["camera_right_missed"] == 1
    assert st["camera_pairs"] == 2 and st["camera_pairs_complete"] == 1
    pairs = [m for t, m in log.msgs if t == "/camera/trigger"]
    lost = [q for q in pairs if q["label"] == "lost"]
    assert len(lost) == 1 and {f["status"] for f in lost[0]["frames"]} == {"missed"}


def test_stop_does_not_wait_without_outstanding_triggers(tmp_path):
    obs, _ = _observer(tmp_path, {"stop_grace_s": "5"})
    t0 = time.monotonic()
    obs.stop()
    assert time.monotonic() - t0 < 1.0
