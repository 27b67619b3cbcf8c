"""Helpers for the vision tests: rendered board views and a stereo file of the fake rig."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from armctl.vision.board import BoardSpec
from armctl.vision.render import board_poses, render_board, rotation

#: the registration board of the fake bench: standing upright 40 mm in front of the arm
#: (on the cameras' side, -x), its columns along the arm's -y, its rows down the arm (-z),
#: centred at the aim point (0, 0, 130)
BOARD_IN_ARM = "-40,105,205,-69.282,69.282,-69.282"


def board_in_arm() -> tuple[np.ndarray, np.ndarray]:
    v = [float(x) for x in BOARD_IN_ARM.split(",")]
    return rotation(*v[3:]), np.array(v[:3])


def write_views(
    folder: Path, cams: list, spec: BoardSpec, n: int, seed: int = 0, registration: bool = True
) -> tuple[Path, Path]:
    """Board views of the cams (posed in the arm frame) as cam0/ and cam1/ PNG folders;
    with ``registration`` the last view ("zreg") is the board at BOARD_IN_ARM."""
    d0, d1 = folder / "cam0", folder / "cam1"
    d0.mkdir(parents=True)
    d1.mkdir(parents=True)
    poses = [(f"v{i:02d}", p) for i, p in enumerate(board_poses(cams[0], spec, n, seed=seed))]
    if registration:
        poses.append(("zreg", board_in_arm()))
    for name, (R, t) in poses:
        for k, (c, d) in enumerate(zip(cams, (d0, d1), strict=True)):
            img = render_board(c, spec, R, t, rng=np.random.default_rng([seed, k, len(name)]))
            cv2.imwrite(str(d / f"{name}.png"), img)
    return d0, d1
