"""Every registered backend, camera and tracker matches the Protocol the runner checks it
against (issue 23: seams declared, not probed), parametrised over the registries."""

from __future__ import annotations

import inspect

import pytest

from armctl.cameras.base import CameraDevice
from armctl.cameras.registry import REGISTRY as CAMERAS
from armctl.hal.base import Paced, PressureBackend
from armctl.hal.registry import REGISTRY as BACKENDS
from armctl.hal.rig import load_rig
from armctl.runner.observers import MarkerSource, Observer
from armctl.trackers import REGISTRY as TRACKERS
from armctl.trackers import FrameTrackerFactory


def _backend(name: str):
    cls = BACKENDS.load(name)
    port = None if name == "fake" else "loop://"  # built, never opened: nothing is sent
    return cls(load_rig(None), port) if port else cls(load_rig(None))


@pytest.mark.parametrize("name", BACKENDS.names())
def test_every_backend_is_a_pressure_backend(name):
    be = _backend(name)
    assert isinstance(be, PressureBackend)
    assert be.n_channels == 6 and be.name == name
    assert isinstance(be, Paced) == (name == "itv0030")  # serial links are paced, the sim not


@pytest.mark.parametrize("name", CAMERAS.names())
def test_every_camera_backend_makes_camera_devices(name):
    if name == "fake":
        from armctl.cameras.config import load_camera_config

        devs = CAMERAS.load(name)().create(load_camera_config(None, {}).resolved())
        assert len(devs) == 2 and all(isinstance(d, CameraDevice) for d in devs)
        return
    # hardware (no device here): the class the factory opens defines every method
    from armctl.cameras import basler

    methods = [m for m, v in vars(CameraDevice).items() if inspect.isfunction(v)
               and not m.startswith("_")]
    assert len(methods) == 9
    assert all(inspect.isfunction(getattr(basler.BaslerCamera, m, None)) for m in methods)


@pytest.mark.parametrize("name", TRACKERS.names())
def test_every_tracker_is_an_observer_or_made_from_frames(name):
    factory = TRACKERS.load(name)
    if isinstance(factory, FrameTrackerFactory):  # stereo: needs --stereo and the cameras
        from armctl.errors import InputError

        with pytest.raises(InputError, match="--stereo"):
            factory()
        return
    tracker = factory(true_arm_path=None)
    assert isinstance(tracker, Observer) and isinstance(tracker, MarkerSource)
