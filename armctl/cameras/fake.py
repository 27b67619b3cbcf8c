"""A deterministic synthetic camera with its own simulated clock (no hardware needed).

Frames are a vignetted grey gradient whose level shifts with the frame index (bouncing, never
wrapping) plus bright squares whose positions follow from the frame index and seed, so a
frame's content is a pure function of (seed, frame index, size, pixel format); inside a run
they also show the simulated true arm's markers (base, segment ends, tip at the latest
measured pressures as of the capture) as round dark blobs (blurred, with sensor noise seeded
by seed and index), rendered through the paper's stereo pair with lens distortion
(:func:`rig_camera`, :func:`project`).
The device clock runs from ``clock_offset_s`` at a rate off by ``drift_ppm`` and reports
exposure start, so the host mapping is exercised; the frame reaches the host ``latency_ms``
later. Fault injection: ``fail_after_frames`` / ``fail_after_s`` make the camera disappear,
``drop_every`` loses frames silently; ``latch=false`` / ``timestamps=false`` take away the
clock latch / the frame timestamps (as some real cameras and pylon's emulation do).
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
from armctl.vision.board import load_board
from armctl.vision.camera import BASELINE_MM, CameraModel, paper_rig
from armctl.vision.render import (
    REGISTRATION_BOARD,
    Style,
    board_poses,
    draw_blobs,
    marker_radius_px,
    pose_matrix,
    render_board,
    vignetted_background,
)

N_LISTED = 2


def list_devices() -> list[DeviceInfo]:
    return [
        DeviceInfo(serial=f"FAKE-{i:04d}", model="Fake 1600x1200", vendor="armctl", backend="fake")
        for i in range(N_LISTED)
    ]


#: the fake stereo rig is the paper's pair (armctl.vision.camera.paper_rig): 48 mm apart, on
#: the arm's -x side at about 63 degrees to its axis, 1600 x 1200 (scaled to other sizes)


@functools.lru_cache(maxsize=16)
def rig_camera(cam_index: int, n_cams: int, width: int, height: int, K: tuple | None = None):
    """Camera ``cam_index`` of the fake rig (a CameraModel in the arm's base frame): the
    paper's pair at this resolution; more cameras continue the row ``BASELINE_MM`` apart."""
    pair = paper_rig(width, height)
    c = pair[min(cam_index, 1)]
    t = c.t.copy()
    if cam_index > 1:  # further cameras continue the row along the image's x axis
        t = t - np.array([(cam_index - 1) * BASELINE_MM, 0.0, 0.0])
    Km = np.array(K, dtype=float).reshape(3, 3) if K is not None else c.K
    return CameraModel(width, height, Km, c.dist, c.R, t, c.name, c.serial)


def project(
    points_mm: np.ndarray,
    cam_index: int,
    n_cams: int,
    width: int,
    height: int,
    K: list[float] | None = None,
) -> np.ndarray:
    """Pixel positions (n, 2) of arm-base-frame points (n, 3, mm) in fake camera ``cam_index``
    (distortion included; ``K`` replaces the intrinsics if a calibration is configured)."""
    cam = rig_camera(cam_index, n_cams, width, height, tuple(K) if K is not None else None)
    return cam.project(np.asarray(points_mm, dtype=float).reshape(-1, 3))


def synth_image(
    seed: int,
    index: int,
    width: int,
    height: int,
    pixel_format: str,
    markers_px: np.ndarray | None = None,
    radii_px: np.ndarray | None = None,
    style=None,  # noqa: ANN001 - armctl.vision.render.Style
) -> np.ndarray:
    """The fake camera's frame ``index`` (deterministic): a grey gradient whose level shifts
    with the index without ever wrapping, bright seed squares and, if given, the simulated
    arm's markers as round dark blobs at ``markers_px`` (radius ``radii_px``), with blur,
    vignetting and sensor noise seeded by (seed, index)."""
    style = style if style is not None else Style()
    img = vignetted_background(width, height, 3 * index + 17 * seed, style.vignetting)
    rng = np.random.default_rng([seed, 7])
    n_squares = 5
    centers = rng.uniform(0.15, 0.85, size=(n_squares, 2))
    r = max(2, min(width, height) // 60)
    for k in range(n_squares):
        ang = 0.05 * index + k
        cx = int((centers[k, 0] + 0.05 * np.cos(ang)) * width)
        cy = int((centers[k, 1] + 0.05 * np.sin(ang)) * height)
        img[max(cy - r, 0) : cy + r, max(cx - r, 0) : cx + r] = 240
    if markers_px is not None:
        pts = np.asarray(markers_px, dtype=float).reshape(-1, 2)
        radii = np.full(len(pts), float(r)) if radii_px is None else np.asarray(radii_px, float)
        grey = float(np.dot(style.marker_rgb, (0.299, 0.587, 0.114)))
        # sensor noise around the markers only: what the measurement sees, and the frames
        # stay as cheap to write as plain gradients
        noise_rng = np.random.default_rng([seed, index, 11])
        draw_blobs(img, pts, radii, grey, style.blur_px, style.noise, noise_rng)
    return as_format(img, pixel_format)


def as_format(out: np.ndarray, pixel_format: str) -> np.ndarray:
    """A uint8 grey frame in the camera's pixel format."""
    if pixel_format in ("Mono10", "Mono12", "Mono16"):
        bits = {"Mono10": 10, "Mono12": 12, "Mono16": 16}[pixel_format]
        return (out.astype(np.uint16) << (bits - 8)) | (out.astype(np.uint16) >> (16 - bits))
    if pixel_format in ("RGB8", "BGR8"):
        return np.stack([out, out, out], axis=-1)
    return out


def board_frame(
    spec,  # noqa: ANN001 - armctl.vision.board.BoardSpec
    cam_index: int,
    n_cams: int,
    width: int,
    height: int,
    block: int,
    n_views: int,
    seed: int,
    K: tuple | None = None,
) -> np.ndarray:
    """Frame ``block`` of a fake camera filming the calibration board (uint8): the board at
    pose ``block % (n_views + 1)`` of :func:`armctl.vision.render.board_view_images`'s poses
    (the last one is the registration board), the same in every camera of the rig."""
    poses = _board_poses(spec, n_cams, width, height, n_views, seed)
    k = block % (len(poses) + 1)
    if k < len(poses):
        R, t = poses[k]
    else:
        T = pose_matrix(REGISTRATION_BOARD)
        R, t = T[:3, :3], T[:3, 3]
    cam = rig_camera(cam_index, n_cams, width, height, K)
    return render_board(cam, spec, R, t, rng=np.random.default_rng([seed, block, cam_index]))


@functools.lru_cache(maxsize=4)
def _board_poses(spec, n_cams: int, width: int, height: int, n_views: int, seed: int):  # noqa: ANN001, ANN202
    """The board poses of :func:`board_frame` (spread over camera 0's view)."""
    return board_poses(rig_camera(0, n_cams, width, height), spec, n_views, seed=seed)


class FakeCamera:
    def __init__(self, cfg: ResolvedCamera, index: int = 0, n_cams: int = 2) -> None:
        self.cfg = cfg
        self.index = index
        self.n_cams = n_cams
        #: set by the observer: () -> marker positions (n, 3) mm in the arm base frame, or None
        self.scene: Callable[[], np.ndarray | None] | None = None
        self.opt = cfg.fake
        self.board = None  # a BoardSpec: film the calibration board instead of the arm
        if self.opt.board is not None:
            self.board = load_board(self.opt.board)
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
        # warm up what the first frame needs (OpenCV's import, the camera model, the first
        # rendering) here, not on the first trigger, so captures are served on time
        self._camera().project(np.zeros((1, 3)))
        c = self.cfg
        synth_image(self.opt.seed, 0, c.width, c.height, c.pixel_format, np.array([[1.0, 1.0]]))
        if self.board is not None:
            self._board_image(0)
        self._opened = True

    def _K(self) -> tuple[float, ...] | None:
        cal = self.cfg.calibration
        return tuple(cal.K) if cal is not None else None

    def _camera(self) -> CameraModel:
        """This camera's model in the fake rig (its calibration's K when it has one)."""
        return rig_camera(self.index, self.n_cams, self.cfg.width, self.cfg.height, self._K())

    def _board_image(self, block: int) -> np.ndarray:
        """The board view this camera sees for frame ``block`` (before pixel conversion)."""
        c = self.cfg
        return board_frame(
            self.board, self.index, self.n_cams, c.width, c.height, block,
            self.opt.board_views, self.opt.seed, self._K(),
        )  # fmt: skip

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
            if self.board is not None:
                img = as_format(self._board_image(block), self.cfg.pixel_format)
            else:
                px, radii = self._markers_px()
                img = synth_image(
                    self.opt.seed,
                    block,
                    self.cfg.width,
                    self.cfg.height,
                    self.cfg.pixel_format,
                    px,
                    radii,
                )
            self._delivered += 1
            return Frame(
                image=img,
                t_receive_ns=time.monotonic_ns(),
                block_id=block,
                device_ticks=self._ticks(t_exp) if self.opt.timestamps else None,
                extra={"t_exposure_true_ns": t_exp},
            )

    def _markers_px(self) -> tuple[np.ndarray | None, np.ndarray | None]:
        """Pixel centres and radii of the scene's markers in this camera (or None, None)."""
        if self.scene is None:
            return None, None
        pts = self.scene()
        if pts is None:
            return None, None
        cam = self._camera()
        pts = np.asarray(pts, dtype=float).reshape(-1, 3)
        return cam.project(pts), marker_radius_px(cam, pts, Style().marker_diameter_mm)

    def settings(self) -> dict[str, Any]:
        return self.cfg.settings()

    def stop(self) -> None:
        self._mode = "software"

    def close(self) -> None:
        self._opened = False
