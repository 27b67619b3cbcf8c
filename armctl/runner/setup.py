"""What ``armctl run`` and ``armctl replay`` set up the same way: the default log path, the
default tracker, the fake rig's simulation speed, and the live steps a protocol may hold."""

from __future__ import annotations

import os
import re
import time
from collections.abc import Iterator
from pathlib import Path

from armctl.errors import InputError
from armctl.plugins import Registry
from armctl.trackers import REGISTRY, check_kind

DEFAULT_RUNS_DIR = Path("runs")

#: Segment kinds whose command comes from a live controller (``Segment.live``), by the
#: function that gives a compiled protocol's segments of that kind their controllers:
#: ``attach(compiled, observers, time_scale) -> observers to add`` (replacing
#: ``compiled.schedule``). Extendable through the entry point group ``armctl.live_steps``.
LIVE_STEPS = Registry(
    "armctl.live_steps",
    {"goto": "armctl.control.steps:attach_loops"},
    what="live step",
    field="steps",
)


def slug(text: str) -> str:
    """A file-name-safe form of a protocol name."""
    s = re.sub(r"[^A-Za-z0-9._-]+", "-", text.strip()).strip("-.")
    return s[:60] or "run"


def default_out_path(name: str, runs_dir: str | Path = DEFAULT_RUNS_DIR) -> Path:
    """``runs/<UTC time to the millisecond>-<name>.mcap`` (see free_out_path)."""
    now_ms = time.time_ns() // 1_000_000
    stamp = time.strftime("%Y%m%dT%H%M%S", time.gmtime(now_ms // 1000)) + f".{now_ms % 1000:03d}Z"
    return Path(runs_dir) / f"{stamp}-{slug(name)}.mcap"


def free_out_path(name: str, runs_dir: str | Path = DEFAULT_RUNS_DIR) -> Path:
    """:func:`default_out_path`, or with ``-2``, ``-3``, ... appended if that name is taken.
    The log writer creates it exclusively (O_EXCL); a name another process takes in between
    is retried by :func:`armctl.runner.session.open_log_writer`."""
    base = default_out_path(name, runs_dir)
    for path in _candidates(base):
        if not os.path.lexists(path):
            return path
    raise InputError(f"no free log name like {base} (999 taken)", field="--out")


def _candidates(base: Path) -> Iterator[Path]:
    yield base
    for k in range(2, 1000):
        yield base.with_name(f"{base.stem}-{k}{base.suffix}")


def default_tracker(tracker: str | None, backend: str) -> str:
    """The tracker of a run or replay: ``tracker`` if given (checked, InputError), else
    ``fake`` on the fake backend (when this build has it) and ``none`` on hardware."""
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
