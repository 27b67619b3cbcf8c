"""What ``armctl run`` and ``armctl replay`` set up the same way: the default log path, the
default tracker and the fake rig's simulation speed."""

from __future__ import annotations

import re
import time
from pathlib import Path

DEFAULT_RUNS_DIR = Path("runs")


def slug(text: str) -> str:
    """A file-name-safe form of a protocol name."""
    s = re.sub(r"[^A-Za-z0-9._-]+", "-", text.strip()).strip("-.")
    return s[:60] or "run"


def default_out_path(name: str, runs_dir: str | Path = DEFAULT_RUNS_DIR) -> Path:
    """``runs/<UTC time>-<name>.mcap``."""
    stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
    return Path(runs_dir) / f"{stamp}-{slug(name)}.mcap"


def default_tracker(tracker: str | None, backend: str) -> str:
    """The tracker of a run or replay: ``tracker`` if given (checked, InputError), else
    ``fake`` on the fake backend (when this build has it) and ``none`` on hardware."""
    from armctl.trackers import REGISTRY, check_kind

    if tracker is not None:
        return check_kind(tracker)
    return "fake" if backend == "fake" and "fake" in REGISTRY else "none"


def backend_options(backend: str, options: dict[str, str] | None, sim_speed: float) -> dict:
    """The backend options with, on the fake rig, the simulation sped up by ``sim_speed``
    (``time_scale``) unless the user set it: a sped-up run or replay then behaves like the
    real-time one."""
    opts = {str(k): str(v) for k, v in (options or {}).items()}
    if backend == "fake" and "time_scale" not in opts and sim_speed != 1.0:
        opts["time_scale"] = repr(float(sim_speed))
    return opts
