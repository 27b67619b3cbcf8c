"""The camera observer inside real runs (in-process runner, fake rig, real MCAP log)."""

from __future__ import annotations

import base64
import io
import json

import jsonschema
import numpy as np
from mcap.reader import make_reader
from PIL import Image

from armctl.runner.execute import execute_protocol
from tests._camera_helpers import check_frames_at_captures, read_mcap, write_protocol

CAL = """\
cameras:
  - name: left
    calibration:
      K: [1200, 0, 800, 0, 1200, 600, 0, 0, 1]
      D: [0.1, -0.05, 0, 0, 0]
  - name: right
defaults: {{width: {w}, height: {h}}}
preview: {{factor: 4, rate_hz: 50}}
"""


def _run(tmp_path, cameras="fake", opts=None, config=None, **kw):
    proto = write_protocol(tmp_path, **kw)
    out = tmp_path / "run.mcap"
    r = execute_protocol(
        proto,
        cameras=cameras,
        camera_config=config,
        camera_opts=opts or {},
        out=out,
        install_signals=False,
        tracker="none",
    )
    return r, out


def test_triggered_frames_at_every_capture(tmp_path):
    cfg = tmp_path / "cams.yaml"
    cfg.write_text(CAL.format(w=400, h=300))
    r, out = _run(tmp_path, config=cfg, n_captures=3)
    assert r.exit_code == 0, r.reason
    got = check_frames_at_captures(out, ("left", "right"), period_ns=10_000_000)
    assert got["captures"] == 3 and got["frames"] == {"left": 3, "right": 3}
    msgs, meta = got["msgs"], got["meta"]
    # every camera message validates against the schema stored in the log
    with open(out, "rb") as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages():
            if channel.topic.startswith("/camera/") and channel.message_encoding == "json":
                jsonschema.validate(json.loads(message.data), json.loads(schema.data))
    frames = [o for t, _, o in msgs if t == "/camera/left/frame"]
    for f in frames:
        assert f["t_source"] == "device" and f["serial"] == "FAKE-0000"
        # fake exposure starts at the trigger: the mapped device time must agree
        assert abs(f["t_device_mono_ns"] - f["t_trigger_mono_ns"]) < 500_000
        assert f["t_receive_mono_ns"] > f["t_device_mono_ns"]
        assert (f["width"], f["height"], f["pixel_format"]) == (400, 300, "Mono8")
    pairs = [o for t, _, o in msgs if t == "/camera/trigger"]
    assert [p["label"] for p in pairs] == ["pose 0", "pose 1", "pose 2"]
    assert all(p["complete"] and {f["status"] for f in p["frames"]} == {"ok"} for p in pairs)
    clocks = [o for t, _, o in msgs if t == "/camera/right/clock"]
    assert clocks[-1]["source"] == "latch" and abs(clocks[-1]["drift_ppm"] - 50) < 20
    cal = [o for t, _, o in msgs if t == "/camera/left/calibration"]
    assert len(cal) == 1 and cal[0]["K"][2] == 800 and cal[0]["P"][:3] == [1200, 0, 800]
    assert not [o for t, _, o in msgs if t == "/camera/right/calibration"]
    prev = [o for t, _, o in msgs if t == "/camera/left/preview"]
    assert prev and prev[0]["format"] == "png"
    assert Image.open(io.BytesIO(base64.b64decode(prev[0]["data"]))).size == (100, 75)
    # the fake frames show the simulated arm: its base marker is a dark blob where the
    # fake stereo pair projects the base frame's origin
    from armctl.cameras.fake import project

    u2, v2 = np.rint(project(np.zeros((1, 3)), 1, 2, 400, 300)[0]).astype(int)
    right = [o for t, _, o in msgs if t == "/camera/right/frame"][0]
    assert np.asarray(Image.open(out.parent / right["file"]))[v2, u2] < 70
    status = meta["camera_status"]
    assert status["camera_left_missed"] == "0" and status["camera_pairs_complete"] == "3"
    assert json.loads(meta["cameras"]["cameras"])["left"]["clock_source"] == "latch"


def test_free_run_pairs_nearest_frame(tmp_path):
    opts = {
        "trigger": "free_run",
        "fps": "40",
        "width": "160",
        "height": "120",
        "image_format": "png",
    }
    r, out = _run(tmp_path, opts=opts, n_captures=2, hold_s=0.25)
    assert r.exit_code == 0, r.reason
    msgs, _ = read_mcap(out)
    left = [o for t, _, o in msgs if t == "/camera/left/frame"]
    assert len(left) >= 20  # ~1.2 s at 40 fps
    ts = np.array([f["t_frame_mono_ns"] for f in left])
    assert 0.02 < np.median(np.diff(ts)) / 1e9 < 0.03
    assert all(f["trigger_id"] is None for f in left)
    pairs = [o for t, _, o in msgs if t == "/camera/trigger"]
    assert len(pairs) == 2
    for p in pairs:
        for f in p["frames"]:
            assert f["frame_index"] is not None
            assert abs(f["dt_ns"]) <= 0.5e9 / 40 + 3_000_000  # nearest: within half a period


