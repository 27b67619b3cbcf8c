"""Two-view geometry: undistortion, epipolar distances, triangulation (linear, then refined).

All in camera 0's frame (mm); :class:`Stereo` also carries the registration to the arm's
base frame. Refinement: a few Gauss-Newton steps per point on the pixel reprojection error
of both cameras, distortion included (vectorised over the points).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from armctl.vision.camera import CameraModel, relative_pose
from armctl.vision.stereo_file import StereoFile


@dataclass
class Stereo:
    cams: list[CameraModel]  # camera 0 at the origin, camera 1 at (R, T)
    arm_from_cam0: np.ndarray  # 4x4

    @classmethod
    def from_file(cls, sf: StereoFile) -> Stereo:
        return cls(sf.models(), sf.arm_transform())

    @classmethod
    def from_models(cls, c0: CameraModel, c1: CameraModel) -> Stereo:
        """From two cameras posed in a common world frame (the arm's): exact truth."""
        R, T = relative_pose(c0, c1)
        a = CameraModel(c0.width, c0.height, c0.K, c0.dist, name=c0.name, serial=c0.serial)
        b = CameraModel(c1.width, c1.height, c1.K, c1.dist, R, T, c1.name, c1.serial)
        arm = np.eye(4)
        arm[:3, :3] = c0.R.T
        arm[:3, 3] = -c0.R.T @ c0.t
        return cls([a, b], arm)

    @property
    def R(self) -> np.ndarray:
        return self.cams[1].R

    @property
    def T(self) -> np.ndarray:
        return self.cams[1].t

    def normalized(self, c: int, px: np.ndarray) -> np.ndarray:
        import cv2  # lazy: cv2 (~0.2 s), only when points are triangulated

        cam = self.cams[c]
        p = np.asarray(px, dtype=np.float64).reshape(-1, 1, 2)
        if len(p) == 0:
            return np.zeros((0, 2))
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 1e-10)
        return cv2.undistortPoints(p, cam.K, cam.dist, None, np.eye(3), np.eye(3), crit).reshape(
            -1, 2
        )

    def epipolar_px(self, px0: np.ndarray, px1: np.ndarray) -> np.ndarray:
        """(n0, n1) distances (px of camera 1) of every point of camera 1 to the epipolar
        line of every point of camera 0 (undistorted, symmetric enough for matching)."""
        x0 = np.c_[self.normalized(0, px0), np.ones(len(px0))]
        x1 = np.c_[self.normalized(1, px1), np.ones(len(px1))]
        t = self.T
        E = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]]) @ self.R
        lines = x0 @ E.T  # (n0, 3) lines in camera 1's normalised plane
        num = np.abs(lines @ x1.T)
        den = np.hypot(lines[:, 0], lines[:, 1])[:, None]
        return num / np.maximum(den, 1e-12) * self.cams[1].K[0, 0]

    def triangulate(
        self, px0: np.ndarray, px1: np.ndarray, refine: bool = True
    ) -> tuple[np.ndarray, np.ndarray]:
        """Points (n, 3) in camera 0's frame and their RMS reprojection residual (n,) px."""
        import cv2  # lazy: cv2 (~0.2 s), only when points are triangulated

        px0 = np.asarray(px0, dtype=float).reshape(-1, 2)
        px1 = np.asarray(px1, dtype=float).reshape(-1, 2)
        if len(px0) == 0:
            return np.zeros((0, 3)), np.zeros(0)
        n0, n1 = self.normalized(0, px0), self.normalized(1, px1)
        P0 = np.hstack([np.eye(3), np.zeros((3, 1))])
        P1 = np.hstack([self.R, self.T.reshape(3, 1)])
        Xh = cv2.triangulatePoints(P0, P1, n0.T.copy(), n1.T.copy())
        X = (Xh[:3] / Xh[3]).T
        if refine:
            X = self._refine(X, px0, px1)
        r = np.sqrt(
            (
                np.sum((self.cams[0].project(X) - px0) ** 2, axis=1)
                + np.sum((self.cams[1].project(X) - px1) ** 2, axis=1)
            )
            / 2
        )
        return X, r

    def _refine(
        self, X: np.ndarray, px0: np.ndarray, px1: np.ndarray, iters: int = 3
    ) -> np.ndarray:
        """Gauss-Newton on the 4 pixel residuals of each point (numeric Jacobian)."""
        obs = np.concatenate([px0, px1], axis=1)  # (n, 4)
        eps = 1e-3

        def f(P: np.ndarray) -> np.ndarray:
            return np.concatenate([self.cams[0].project(P), self.cams[1].project(P)], axis=1)

        for _ in range(iters):
            r = f(X) - obs
            J = np.empty((len(X), 4, 3))
            for k in range(3):
                d = np.zeros(3)
                d[k] = eps
                J[:, :, k] = (f(X + d) - f(X - d)) / (2 * eps)
            JtJ = np.einsum("nik,nil->nkl", J, J) + 1e-9 * np.eye(3)
            Jtr = np.einsum("nik,ni->nk", J, r)
            step = np.linalg.solve(JtJ, Jtr[..., None])[..., 0]
            ok = np.isfinite(step).all(axis=1)
            X = np.where(ok[:, None], X - step, X)
        return X

    def to_arm(self, X_cam0: np.ndarray) -> np.ndarray:
        T = self.arm_from_cam0
        return np.asarray(X_cam0, float).reshape(-1, 3) @ T[:3, :3].T + T[:3, 3]
