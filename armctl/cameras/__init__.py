"""Cameras: fake and Basler backends streaming frames and their metadata into a run's log.

    from armctl.cameras import make_observer
    obs = make_observer("fake", "cameras.yaml", {"trigger": "free_run"})  # an Observer, or None
    run_schedule(..., observers=[obs])

Backends (lazy, so pypylon only loads for ``basler``): ``fake`` (synthetic, deterministic)
and ``basler`` (pypylon; ``pip install 'armctl[basler]'``), and plugins
(:mod:`armctl.cameras.registry`). See docs/cameras.md.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from armctl.cameras.observer import CameraObserver


def make_observer(
    kind: str | None,
    config_path: str | Path | None = None,
    options: dict[str, str] | None = None,
) -> CameraObserver | None:
    """The camera observer for ``armctl run --cameras KIND`` (None for ``none``).

    Validates the configuration (InputError, exit 2, before anything moves) and finds the
    devices (CameraError, exit 1, if a configured camera is not connected); the devices are
    opened by ``Observer.start``.
    """
    # lazy: the camera registry imports numpy; import armctl.cameras stays light
    from armctl.cameras.registry import check_camera_kind
    from armctl.errors import InputError

    kind = check_camera_kind(kind)
    if kind == "none":
        if config_path is not None or options:
            raise InputError(
                "--camera-config/--camera-opt given but --cameras is none", field="--cameras"
            )
        return None
    # lazy: the camera config (yaml, numpy), only when cameras are made
    from armctl.cameras.config import load_camera_config
    from armctl.cameras.observer import CameraObserver
    from armctl.cameras.registry import create_cameras

    cfg = load_camera_config(config_path, options)
    devices = create_cameras(kind, cfg)
    return CameraObserver(kind, cfg, devices)


__all__ = ["make_observer"]
