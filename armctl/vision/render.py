"""Rendering with known truth: marker scenes (round blobs) and calibration-board views.

Everything is drawn through a :class:`~armctl.vision.camera.CameraModel` (lens distortion
included), so a frame's truth is exact: a marker's centre is the distorted projection of its
3D centre and a board corner lands where ``CameraModel.project`` puts it.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from armctl.vision.board import BoardSpec
from armctl.vision.camera import CameraModel


@dataclass(frozen=True)
class Style:
    """How frames look: marker size and colour, blur, sensor noise, vignetting."""

    marker_diameter_mm: float = 6.0
    marker_rgb: tuple[int, int, int] = (25, 25, 25)
    blur_px: float = 0.7  # optics: Gaussian sigma
    noise: float = 2.0  # sensor noise, grey levels (sigma)
    vignetting: float = 0.25  # brightness lost at the image corners (0..1)


def background(width: int, height: int, index: int = 0) -> np.ndarray:
    """A smooth grey gradient (uint8, 128..253) whose level shifts with ``index`` and bounces
    back (a triangle wave): it never wraps around, so no dark wedge appears."""
    import cv2  # lazy: cv2 (~0.2 s), only when something is drawn

    return cv2.add(_gradient(width, height), _shift(index))


def _shift(index: int) -> int:
    phase = int(index) % 50
    return 25 - abs(phase - 25)  # 0..25..0 over 50 frames


@functools.lru_cache(maxsize=4)
def _gradient(width: int, height: int) -> np.ndarray:
    yy = np.arange(height, dtype=np.int32)[:, None]
    xx = np.arange(width, dtype=np.int32)[None, :]
    base = 128 + (xx * 50 // max(width - 1, 1) + yy * 50 // max(height - 1, 1))
    out = np.clip(base, 0, 255).astype(np.uint8)
    out.flags.writeable = False
    return out


def vignetted_background(width: int, height: int, index: int, amount: float) -> np.ndarray:
    """:func:`background` with vignetting (a new uint8 array from a cached base: cheap)."""
    import cv2  # lazy: cv2 (~0.2 s), only when something is drawn

    return cv2.add(_vignetted(width, height, float(amount)), _shift(index))


@functools.lru_cache(maxsize=4)
def _vignetted(width: int, height: int, amount: float) -> np.ndarray:
    img = _gradient(width, height).astype(np.float32) * _vignette(width, height, amount)
    out = np.clip(img + 0.5, 0, 255).astype(np.uint8)
    out.flags.writeable = False
    return out


@functools.lru_cache(maxsize=8)
def _vignette(width: int, height: int, amount: float) -> np.ndarray:
    yy = (np.arange(height, dtype=np.float32)[:, None] - (height - 1) / 2) / (height / 2)
    xx = (np.arange(width, dtype=np.float32)[None, :] - (width - 1) / 2) / (width / 2)
    r2 = (xx * xx + yy * yy) / 2.0
    v = (1.0 - amount * r2).astype(np.float32)
    v.flags.writeable = False
    return v


def marker_radius_px(cam: CameraModel, points: np.ndarray, diameter_mm: float) -> np.ndarray:
    depth = cam.to_camera(points)[:, 2]
    f = 0.5 * (cam.K[0, 0] + cam.K[1, 1])
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(depth > 0, f * diameter_mm / 2.0 / depth, np.nan)


def draw_blobs(
    img: np.ndarray,
    centers: np.ndarray,
    radii: np.ndarray,
    value: float | np.ndarray,
    blur_px: float = 0.0,
    noise: float = 0.0,
    rng: np.random.Generator | None = None,
) -> None:
    """Anti-aliased filled discs into ``img`` (float32, (h, w) or (h, w, 3)), in place, each
    blurred by ``blur_px`` (Gaussian sigma) on its own patch; ``noise`` (grey levels, with
    ``rng``) adds sensor noise to those patches only."""
    import cv2  # lazy: cv2 (~0.2 s), only when something is drawn

    h, w = img.shape[:2]
    for (u, v), r in zip(
        np.asarray(centers).reshape(-1, 2), np.asarray(radii).ravel(), strict=True
    ):
        if not (np.isfinite(u) and np.isfinite(v) and np.isfinite(r)) or r <= 0:
            continue
        pad = int(math.ceil(r + 2 + 3 * blur_px))
        x0, x1 = max(int(u) - pad, 0), min(int(u) + pad + 2, w)
        y0, y1 = max(int(v) - pad, 0), min(int(v) + pad + 2, h)
        if x0 >= x1 or y0 >= y1:
            continue
        # coverage from a 4x4 supersampling of each pixel
        sub = (np.arange(4, dtype=np.float32) + 0.5) / 4 - 0.5
        xs = (np.arange(x0, x1, dtype=np.float32)[:, None] + sub[None, :]).ravel() - u
        ys = (np.arange(y0, y1, dtype=np.float32)[:, None] + sub[None, :]).ravel() - v
        inside = (xs[None, :] ** 2 + ys[:, None] ** 2) <= r * r
        a = inside.reshape(y1 - y0, 4, x1 - x0, 4).mean(axis=(1, 3)).astype(np.float32)
        if blur_px > 0:
            a = cv2.GaussianBlur(a, (0, 0), blur_px, borderType=cv2.BORDER_CONSTANT)
        patch = img[y0:y1, x0:x1]
        if patch.ndim == 3:
            a = a[..., None]
        f = patch.astype(np.float32) * (1.0 - a) + a * value
        if noise > 0 and rng is not None:
            f += rng.standard_normal(f.shape, dtype=np.float32) * np.float32(noise)
        if patch.dtype == np.float32:
            patch[...] = f
        else:  # an integer image: blended in float on the patch only
            patch[...] = np.clip(f + 0.5, 0, 255).astype(patch.dtype)


def finish(
    img: np.ndarray, style: Style, rng: np.random.Generator | None, blur: bool = True
) -> np.ndarray:
    """Blur (unless the blobs were blurred already), vignetting, noise and quantisation of a
    float32 rendering -> uint8. The noise comes from a small cached bank of fields (picked
    and shifted by ``rng``): cheap, and still different in every frame."""
    import cv2  # lazy: cv2 (~0.2 s), only when something is drawn

    if blur and style.blur_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), style.blur_px)
    h, w = img.shape[:2]
    if style.vignetting > 0:
        v = _vignette(w, h, float(style.vignetting))
        img = img * (v if img.ndim == 2 else v[..., None])
    if style.noise > 0 and rng is not None:
        bank = _noise_bank(img.shape, float(style.noise))
        k, shift = int(rng.integers(len(bank))), int(rng.integers(img.shape[1]))
        img = img + np.roll(bank[k], shift, axis=1)
    return np.clip(img + 0.5, 0, 255).astype(np.uint8)


@functools.lru_cache(maxsize=4)
def _noise_bank(shape: tuple[int, ...], sigma: float, n: int = 4) -> list[np.ndarray]:
    rng = np.random.default_rng(12345)
    bank = [rng.standard_normal(shape, dtype=np.float32) * np.float32(sigma) for _ in range(n)]
    for b in bank:
        b.flags.writeable = False
    return bank


def render_markers(
    cam: CameraModel,
    points_mm: np.ndarray,
    *,
    style: Style = Style(),
    index: int = 0,
    rng: np.random.Generator | None = None,
    color: bool = False,
    base: np.ndarray | None = None,
) -> np.ndarray:
    """A frame of round markers at world points (NaN rows skipped) over the background."""
    pts = np.asarray(points_mm, dtype=float).reshape(-1, 3)
    ok = np.isfinite(pts).all(axis=1)
    img = (background(cam.width, cam.height, index) if base is None else base).astype(np.float32)
    if color:
        img = np.repeat(img[..., None], 3, axis=2)
    if ok.any():
        uv = cam.project(pts[ok])
        r = marker_radius_px(cam, pts[ok], style.marker_diameter_mm)
        val: float | np.ndarray = (
            np.asarray(style.marker_rgb[::-1], dtype=np.float32)  # BGR, as OpenCV stores it
            if color
            else float(np.dot(style.marker_rgb, (0.299, 0.587, 0.114)))
        )
        draw_blobs(img, uv, r, val, style.blur_px)
    return finish(img, style, rng, blur=False)


def render_board(
    cam: CameraModel,
    spec: BoardSpec,
    board_R: np.ndarray,
    board_t: np.ndarray,
    *,
    style: Style = Style(),
    rng: np.random.Generator | None = None,
    margin_mm: float = 12.0,
) -> np.ndarray:
    """The board (with a white paper margin) at pose ``board -> world`` seen by ``cam``."""
    import cv2  # lazy: cv2 (~0.2 s), only when something is drawn

    ppm = 8.0  # texture pixels per mm
    # pre-filter the texture to the pixel footprint at the board's distance (no aliasing)
    centre = np.asarray(board_R, float) @ np.array([*(np.array(spec.size_mm) / 2), 0.0])
    depth = float(cam.to_camera(centre + np.asarray(board_t, float))[0, 2])
    footprint_mm = max(depth, 1.0) / cam.K[0, 0]
    tex = _texture(spec, ppm, margin_mm, round(0.6 * ppm * footprint_mm, 1))
    rays = cam.rays()  # (h, w, 2) normalised
    Rb, tb = np.asarray(board_R, float), np.asarray(board_t, float)
    # board frame <- camera frame: a camera ray x_c = s * (x, y, 1)
    Rcb = Rb.T @ cam.R.T  # camera -> board rotation
    c_b = Rb.T @ (cam.center_mm - tb)  # camera centre in board coordinates
    dx = (
        Rcb[:, 0, None, None] * rays[..., 0]
        + Rcb[:, 1, None, None] * rays[..., 1]
        + Rcb[:, 2, None, None]
    )
    with np.errstate(divide="ignore", invalid="ignore"):
        s = -c_b[2] / dx[2]
    qx = c_b[0] + s * dx[0]
    qy = c_b[1] + s * dx[1]
    valid = s > 0
    mx = ((qx + margin_mm) * ppm - 0.5).astype(np.float32)
    my = ((qy + margin_mm) * ppm - 0.5).astype(np.float32)
    mx[~valid] = -10
    my[~valid] = -10
    bg = background(cam.width, cam.height, 0).astype(np.float32)
    warped = cv2.remap(
        tex, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=-1.0
    )
    img = np.where(warped >= 0, warped * 0.85 + 10, bg).astype(np.float32)  # paper is not 255
    return finish(img, style, rng)


@functools.lru_cache(maxsize=16)
def _texture(spec: BoardSpec, ppm: float, margin_mm: float, sigma: float) -> np.ndarray:
    import cv2  # lazy: cv2 (~0.2 s), only when something is drawn

    w, h = spec.size_mm
    m = int(round(margin_mm * ppm))
    board = spec.texture(ppm).astype(np.float32)
    tex = cv2.copyMakeBorder(board, m, m, m, m, cv2.BORDER_CONSTANT, value=255.0)
    if sigma > 0:
        tex = cv2.GaussianBlur(tex, (0, 0), sigma)
    tex.flags.writeable = False
    return tex


#: the fake bench's registration board in the arm's base frame (x, y, z mm, rotation vector
#: deg): upright 40 mm in front of the arm on the cameras' side (-x), columns along the arm's
#: -y, rows down the arm (-z), centred at the rig's aim point (0, 0, 130)
REGISTRATION_BOARD = (-40.0, 105.0, 205.0, -69.282, 69.282, -69.282)


def pose_matrix(pose: tuple[float, ...] | list[float]) -> np.ndarray:
    """4x4 from (x, y, z mm, rx, ry, rz rotation vector deg)."""
    T = np.eye(4)
    T[:3, :3] = rotation(*pose[3:6])
    T[:3, 3] = pose[:3]
    return T


def rotation(rx_deg: float, ry_deg: float, rz_deg: float) -> np.ndarray:
    """Rotation matrix of a rotation vector given in degrees (Rodrigues)."""
    import cv2  # lazy: cv2 (~0.2 s), only when something is drawn

    R, _ = cv2.Rodrigues(np.radians([rx_deg, ry_deg, rz_deg]).astype(float))
    return R


def board_poses(
    cam: CameraModel, spec: BoardSpec, n: int, seed: int = 0, distance_mm: float | None = None
) -> list[tuple[np.ndarray, np.ndarray]]:
    """``n`` board poses (board -> world) spread over camera ``cam``'s view: the board's centre
    swept over the image, tilted up to about 35 degrees, at about the working distance."""
    rng = np.random.default_rng(seed)
    w, h = spec.size_mm
    f = cam.K[0, 0]
    z0 = distance_mm if distance_mm is not None else 2.2 * f * w / cam.width
    out = []
    grid = [(gx, gy) for gy in (-0.14, 0.0, 0.14) for gx in (-0.17, 0.0, 0.17)]
    for k in range(n):
        gx, gy = grid[k % len(grid)]
        z = z0 * rng.uniform(0.85, 1.15)
        centre_c = np.array([gx * cam.width * z / f, gy * cam.height * z / f, z])
        tilt = rng.uniform(-35, 35, size=2) * (1 if k % 2 else 0.6)
        Rc = rotation(tilt[0], tilt[1], rng.uniform(-15, 15))  # board -> camera
        tc = centre_c - Rc @ np.array([w / 2, h / 2, 0.0])
        Rw = cam.R.T @ Rc
        tw = cam.R.T @ (tc - cam.t)
        out.append((Rw, tw))
    return out


def board_view_images(
    cams: list[CameraModel],
    spec: BoardSpec,
    n: int,
    seed: int = 0,
    registration: bool = True,
    style: Style = Style(),
):  # noqa: ANN201 - yields (name, [image per camera])
    """Rendered calibration views of the fake bench: ``n`` poses spread over camera 0's view
    ("v00", ...), then, with ``registration``, the board at :data:`REGISTRATION_BOARD`
    ("zreg")."""
    poses = [(f"v{i:02d}", p) for i, p in enumerate(board_poses(cams[0], spec, n, seed=seed))]
    if registration:
        T = pose_matrix(REGISTRATION_BOARD)
        poses.append(("zreg", (T[:3, :3], T[:3, 3])))
    for k, (name, (R, t)) in enumerate(poses):
        yield (
            name,
            [
                render_board(c, spec, R, t, style=style, rng=np.random.default_rng([seed, k, i]))
                for i, c in enumerate(cams)
            ],
        )
