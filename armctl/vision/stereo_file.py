"""``stereo.yaml``: everything a stereo calibration found, and the cameras it is valid for.

Conventions (OpenCV's): camera 1 relative to camera 0 is ``x1 = R @ x0 + T`` (mm);
``arm_from_camera0`` (4x4 row-major) takes camera-0 coordinates to the arm's base frame
(identity when no registration view was given: markers are then in camera 0's frame).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from armctl.vision.board import BoardSpec
from armctl.vision.camera import CameraModel
from armctl.yamlio import load_model


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class CameraCal(_Strict):
    name: str
    serial: str = ""
    K: list[float] = Field(min_length=9, max_length=9)
    D: list[float] = Field(min_length=4, max_length=14)
    rms_px: float | None = None


class ViewResult(_Strict):
    view: str
    rms_px: list[float | None]
    corners: list[int]
    # SHA-256 of the view's pixels (armctl.vision.calibrate.view_digest), so that
    # ``stereo check`` can tell held-out views from the calibration's own; None in files
    # written before it was recorded
    sha256: str | None = Field(None, pattern="^[0-9a-f]{64}$")


class StereoFile(_Strict):
    format: str = Field("armctl-stereo-1", pattern="^armctl-stereo-1$")
    image_size: list[int] = Field(min_length=2, max_length=2)
    board: BoardSpec | None = None
    cameras: list[CameraCal] = Field(min_length=2, max_length=2)
    R: list[float] = Field(min_length=9, max_length=9)
    T_mm: list[float] = Field(min_length=3, max_length=3)
    baseline_mm: float | None = None
    arm_from_camera0: list[float] = Field(
        default_factory=lambda: np.eye(4).ravel().tolist(), min_length=16, max_length=16
    )
    rms_px: float | None = None
    views: list[ViewResult] = Field(default_factory=list)
    views_without_board: list[str] = Field(default_factory=list)

    def models(self) -> list[CameraModel]:
        """The two cameras as CameraModels in camera 0's frame."""
        w, h = self.image_size
        c0, c1 = self.cameras
        return [
            CameraModel(w, h, np.array(c0.K), np.array(c0.D), name=c0.name, serial=c0.serial),
            CameraModel(
                w,
                h,
                np.array(c1.K),
                np.array(c1.D),
                np.array(self.R).reshape(3, 3),
                np.array(self.T_mm),
                name=c1.name,
                serial=c1.serial,
            ),
        ]

    def arm_transform(self) -> np.ndarray:
        return np.asarray(self.arm_from_camera0, dtype=float).reshape(4, 4)


def load_stereo(path: str | Path) -> StereoFile:
    return load_model(path, StereoFile)


def stereo_yaml(sf: StereoFile) -> str:
    import yaml  # lazy: yaml, only when the file is written

    head = (
        "# Stereo calibration (armctl stereo calibrate). Camera 1 relative to camera 0:\n"
        "# x1 = R x0 + T (mm); arm_from_camera0 maps camera-0 coordinates to the arm base frame.\n"
    )
    data = sf.model_dump(mode="json")
    return head + yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=100)
