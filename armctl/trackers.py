"""Marker trackers by name (``armctl run/replay --tracker NAME``), imported lazily, extendable
through the entry point group ``armctl.trackers`` (:mod:`armctl.plugins`).

A name resolves to a factory ``factory(true_arm_path=None) -> Observer`` (an observer of the
run, :mod:`armctl.runner.observers`, that logs ``/markers/measured``). Adding a tracker is one
line in :data:`TRACKERS`. A tracker a closed loop can follow is a
:class:`armctl.runner.observers.MarkerSource`; one measuring from camera frames
(``--stereo``) is registered as a :class:`FrameTrackerFactory`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Protocol, runtime_checkable

from armctl.errors import InputError
from armctl.plugins import Registry
from armctl.runner.observers import Observer, not_an_observer

TRACKERS: dict[str, str] = {
    "fake": "armctl.sim.tracker:create_fake_tracker",
    "stereo": "armctl.vision.live:create_stereo_tracker",
}
FRAME_TRACKER = "stereo"  # the entry ``--stereo FILE`` builds from the run's cameras
REGISTRY = Registry("armctl.trackers", TRACKERS, what="tracker", field="--tracker")


def tracker_kinds() -> tuple[str, ...]:
    """``none`` and every tracker name (built-in and plugins)."""
    return ("none", *REGISTRY.names())


def check_kind(kind: str) -> str:
    """The normalised tracker name; InputError (``--tracker``) if unknown."""
    k = (kind or "none").strip().lower()
    if k != "none" and k not in REGISTRY:
        raise InputError(
            f"unknown tracker {kind!r} (choose from {', '.join(tracker_kinds())})",
            field="--tracker",
        )
    return k


@runtime_checkable
class FrameTrackerFactory(Protocol):
    """A tracker registry entry that can also measure from a run's camera frames with a
    stereo file (``--stereo``): the run builds it with the cameras, not by name alone."""

    def __call__(self, true_arm_path: str | Path | None = None) -> Any: ...

    def from_frames(self, stereo_path: str | Path, frames: Any, *, live: bool) -> Any:
        """The observer, subscribed to ``frames`` (a FrameSource); ``live=False``: it logs
        the stereo calibrations only. InputError if the file does not fit the cameras."""


def make_frame_tracker(
    stereo_path: str | Path, frames: Any, *, live: bool, kind: str = FRAME_TRACKER
) -> Any:
    """The ``--stereo`` observer of a run with cameras (``kind``'s registry entry, which must
    be a :class:`FrameTrackerFactory`)."""
    factory = REGISTRY.load(check_kind(kind))
    if not isinstance(factory, FrameTrackerFactory):
        raise InputError(f"tracker {kind!r} does not measure from camera frames",
                         field="--tracker")
    return factory.from_frames(stereo_path, frames, live=live)


def make_tracker(kind: str, true_arm_path: str | Path | None = None) -> Any:
    """The observer for ``--tracker KIND`` (``none`` -> None). InputError if unknown."""
    k = check_kind(kind)
    if k == "none":
        return None
    tracker = REGISTRY.load(k)(true_arm_path=true_arm_path)
    if not isinstance(tracker, Observer):  # a plugin's: said before anything opens
        raise InputError(f"tracker {k!r}: {not_an_observer(tracker)}", field="--tracker")
    return tracker
