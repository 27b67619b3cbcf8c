"""Camera backends by name, imported lazily (pypylon only loads for ``basler``), extendable
through the entry point group ``armctl.cameras`` (:mod:`armctl.plugins`).

A registered name resolves to a factory returning a :class:`CameraBackend`: an object with
``list_devices()`` and ``create(cameras)`` (one device per configured camera, in order).
:class:`SerialMatched` builds the usual kind: devices found on a bus, matched to the
configured cameras by serial number, else in order of serial.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol

from armctl.cameras.base import CameraDevice, CameraError, DeviceInfo
from armctl.cameras.config import CamerasConfig
from armctl.errors import InputError
from armctl.plugins import Registry

CAMERA_BACKENDS: dict[str, str] = {
    "fake": "armctl.cameras.registry:fake_backend",
    "basler": "armctl.cameras.registry:basler_backend",
}
REGISTRY = Registry("armctl.cameras", CAMERA_BACKENDS, what="camera backend", field="--cameras")


class CameraBackend(Protocol):
    def list_devices(self) -> list[DeviceInfo]: ...

    def create(self, cameras: list[Any]) -> list[CameraDevice]: ...


def camera_kinds() -> tuple[str, ...]:
    """``none`` and every camera backend name (built-in and plugins): the one list."""
    return ("none", *REGISTRY.names())


def check_camera_kind(kind: str | None) -> str:
    """The normalised camera kind (``None`` -> ``none``); InputError (``--cameras``) if it
    is not one of :func:`camera_kinds`."""
    k = (kind or "none").strip().lower()
    if k not in camera_kinds():
        raise InputError(
            f"unknown camera backend {kind!r} (choose from: {', '.join(camera_kinds())})",
            field="--cameras",
        )
    return k


class SerialMatched:
    """Devices found by ``list_devices``, opened with ``open_device(camera, device_info)``."""

    def __init__(
        self,
        name: str,
        list_devices: Callable[[], list[DeviceInfo]],
        open_device: Callable[[Any, DeviceInfo], CameraDevice],
    ) -> None:
        self.name = name
        self.list_devices = list_devices
        self.open_device = open_device

    def create(self, cams: list[Any]) -> list[CameraDevice]:
        found = self.list_devices()
        by_serial = {d.serial: d for d in found}
        taken = {c.serial for c in cams if c.serial}
        free = [d for d in found if d.serial not in taken]
        out: list[CameraDevice] = []
        try:
            for c in cams:
                if c.serial:
                    dev = by_serial.get(c.serial)
                    if dev is None:
                        raise CameraError(
                            f"camera {c.name}: no {self.name} camera with serial {c.serial} "
                            f"(connected: {', '.join(by_serial) or 'none'})"
                        )
                else:
                    if not free:
                        raise CameraError(
                            f"camera {c.name}: not enough {self.name} cameras connected "
                            f"({len(found)} found, {len(cams)} configured)"
                        )
                    dev = free.pop(0)
                out.append(self.open_device(c, dev))
        except BaseException:
            for d in out:  # release what was built (a device may hold a claim)
                d.close()
            raise
        return out


class _Fake:
    """The synthetic cameras: one per configured camera, no bus."""

    def __init__(self) -> None:
        from armctl.cameras import fake  # lazy: registry: a camera backend is imported when chosen

        self._fake = fake
        self.list_devices = fake.list_devices

    def create(self, cams: list[Any]) -> list[CameraDevice]:
        return [self._fake.FakeCamera(c, i, len(cams)) for i, c in enumerate(cams)]


def fake_backend() -> CameraBackend:
    return _Fake()


def basler_backend() -> CameraBackend:
    from armctl.cameras import basler  # lazy: registry: pypylon only when Basler cameras are chosen

    return SerialMatched("basler", basler.list_devices, basler.BaslerCamera)


def backend(name: str) -> CameraBackend:
    """The camera backend ``name``. InputError if unknown."""
    return REGISTRY.load(name)()


def list_devices(name: str) -> list[DeviceInfo]:
    return backend(name).list_devices()


def create_cameras(name: str, cfg: CamerasConfig) -> list[CameraDevice]:
    """One device per configured camera (see :class:`SerialMatched` for real buses)."""
    return backend(name).create(cfg.resolved())
