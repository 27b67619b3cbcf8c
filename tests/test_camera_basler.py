"""The basler backend against pylon's camera emulation (PYLON_CAMEMU=2, facts.md section 7).

The variable must be set before pypylon is imported (pylon reads it when its transport
layers load), so it is set here at import time; only this module imports pypylon.
"""

from __future__ import annotations

import os

os.environ["PYLON_CAMEMU"] = "2"

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from armctl.cameras.base import CameraError  # noqa: E402
from armctl.cameras.basler import list_devices  # noqa: E402
from armctl.cameras.config import load_camera_config  # noqa: E402
from armctl.cameras.registry import create_cameras  # noqa: E402
from armctl.runner.execute import execute_protocol  # noqa: E402
from tests._camera_helpers import check_frames_at_captures, write_protocol  # noqa: E402


def test_emulation_lists_two_cameras():
    devs = list_devices()
    assert [d.serial for d in devs] == ["0815-0000", "0815-0001"]
    assert all(d.backend == "basler" and d.model == "Emulation" for d in devs)


def test_software_trigger_grabs_configured_frames():
    cfg = load_camera_config(None, {"exposure_us": "2000"})
    cams = create_cameras("basler", cfg)
    assert [c.info.serial for c in cams] == ["0815-0000", "0815-0001"]
    cam = cams[0]
    cam.open()
    try:
        cam.start("software", 30)
        st = cam.settings()
        assert (st["width"], st["height"]) == (1600, 1200)
        assert st["exposure_us"] == pytest.approx(2000, rel=0.01)
        blocks = []
        for _ in range(3):
            t_fire = cam.trigger()
            fr = cam.grab(3.0)
            assert fr is not None
            assert fr.image.shape == (1200, 1600) and fr.image.dtype == np.uint8
            assert fr.t_receive_ns > t_fire
            # the emulation reports timestamp 0: the backend says "no device timestamps"
            assert fr.device_ticks is None
            blocks.append(fr.block_id)
        assert blocks == sorted(blocks) and len(set(blocks)) == 3
        assert cam.grab(0.2) is None  # no trigger: no frame
    finally:
        cam.close()


def test_free_run_rate():
    cfg = load_camera_config(None, {"width": "640", "height": "480"})
    cam = create_cameras("basler", cfg)[1]
    cam.open()
    try:
        cam.start("free_run", 20)
        frames = [cam.grab(3.0) for _ in range(6)]
        t = np.array([f.t_receive_ns for f in frames])
        assert 0.035 < np.median(np.diff(t)) / 1e9 < 0.07
        assert frames[0].image.shape == (480, 640)
    finally:
        cam.close()


def test_unknown_serial_and_bad_size_are_camera_errors():
    with pytest.raises(CameraError, match="no basler camera with serial 9999"):
        create_cameras("basler", load_camera_config(None, {"left.serial": "9999"}))
    cfg = load_camera_config(None, {"width": "8000"})
    cam = create_cameras("basler", cfg)[0]
    with pytest.raises(CameraError, match="width=8000 outside the device range"):
        cam.open()
    cam.close()
    three = load_camera_config(None, {})
    three.cameras.append(three.cameras[0].model_copy(update={"name": "third"}))
    with pytest.raises(CameraError, match="not enough basler cameras"):
        create_cameras("basler", three)


def test_triggered_capture_inside_a_run(tmp_path):
    proto = write_protocol(tmp_path, n_captures=3, hold_s=0.3, rate_hz=50)
    out = tmp_path / "run.mcap"
    r = execute_protocol(
        proto,
        cameras="basler",
        out=out,
        install_signals=False,
        tracker="none",
        camera_opts={"preview": "off"},
    )
    assert r.exit_code == 0, r.reason
    got = check_frames_at_captures(out, ("left", "right"), period_ns=20_000_000)
    assert got["captures"] == 3 and got["frames"] == {"left": 3, "right": 3}
    frames = [o for t, _, o in got["msgs"] if t == "/camera/right/frame"]
    assert {f["t_source"] for f in frames} == {"trigger"}
    assert {f["serial"] for f in frames} == {"0815-0001"}
    clock = [o for t, _, o in got["msgs"] if t == "/camera/right/clock"]
    assert clock and clock[-1]["source"] == "none" and "no timestamps" in clock[-1]["note"]


def test_camera_that_cannot_be_configured_fails_the_run_safely(tmp_path):
    proto = write_protocol(tmp_path, n_captures=1, hold_s=0.1, rate_hz=50)
    out = tmp_path / "run.mcap"
    r = execute_protocol(
        proto,
        cameras="basler",
        out=out,
        install_signals=False,
        tracker="none",
        camera_opts={"right.width": "9000"},
    )
    assert r.exit_code == 1 and "width=9000 outside the device range" in r.reason
    assert r.samples == 0  # nothing moved
    # both emulated cameras were released: they open again at once
    cams = create_cameras("basler", load_camera_config(None, {}))
    for c in cams:
        c.open()
        c.close()
