"""The fake camera backend on its own: frames, simulated clock, fault injection."""

from __future__ import annotations

import time

import numpy as np
import pytest

from armctl.cameras.base import CameraLost
from armctl.cameras.clock import ClockFit
from armctl.cameras.config import load_camera_config
from armctl.cameras.fake import FakeCamera, list_devices, synth_image
from armctl.cameras.registry import create_cameras


def _cam(**opts) -> FakeCamera:
    cfg = load_camera_config(None, {"width": "320", "height": "240", **opts})
    return create_cameras("fake", cfg)[0]


def test_listing_and_determinism():
    assert [d.serial for d in list_devices()] == ["FAKE-0000", "FAKE-0001"]
    a, b = synth_image(1, 5, 64, 48, "Mono8"), synth_image(1, 5, 64, 48, "Mono8")
    assert a.shape == (48, 64) and a.dtype == np.uint8
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, synth_image(1, 6, 64, 48, "Mono8"))
    assert synth_image(0, 0, 64, 48, "Mono12").max() < 4096
    assert synth_image(0, 0, 64, 48, "RGB8").shape == (48, 64, 3)


def test_triggered_frames_carry_device_time_that_maps_back():
    cam = _cam()
    cam.open()
    cam.start("software", 30)
    fit = ClockFit(cam.tick_hz)
    for _ in range(3):
        fit.update(*cam.latch())
        time.sleep(0.03)
    errs = []
    for i in range(4):
        t_fire = cam.trigger()
        fr = cam.grab(1.0)
        assert fr is not None and fr.block_id == i
        assert fr.image.shape == (240, 320)
        assert fr.t_receive_ns - t_fire >= 2_000_000  # the configured 2 ms latency
        # device clock runs from 1000 s with 50 ppm drift: far from host monotonic...
        assert abs(fr.device_ticks - fr.t_receive_ns) > 10**11
        # ...but the latched fit maps it back onto the trigger time
        errs.append(abs(fit.to_host_ns(fr.device_ticks) - t_fire))
        fit.update(*cam.latch())
    assert max(errs) < 200_000
    assert cam.grab(0.05) is None  # nothing triggered: timeout, no frame
    cam.close()


def test_free_run_rate():
    cam = _cam()
    cam.open()
    cam.start("free_run", 50)
    frames = [cam.grab(1.0) for _ in range(6)]
    ticks = np.array([f.device_ticks for f in frames], dtype=np.int64)
    dt = np.diff(ticks) / cam.tick_hz
    np.testing.assert_allclose(dt, 0.02, rtol=1e-3)
    assert [f.block_id for f in frames] == list(range(6))


def test_fail_after_frames_and_seconds():
    cam = _cam(fail_after_frames="2")
    cam.open()
    cam.start("free_run", 100)
    assert cam.grab(1.0) is not None and cam.grab(1.0) is not None
    with pytest.raises(CameraLost, match="disconnected"):
        cam.grab(1.0)
    cam2 = _cam(fail_after_s="0.05")
    cam2.open()
    cam2.start("software", 30)
    cam2.trigger()
    assert cam2.grab(1.0) is not None
    time.sleep(0.06)
    with pytest.raises(CameraLost):
        cam2.trigger()


def test_drop_every_leaves_block_id_gaps():
    cam = _cam(drop_every="3")
    cam.open()
    cam.start("free_run", 200)
    ids = [cam.grab(1.0).block_id for _ in range(4)]
    assert ids == [0, 1, 3, 4]


def test_scene_markers_are_drawn_where_projected():
    from armctl.cameras.fake import project

    cam = _cam()
    pts = np.array([[0.0, 0.0, 0.0], [10.0, -20.0, 150.0]])
    cam.scene = lambda: pts
    cam.open()
    cam.start("software", 30)
    cam.trigger()
    img = cam.grab(1.0).image
    uv = project(pts, 0, 2, 320, 240)
    for u, v in np.rint(uv).astype(int):  # round dark blobs on a background above 100
        assert img[v, u] < 70 and img[v - 1 : v + 2, u - 1 : u + 2].mean() < 80
    # the other camera sees the same points shifted by the stereo baseline (disparity)
    uv1 = project(pts, 1, 2, 320, 240)
    assert np.all(uv1[:, 0] < uv[:, 0]) and np.allclose(uv1[:, 1], uv[:, 1], atol=1.0)
    # and without a scene those pixels hold the gradient (not 0)
    cam.scene = None
    cam.trigger()
    plain = cam.grab(1.0).image
    assert all(plain[v, u] > 100 for u, v in np.rint(uv).astype(int))


def test_background_never_wraps_into_a_dark_wedge():
    # issue 10 item 13: the gradient's per-frame shift overflowed uint8 into a black wedge
    for index in range(0, 200, 7):
        img = synth_image(0, index, 160, 120, "Mono8")
        assert img.min() > 90, index