def test_camera_loss_ends_run_through_safe_state(tmp_path):
    opts = {"right.fail_after_frames": "1", "width": "160", "height": "120"}
    r, out = _run(tmp_path, opts=opts, n_captures=3)
    assert r.exit_code == 1
    assert "camera right" in r.reason and "disconnected" in r.reason
    msgs, meta = read_mcap(out)
    last = [o for t, _, o in msgs if t == "/pressure/command"][-1]
    assert last["kpa"] == [0.0] * 6
    assert meta["run_status"]["exit_code"] == "1"
    logs = [o["message"] for t, _, o in msgs if t == "/log"]
    assert any("camera fault" in m for m in logs)
    # the run stopped after the 2nd capture: fewer samples than the schedule
    assert r.samples < r.max_samples


def test_disk_pressure_drops_previews_then_files_never_samples(tmp_path):
    opts = {
        "trigger": "free_run",
        "fps": "250",
        "image_format": "png",
        "png_level": "9",
        "queue_frames": "2",
        "writer_threads": "1",
        "preview.rate_hz": "100",
        "preview.factor": "2",
    }
    r, out = _run(tmp_path, opts=opts, n_captures=1, hold_s=0.3)
    assert r.exit_code == 0, r.reason
    msgs, meta = read_mcap(out)
    st = meta["camera_status"]
    assert int(st["camera_files_dropped"]) > 0 and int(st["camera_previews_dropped"]) > 0
    dropped = [o for t, _, o in msgs if t == "/camera/left/frame" and o["dropped"]]
    assert dropped and all(o["file"] is None and o["sha256"] is None for o in dropped)
    warnings = [o["message"] for t, _, o in msgs if t == "/log" and o["level"] == 3]
    assert any("disk cannot keep up" in m for m in warnings)
    # every sample of the schedule was commanded and measured
    n_cmd = sum(1 for t, _, _ in msgs if t == "/pressure/command")
    n_meas = sum(1 for t, _, _ in msgs if t == "/pressure/measured")
    assert n_meas == r.samples and n_cmd >= r.samples
    written = [o for t, _, o in msgs if t == "/camera/left/frame" and not o["dropped"]]
    assert written and all((out.parent / o["file"]).is_file() for o in written)


def test_camera_lost_between_captures_is_noticed(tmp_path):
    # the left camera vanishes 0.3 s after start, while no frame is due: the run must still
    # stop (within about 0.25 s), not carry on until the next capture step
    opts = {"left.fail_after_s": "0.3", "width": "160", "height": "120"}
    r, out = _run(tmp_path, opts=opts, n_captures=1, hold_s=1.5)
    assert r.exit_code == 1 and "camera left" in r.reason
    assert r.duration_s < 1.2
    msgs, _ = read_mcap(out)
    assert [o for t, _, o in msgs if t == "/pressure/command"][-1]["kpa"] == [0.0] * 6


def test_clock_sources_without_latch_and_without_timestamps(tmp_path):
    # no latch: the fit uses frame timestamps vs receive time (lower envelope)
    opts = {"width": "160", "height": "120", "latch": "false", "latency_ms": "3"}
    r, out = _run(tmp_path, opts=opts, n_captures=3, hold_s=0.2)
    assert r.exit_code == 0, r.reason
    msgs, meta = read_mcap(out)
    frames = [o for t, _, o in msgs if t == "/camera/left/frame"]
    assert {f["t_source"] for f in frames} == {"device"}
    for f in frames:  # between the trigger (true exposure) and the receive time
        assert f["t_trigger_mono_ns"] - 500_000 <= f["t_device_mono_ns"] <= f["t_receive_mono_ns"]
    clocks = [o for t, _, o in msgs if t == "/camera/left/clock"]
    assert clocks[-1]["source"] == "frame" and clocks[-1]["n"] == 3
    # no timestamps at all: frame time is the trigger time, and the log says so
    sub = tmp_path / "b"
    sub.mkdir()
    r, out = _run(
        sub, opts={"width": "160", "height": "120", "timestamps": "false"}, n_captures=2, hold_s=0.2
    )
    assert r.exit_code == 0, r.reason
    msgs, _ = read_mcap(out)
    frames = [o for t, _, o in msgs if t == "/camera/right/frame"]
    assert [f["t_source"] for f in frames] == ["trigger", "trigger"]
    assert all(f["device_ticks"] is None and f["t_device_mono_ns"] is None for f in frames)
    assert all(f["t_frame_mono_ns"] == f["t_trigger_mono_ns"] for f in frames)
    assert [o for t, _, o in msgs if t == "/camera/right/clock"][-1]["source"] == "none"
    assert any("no device timestamps" in o["message"] for t, _, o in msgs if t == "/log")
