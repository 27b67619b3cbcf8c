"""A deterministic synthetic camera with its own simulated clock (no hardware needed).

Frames are a diagonal gradient that shifts with the frame index plus bright square markers
whose positions follow from the frame index and seed, so a frame's content is a pure function
of (seed, frame index, size, pixel format). The device clock runs from ``clock_offset_s`` at a
rate off by ``drift_ppm`` and reports exposure start, so the host mapping is exercised; the
frame reaches the host ``latency_ms`` later. Fault injection: ``fail_after_frames`` /
``fail_after_s`` make the camera disappear, ``drop_every`` loses frames silently.
"""

from __future__ import annotations

import functools
import queue
import threading
import time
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


def synth_image(seed: int, index: int, width: int, height: int, pixel_format: str) -> np.ndarray:
    """The fake camera's frame ``index`` (deterministic)."""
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
    if pixel_format in ("Mono10", "Mono12", "Mono16"):
        bits = {"Mono10": 10, "Mono12": 12, "Mono16": 16}[pixel_format]
        return (img.astype(np.uint16) << (bits - 8)) | (img.astype(np.uint16) >> (16 - bits))
    if pixel_format in ("RGB8", "BGR8"):
        return np.stack([img, 255 - img, img // 2], axis=-1)
    return img


class FakeCamera:
    def __init__(self, cfg: ResolvedCamera, index: int = 0) -> None:
        self.cfg = cfg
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
            )
            self._delivered += 1
            return Frame(
                image=img,
                t_receive_ns=time.monotonic_ns(),
                block_id=block,
                device_ticks=self._ticks(t_exp),
                extra={"t_exposure_true_ns": t_exp},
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
