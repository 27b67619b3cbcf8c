"""Marker trackers by name (``armctl run/replay --tracker NAME``), imported lazily, extendable
through the entry point group ``armctl.trackers`` (:mod:`armctl.plugins`).

A name resolves to a factory ``factory(true_arm_path=None) -> Observer`` (an observer of the
run, :mod:`armctl.runner.observers`, that logs ``/markers/measured``). Adding a tracker is one
line in :data:`TRACKERS`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from armctl.plugins import Registry

TRACKERS: dict[str, str] = {
    "fake": "armctl.sim.tracker:create_fake_tracker",
    "stereo": "armctl.vision.live:create_stereo_tracker",
}
REGISTRY = Registry("armctl.trackers", TRACKERS, what="tracker", field="--tracker")


def tracker_kinds() -> tuple[str, ...]:
    """``none`` and every tracker name (built-in and plugins)."""
    return ("none", *REGISTRY.names())


def check_kind(kind: str) -> str:
    """The normalised tracker name; InputError (``--tracker``) if unknown."""
    from armctl.errors import InputError

    k = (kind or "none").strip().lower()
    if k != "none" and k not in REGISTRY:
        raise InputError(
            f"unknown tracker {kind!r} (choose from {', '.join(tracker_kinds())})",
            field="--tracker",
        )
    return k


def make_tracker(kind: str, true_arm_path: str | Path | None = None) -> Any:
    """The observer for ``--tracker KIND`` (``none`` -> None). InputError if unknown."""
    k = check_kind(kind)
    if k == "none":
        return None
    return REGISTRY.load(k)(true_arm_path=true_arm_path)
