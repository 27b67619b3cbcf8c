"""The ChArUco calibration board: its description (``board.yaml``), image and detection.

``7x5`` squares is columns x rows, the order of OpenCV's ``CharucoBoard`` size (the API of
OpenCV 4.7 and later). Board coordinates: x along the columns, y along the rows, z = 0 on the
board, mm; the inner chessboard corners are the calibration points (ids 0..(cols-1)(rows-1)-1).
"""

from __future__ import annotations

import functools
import re
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from armctl.errors import InputError
from armctl.yamlio import load_model

DICTIONARIES = (
    "DICT_4X4_50", "DICT_4X4_100", "DICT_4X4_250", "DICT_4X4_1000",
    "DICT_5X5_50", "DICT_5X5_100", "DICT_5X5_250", "DICT_5X5_1000",
    "DICT_6X6_50", "DICT_6X6_100", "DICT_6X6_250", "DICT_6X6_1000",
    "DICT_7X7_50", "DICT_7X7_100", "DICT_7X7_250", "DICT_7X7_1000",
)  # fmt: skip


MIN_PX_PER_CELL = 2  # a printed marker's pixels per cell of its grid, at least


class BoardSpec(BaseModel):
    """What ``board.yaml`` holds."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    kind: str = Field("charuco", pattern="^charuco$")
    columns: int = Field(7, ge=3, le=40)
    rows: int = Field(5, ge=3, le=40)
    square_mm: float = Field(30.0, gt=0, le=1000)
    marker_mm: float = Field(22.0, gt=0, le=1000)
    dictionary: str = "DICT_5X5_100"
    dpi: int = Field(300, ge=50, le=2400)
    legacy_pattern: bool = Field(False, description="boards printed before OpenCV 4.6")

    @model_validator(mode="after")
    def _check(self) -> BoardSpec:
        if self.dictionary not in DICTIONARIES:
            raise ValueError(f"unknown dictionary {self.dictionary!r}")
        if self.marker_mm >= self.square_mm:
            raise ValueError("marker_mm must be smaller than square_mm")
        n_markers = self.columns * self.rows // 2 + 1
        if n_markers > int(self.dictionary.rsplit("_", 1)[1]):
            raise ValueError(f"{self.dictionary} has too few markers for this board")
        # the printed marker: at least MIN_PX_PER_CELL pixels per cell of its grid (its bits
        # and a one-cell border); OpenCV cannot draw a smaller one (a traceback before)
        cells = int(self.dictionary.split("_")[1].split("X")[0]) + 2
        px = self.marker_mm * self.dpi / 25.4
        if px < MIN_PX_PER_CELL * cells:
            raise ValueError(
                f"a {self.marker_mm:g} mm marker is {px:.1f} px at {self.dpi} dpi; a "
                f"{self.dictionary} marker needs at least {MIN_PX_PER_CELL * cells} px "
                f"({MIN_PX_PER_CELL} per cell): a bigger marker_mm or a higher dpi"
            )
        return self

    @property
    def n_corners(self) -> int:
        return (self.columns - 1) * (self.rows - 1)

    @property
    def size_mm(self) -> tuple[float, float]:
        return self.columns * self.square_mm, self.rows * self.square_mm

    def corners_mm(self) -> np.ndarray:
        """3D board coordinates (n_corners, 3) of the inner corners, by id."""
        return np.asarray(cv_board(self).getChessboardCorners(), dtype=float).reshape(-1, 3)

    def image(self, margin_mm: float = 10.0) -> np.ndarray:
        """The printable image (uint8) at ``dpi``: board plus a white margin."""
        px_per_mm = self.dpi / 25.4
        w, h = self.size_mm
        m = int(round(margin_mm * px_per_mm))
        size = (int(round(w * px_per_mm)) + 2 * m, int(round(h * px_per_mm)) + 2 * m)
        return cv_board(self).generateImage(size, marginSize=m, borderBits=1)

    def texture(self, px_per_mm: float) -> np.ndarray:
        """The board without margin at ``px_per_mm`` (for rendering views)."""
        w, h = self.size_mm
        size = (int(round(w * px_per_mm)), int(round(h * px_per_mm)))
        return cv_board(self).generateImage(size, marginSize=0, borderBits=1)


def parse_squares(text: str) -> tuple[int, int]:
    m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", text or "")
    if not m:
        raise InputError(f"expected COLUMNSxROWS such as 7x5, got {text!r}", field="--squares")
    return int(m.group(1)), int(m.group(2))


@functools.lru_cache(maxsize=8)
def cv_board(spec: BoardSpec) -> Any:
    import cv2  # lazy: cv2 (~0.2 s), only when a board is drawn or found

    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, spec.dictionary))
    b = cv2.aruco.CharucoBoard((spec.columns, spec.rows), spec.square_mm, spec.marker_mm, d)
    if spec.legacy_pattern:
        b.setLegacyPattern(True)
    return b


@functools.lru_cache(maxsize=8)
def _detector(spec: BoardSpec) -> Any:
    import cv2  # lazy: cv2 (~0.2 s), only when a board is drawn or found

    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_NONE
    cp = cv2.aruco.CharucoParameters()
    return cv2.aruco.CharucoDetector(cv_board(spec), cp, params)


def detect_board(spec: BoardSpec, image: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Corner ids (n,), sub-pixel positions (n, 2) px and the number of ArUco markers seen.
    No board: empty arrays."""
    import cv2  # lazy: cv2 (~0.2 s), only when a board is drawn or found

    img = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    if img.dtype != np.uint8:
        img = cv2.convertScaleAbs(img, alpha=255.0 / max(float(img.max()), 1.0))
    corners, ids, mcorners, mids = _detector(spec).detectBoard(img)
    n_m = 0 if mids is None else len(mids)
    if ids is None or len(ids) == 0:
        return np.zeros(0, dtype=int), np.zeros((0, 2)), n_m
    pts = corners.reshape(-1, 2).astype(np.float32)
    crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 1e-4)
    win = max(2, min(11, int(0.1 * _square_px(pts, ids.ravel(), spec))))
    pts = cv2.cornerSubPix(img, pts.reshape(-1, 1, 2), (win, win), (-1, -1), crit)
    return ids.ravel().astype(int), pts.reshape(-1, 2).astype(float), n_m


def _square_px(pts: np.ndarray, ids: np.ndarray, spec: BoardSpec) -> float:
    """A rough square size in px from neighbouring corners (for the refinement window)."""
    cols = spec.columns - 1
    pos = {int(i): p for i, p in zip(ids, pts, strict=True)}
    d = [
        float(np.linalg.norm(pos[i + 1] - pos[i]))
        for i in pos
        if (i + 1) in pos and (i + 1) % cols != 0
    ]
    return float(np.median(d)) if d else 20.0


def load_board(path: str | Path) -> BoardSpec:
    return load_model(path, BoardSpec)


def board_yaml(spec: BoardSpec) -> str:
    import yaml  # lazy: yaml, only when the file is written

    head = (
        "# ChArUco calibration board (armctl stereo board). columns x rows squares, the order\n"
        "# of OpenCV's CharucoBoard size; sizes in mm as printed (check with a ruler).\n"
    )
    return head + yaml.safe_dump(spec.model_dump(), sort_keys=False)
