"""A deterministic synthetic camera with its own simulated clock (no hardware needed).

Frames are a diagonal gradient that shifts with the frame index plus bright square markers
whose positions follow from the frame index and seed, so a frame's content is a pure function
of (seed, frame index, size, pixel format); inside a run they also show the simulated arm's
markers (base, segment ends, tip at the latest measured pressures) as dark squares, seen by a
pinhole stereo pair (:func:`project`). The device clock runs from ``clock_offset_s`` at a
rate off by ``drift_ppm`` and reports exposure start, so the host mapping is exercised; the
frame reaches the host ``latency_ms`` later. Fault injection: ``fail_after_frames`` /
``fail_after_s`` make the camera disappear, ``drop_every`` loses frames silently;
``latch=false`` / ``timestamps=false`` take away the clock latch / the frame timestamps (as
some real cameras and pylon's emulation do).
"""

from __future__ import annotations

import functools
import queue
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from armctl.cameras.base import CameraLost, DeviceInfo, Frame
from armctl.cameras.config import ResolvedCamera

N_LISTED = 2


def list_devices() -> list[DeviceInfo]:
    return [
        DeviceInfo(serial=f"FAKE-{i:04d}", model="Fake 1600x1200", vendor="armctl", backend="fake")
        for i in range(N_LISTED)
    ]


