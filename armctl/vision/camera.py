"""The pinhole camera model with lens distortion (OpenCV's, ``plumb_bob``) and the paper's pair.

A :class:`CameraModel` maps points in a world frame (mm; the arm's base frame for the rig) to
pixels: ``x_cam = R @ x_world + t``, then OpenCV's projection with ``K`` and the five
distortion coefficients ``k1 k2 p1 p2 k3``. :func:`paper_rig` builds the default stereo pair
of the paper (two 1600 x 1200 cameras 48 mm apart, looking at the arm at about 63 degrees to
its axis); the fake cameras render through it and the tests calibrate it back.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np

#: the paper's pair (Basler acA1600-60gc) and where the fake rig puts it
WIDTH, HEIGHT = 1600, 1200
BASELINE_MM = 48.0
ANGLE_TO_ARM_DEG = 63.0
DISTANCE_MM = 450.0  # from camera 0's centre... to the aim point on the arm's axis
AIM_MM = (0.0, 0.0, 130.0)  # a point on the arm's axis, mid-way up the two segments
FOCAL_PX = 1800.0  # at 1600 px width (an 8 mm lens on 4.5 um pixels)
DISTORTION = (-0.08, 0.05, 0.0005, -0.0003, 0.0)


@dataclass
class CameraModel:
    """Intrinsics ``K`` (3x3 px), distortion ``dist`` (k1 k2 p1 p2 k3), pose ``R``, ``t``
    (world -> camera, mm) and image size."""

    width: int
    height: int
    K: np.ndarray
    dist: np.ndarray = field(default_factory=lambda: np.zeros(5))
    R: np.ndarray = field(default_factory=lambda: np.eye(3))
    t: np.ndarray = field(default_factory=lambda: np.zeros(3))
    name: str = "cam"
    serial: str = ""

    def __post_init__(self) -> None:
        self.K = np.asarray(self.K, dtype=float).reshape(3, 3)
        self.dist = np.asarray(self.dist, dtype=float).reshape(-1)
        self.R = np.asarray(self.R, dtype=float).reshape(3, 3)
        self.t = np.asarray(self.t, dtype=float).reshape(3)

    @property
    def center_mm(self) -> np.ndarray:
        """The camera's optical centre in the world frame."""
        return -self.R.T @ self.t

    def to_camera(self, pts: np.ndarray) -> np.ndarray:
        return np.asarray(pts, dtype=float).reshape(-1, 3) @ self.R.T + self.t

    def project(self, pts: np.ndarray) -> np.ndarray:
        """Pixels (n, 2) of world points (n, 3); points behind the camera give NaN."""
        import cv2  # lazy: cv2 (~0.2 s); the camera model is used without it

        pc = self.to_camera(pts)
        if len(pc) == 0:
            return np.zeros((0, 2))
        uv, _ = cv2.projectPoints(pc.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), self.K, self.dist)
        uv = uv.reshape(-1, 2)
        uv[pc[:, 2] <= 1e-6] = np.nan
        return uv

    def scaled(self, width: int, height: int) -> CameraModel:
        """The same camera at another resolution (intrinsics scaled, same field of view)."""
        sx, sy = width / self.width, height / self.height
        K = self.K.copy()
        K[0] *= sx
        K[1] *= sy
        return CameraModel(
            width, height, K, self.dist.copy(), self.R, self.t, self.name, self.serial
        )

    def rays(self) -> np.ndarray:
        """Normalised undistorted image coordinates (h, w, 2) of every pixel centre (cached)."""
        return _rays(self.width, self.height, tuple(self.K.ravel()), tuple(self.dist.ravel()))


@functools.lru_cache(maxsize=8)
def _rays(width: int, height: int, K: tuple, dist: tuple) -> np.ndarray:
    import cv2  # lazy: cv2 (~0.2 s); the camera model is used without it

    xx, yy = np.meshgrid(np.arange(width, dtype=np.float32), np.arange(height, dtype=np.float32))
    pts = np.stack([xx, yy], axis=-1).reshape(-1, 1, 2)
    Km = np.array(K, dtype=float).reshape(3, 3)
    und = cv2.undistortPoints(
        pts,
        Km,
        np.array(dist, dtype=float),
        None,
        np.eye(3),
        np.eye(3),
        (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-9),
    )
    out = und.reshape(height, width, 2).astype(np.float32)
    out.flags.writeable = False
    return out


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World -> camera (R, t) of a camera at ``eye`` looking at ``target``, image up ~ ``up``
    (OpenCV axes: x right, y down, z forward)."""
    z = np.asarray(target, float) - np.asarray(eye, float)
    z /= np.linalg.norm(z)
    x = np.cross(z, np.asarray(up, float))
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    return R, -R @ np.asarray(eye, float)


def paper_rig(
    width: int = WIDTH,
    height: int = HEIGHT,
    *,
    baseline_mm: float = BASELINE_MM,
    angle_deg: float = ANGLE_TO_ARM_DEG,
    distance_mm: float = DISTANCE_MM,
    focal_px: float = FOCAL_PX,
    distortion: tuple[float, ...] = DISTORTION,
    names: tuple[str, str] = ("left", "right"),
    serials: tuple[str, str] = ("FAKE-0000", "FAKE-0001"),
) -> list[CameraModel]:
    """The paper's stereo pair in the arm's base frame (z along the arm at rest).

    Both cameras stand on the arm's -x side (they see the S motion, which bends the arm in
    the y-z plane, from the side), ``distance_mm`` from the aim point on the arm's axis,
    their optical axes parallel and at ``angle_deg`` to the arm's axis (looking slightly
    down), ``baseline_mm`` apart along y (the arm runs down the image and the epipolar lines
    cross it). ``focal_px`` is for 1600 px width and scales with it.
    """
    aim = np.array(AIM_MM)
    a = math.radians(angle_deg)
    view = np.array([math.sin(a), 0.0, -math.cos(a)])  # from the camera to the aim point
    mid = aim - distance_mm * view
    cams = []
    f = focal_px * width / WIDTH
    K = np.array([[f, 0, (width - 1) / 2 + 3.0], [0, f, (height - 1) / 2 - 2.0], [0, 0, 1]])
    R, _ = look_at(mid, aim, np.array([0.0, 0.0, 1.0]))
    for i, (name, serial) in enumerate(zip(names, serials, strict=True)):
        eye = mid + (i - 0.5) * baseline_mm * R[0]  # along the image's x axis
        t = -R @ eye
        Ki = K.copy()
        Ki[0, 0] *= 1.0 + 0.002 * i  # two real lenses never agree exactly
        cams.append(CameraModel(width, height, Ki, np.array(distortion), R, t, name, serial))
    return cams


def relative_pose(c0: CameraModel, c1: CameraModel) -> tuple[np.ndarray, np.ndarray]:
    """(R, T) of camera 1 relative to camera 0: ``x1 = R @ x0 + T`` (OpenCV stereo form)."""
    R = c1.R @ c0.R.T
    return R, c1.t - R @ c0.t
