"""What a camera backend looks like, and the frame it hands over.

A backend (:class:`CameraDevice`) is driven by one grab thread per camera (see
:mod:`armctl.cameras.observer`); nothing here runs on the control loop. ``grab`` returns the
next frame or None on timeout and raises :class:`CameraLost` when the device is gone.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from armctl.errors import ArmctlError


class CameraError(ArmctlError):
    """A camera could not be found, opened or configured (exit 1, nothing moved)."""


class CameraLost(CameraError):
    """A camera disappeared during acquisition."""


@dataclass(slots=True)
class Frame:
    image: np.ndarray  # (h, w) or (h, w, 3); uint8 or uint16
    t_receive_ns: int  # host monotonic ns when the grab returned
    block_id: int | None  # device frame counter (Basler BlockID); None if unknown
    device_ticks: int | None  # device timestamp of exposure start; None if the device has none
    extra: dict[str, Any] = field(default_factory=dict)


@dataclass(slots=True)
class DeviceInfo:
    serial: str
    model: str
    vendor: str
    backend: str
    name: str = ""  # user-defined name on the device, if any
    extra: dict[str, str] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return {
            "serial": self.serial,
            "model": self.model,
            "vendor": self.vendor,
            "backend": self.backend,
            "name": self.name,
            "extra": dict(self.extra),
        }


@runtime_checkable
class CameraDevice(Protocol):
    info: DeviceInfo
    tick_hz: float | None  # device timestamp ticks per second (None: no device timestamps)

    def open(self) -> None:
        """Connect and apply the configuration (exposure, gain, size, pixel format)."""

    def start(self, trigger: str, fps: float) -> None:
        """Start acquisition: ``"software"`` (one frame per :meth:`trigger`) or ``"free_run"``."""

    def trigger(self) -> int:
        """Fire one software trigger; returns the host monotonic ns just after it was issued."""

    def grab(self, timeout_s: float) -> Frame | None:
        """The next frame, None on timeout; raises CameraLost if the device is gone."""

    def latch(self) -> tuple[int, int] | None:
        """(device ticks, host monotonic ns) sampled together, or None if unsupported."""

    def check(self) -> None:
        """Raise CameraLost if the device is gone (called about 4 times a second when idle)."""

    def settings(self) -> dict[str, Any]:
        """Values actually in effect: exposure_us, gain_db, width, height, pixel_format."""

    def stop(self) -> None:
        """Stop acquisition. Never raises."""

    def close(self) -> None:
        """Release the device. Never raises."""


@runtime_checkable
class FrameSource(Protocol):
    """A run's camera observer seen from what measures its frames (the stereo tracker):
    the resolved camera configuration and the listeners called with every frame."""

    config: Any  # armctl.cameras.config.CameraConfig
    frame_listeners: list[Any]  # fn(...) called on the observer's pairing thread


@runtime_checkable
class FilmsScene(Protocol):
    """A simulated camera (the fake backend) that draws the marker points ``scene()`` returns:
    the camera observer hands it the true arm's points of the moment."""

    scene: Any  # Callable[[], np.ndarray | None] | None
