"""Helpers for the vision tests: rendered board views of the fake bench in two folders."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from armctl.vision.board import BoardSpec
from armctl.vision.render import REGISTRATION_BOARD, board_view_images, pose_matrix

#: the registration board of the fake bench, as ``--board-in-arm`` takes it
BOARD_IN_ARM = ",".join(f"{v:g}" for v in REGISTRATION_BOARD)


def board_in_arm() -> tuple[np.ndarray, np.ndarray]:
    T = pose_matrix(REGISTRATION_BOARD)
    return T[:3, :3], T[:3, 3]


def write_views(
    folder: Path, cams: list, spec: BoardSpec, n: int, seed: int = 0, registration: bool = True
) -> tuple[Path, Path]:
    """Board views (cams posed in the arm frame) as cam0/ and cam1/ PNG folders; with
    ``registration`` the last view ("zreg") is the board at REGISTRATION_BOARD."""
    d0, d1 = folder / "cam0", folder / "cam1"
    d0.mkdir(parents=True)
    d1.mkdir(parents=True)
    for name, imgs in board_view_images(cams, spec, n, seed=seed, registration=registration):
        for img, d in zip(imgs, (d0, d1), strict=True):
            cv2.imwrite(str(d / f"{name}.png"), img)
    return d0, d1