@functools.lru_cache(maxsize=4)
def _gradient(width: int, height: int) -> np.ndarray:
    yy = np.arange(height, dtype=np.int32)[:, None]
    xx = np.arange(width, dtype=np.int32)[None, :]
    base = (xx * 255 // max(width - 1, 1) + yy * 255 // max(height - 1, 1)) // 2
    out = base.astype(np.uint8)
    out.flags.writeable = False
    return out


#: the fake stereo rig: cameras BASELINE_MM apart on x, DISTANCE_MM in front of the arm (on -y,
#: looking along +y), at height AIM_Z_MM; focal length FOCAL_PX at 1600 px width
BASELINE_MM = 48.0
DISTANCE_MM = 600.0
AIM_Z_MM = 100.0
FOCAL_PX = 1200.0


def project(
    points_mm: np.ndarray,
    cam_index: int,
    n_cams: int,
    width: int,
    height: int,
    K: list[float] | None = None,
) -> np.ndarray:
    """Pixel positions (n, 2) of arm-base-frame points (n, 3, mm) in fake camera ``cam_index``:
    a pinhole (``K`` if a calibration is configured) at x = (i - (n-1)/2) * BASELINE_MM,
    y = -DISTANCE_MM, z = AIM_Z_MM, looking along +y with image up = +z."""
    pts = np.asarray(points_mm, dtype=float).reshape(-1, 3)
    cx_mm = (cam_index - (n_cams - 1) / 2) * BASELINE_MM
    if K is not None:
        fx, fy, cx, cy = K[0], K[4], K[2], K[5]
    else:
        fx = fy = FOCAL_PX * width / 1600
        cx, cy = width / 2, height / 2
    depth = pts[:, 1] + DISTANCE_MM
    u = cx + fx * (pts[:, 0] - cx_mm) / depth
    v = cy - fy * (pts[:, 2] - AIM_Z_MM) / depth
    return np.stack([u, v], axis=1)


def synth_image(
    seed: int,
    index: int,
    width: int,
    height: int,
    pixel_format: str,
    markers_px: np.ndarray | None = None,
) -> np.ndarray:
    """The fake camera's frame ``index`` (deterministic): gradient, bright seed squares and,
    if given, dark squares at ``markers_px`` (the simulated arm's markers)."""
    img = _gradient(width, height) + np.uint8((3 * index + 17 * seed) % 256)  # wraps mod 256
    rng = np.random.default_rng([seed, 7])
    n_markers = 5
    centers = rng.uniform(0.15, 0.85, size=(n_markers, 2))
    r = max(2, min(width, height) // 60)
    for k in range(n_markers):
        ang = 0.05 * index + k
        cx = int((centers[k, 0] + 0.05 * np.cos(ang)) * width)
        cy = int((centers[k, 1] + 0.05 * np.sin(ang)) * height)
        img[max(cy - r, 0) : cy + r, max(cx - r, 0) : cx + r] = 255
    if markers_px is not None:
        for u, v in np.asarray(markers_px).reshape(-1, 2):
            if np.isfinite(u) and np.isfinite(v) and 0 <= u < width and 0 <= v < height:
                cu, cv = int(u), int(v)
                img[max(cv - r, 0) : cv + r + 1, max(cu - r, 0) : cu + r + 1] = 0
    if pixel_format in ("Mono10", "Mono12", "Mono16"):
        bits = {"Mono10": 10, "Mono12": 12, "Mono16": 16}[pixel_format]
        return (img.astype(np.uint16) << (bits - 8)) | (img.astype(np.uint16) >> (16 - bits))
    if pixel_format in ("RGB8", "BGR8"):
        return np.stack([img, 255 - img, img // 2], axis=-1)
    return img


class FakeCamera:
    def __init__(self, cfg: ResolvedCamera, index: int = 0, n_cams: int = 2) -> None:
        self.cfg = cfg
        self.index = index
        self.n_cams = n_cams
        #: set by the observer: () -> marker positions (n, 3) mm in the arm base frame, or None
        self.scene: Callable[[], np.ndarray | None] | None = None
        self.opt = cfg.fake
        serial = cfg.serial or f"FAKE-{index:04d}"
        self.info = DeviceInfo(
            serial=serial, model="Fake 1600x1200", vendor="armctl", backend="fake"
        )
        self.tick_hz: float | None = self.opt.tick_hz
        self._host0 = time.monotonic_ns()
        self._pending: queue.Queue[tuple[int, int]] = queue.Queue()
        self._mode = "software"
        self._fps = 30.0
        self._produced = 0  # frames exposed (incl. dropped ones): the BlockID counter
        self._delivered = 0
        self._t_start = 0
        self._next_free_run = 0
        self._opened = False
        self._lock = threading.Lock()

    # --- simulated device clock ---
    def _ticks(self, host_ns: int) -> int:
        rate = self.opt.tick_hz * (1.0 + self.opt.drift_ppm * 1e-6)
        return round(
            self.opt.clock_offset_s * self.opt.tick_hz + (host_ns - self._host0) * rate / 1e9
        )

    def _check_alive(self) -> None:
        o = self.opt
        if o.fail_after_frames is not None and self._delivered >= o.fail_after_frames:
            raise CameraLost(f"camera {self.cfg.name} ({self.info.serial}) disconnected")
        if (
            o.fail_after_s is not None
            and self._t_start
            and time.monotonic_ns() - self._t_start >= o.fail_after_s * 1e9
        ):
            raise CameraLost(f"camera {self.cfg.name} ({self.info.serial}) disconnected")

    def check(self) -> None:
        self._check_alive()

    def open(self) -> None:
        self._opened = True

    def start(self, trigger: str, fps: float) -> None:
        self._mode = trigger
        self._fps = fps
        self._t_start = time.monotonic_ns()
        self._next_free_run = self._t_start

    def trigger(self) -> int:
        self._check_alive()
        now = time.monotonic_ns()
        with self._lock:
            self._pending.put((now, self._produced))
            self._produced += 1
        return now

    def latch(self) -> tuple[int, int] | None:
        if not self.opt.latch:
            return None
        t0 = time.monotonic_ns()
        ticks = self._ticks(t0)
        t1 = time.monotonic_ns()
        return ticks, (t0 + t1) // 2

    def grab(self, timeout_s: float) -> Frame | None:
        deadline = time.monotonic_ns() + int(timeout_s * 1e9)
        while True:
            self._check_alive()
            if self._mode == "free_run":
                t_exp = self._next_free_run
                block = self._produced
            else:
                try:
                    t_exp, block = self._pending.get(timeout=min(timeout_s, 0.05))
                except queue.Empty:
                    if time.monotonic_ns() >= deadline:
                        return None
                    continue
            t_ready = t_exp + int(self.opt.latency_ms * 1e6)
            now = time.monotonic_ns()
            if self._mode == "free_run":
                if t_ready > deadline:
                    time.sleep(max(deadline - now, 0) / 1e9)
                    return None
                self._next_free_run = t_exp + int(1e9 / self._fps)
                self._produced += 1
            if t_ready > now:
                time.sleep((t_ready - now) / 1e9)
            if self.opt.drop_every and (block + 1) % self.opt.drop_every == 0:
                continue  # lost on the way: the host never sees this block
            self._check_alive()
            img = synth_image(
                self.opt.seed,
                block,
                self.cfg.width,
                self.cfg.height,
                self.cfg.pixel_format,
                self._markers_px(),
            )
            self._delivered += 1
            return Frame(
                image=img,
                t_receive_ns=time.monotonic_ns(),
                block_id=block,
                device_ticks=self._ticks(t_exp) if self.opt.timestamps else None,
                extra={"t_exposure_true_ns": t_exp},
            )

    def _markers_px(self) -> np.ndarray | None:
        if self.scene is None:
            return None
        pts = self.scene()
        if pts is None:
            return None
        cal = self.cfg.calibration
        return project(
            pts,
            self.index,
            self.n_cams,
            self.cfg.width,
            self.cfg.height,
            cal.K if cal is not None else None,
        )

    def settings(self) -> dict[str, Any]:
        c = self.cfg
        return {
            "exposure_us": c.exposure_us,
            "gain_db": c.gain_db,
            "width": c.width,
            "height": c.height,
            "pixel_format": c.pixel_format,
        }

    def stop(self) -> None:
        self._mode = "software"

    def close(self) -> None:
        self._opened = False
