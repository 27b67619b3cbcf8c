"""Camera backends by name, imported lazily (pypylon only loads for ``basler``)."""

from __future__ import annotations

import importlib

from armctl.cameras.base import CameraDevice, CameraError, DeviceInfo
from armctl.cameras.config import CamerasConfig
from armctl.errors import InputError

BACKENDS = {"fake": "armctl.cameras.fake", "basler": "armctl.cameras.basler"}


def _module(backend: str):
    if backend not in BACKENDS:
        raise InputError(
            f"unknown camera backend {backend!r} (choose from: {', '.join(BACKENDS)}, none)",
            field="--cameras",
        )
    return importlib.import_module(BACKENDS[backend])


def list_devices(backend: str) -> list[DeviceInfo]:
    return _module(backend).list_devices()


def create_cameras(backend: str, cfg: CamerasConfig) -> list[CameraDevice]:
    """One device per configured camera, matched by serial, else in order of serial."""
    mod = _module(backend)
    cams = cfg.resolved()
    if backend == "fake":
        return [mod.FakeCamera(c, i, len(cams)) for i, c in enumerate(cams)]
    found = mod.list_devices()
    by_serial = {d.serial: d for d in found}
    taken = {c.serial for c in cams if c.serial}
    free = [d for d in found if d.serial not in taken]
    out = []
    for c in cams:
        if c.serial:
            dev = by_serial.get(c.serial)
            if dev is None:
                raise CameraError(
                    f"camera {c.name}: no {backend} camera with serial {c.serial} "
                    f"(connected: {', '.join(by_serial) or 'none'})"
                )
        else:
            if not free:
                raise CameraError(
                    f"camera {c.name}: not enough {backend} cameras connected "
                    f"({len(found)} found, {len(cams)} configured)"
                )
            dev = free.pop(0)
        out.append(mod.BaslerCamera(c, dev))
    return out
