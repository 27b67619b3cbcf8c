"""``execute_protocol``: a protocol file to a finished run log (what ``armctl run`` calls).

    from armctl.runner import execute_protocol
    result = execute_protocol("protocols/demo.yaml", out="runs/demo.mcap", time_scale=0.2)
    assert result.exit_code == 0, result.reason

Everything is validated before the backend is opened and before the log exists: the
protocol (schema, limits, slew, the arm's calibrated range, the regulators' range), the arm
and rig files, the backend and its options, cameras (the protocol's ``cameras:`` block merged
with the camera flags: :mod:`armctl.protocol.cameras`) and tracker, and the output path. Any
problem raises :class:`armctl.errors.InputError` (the CLI exits 2): nothing moved, no log.

``time_scale`` multiplies every duration of the protocol (0.1 runs ten times faster; limits
are checked at nominal timing). Below 1 it is refused on any backend but ``fake``; on the fake
rig the simulated regulators are sped up by the same factor (backend option ``time_scale``,
unless given) so a sped-up run behaves like the real-time one.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from armctl.errors import InputError
from armctl.hal.registry import backend_class, create_backend
from armctl.protocol.cameras import resolve_cameras
from armctl.protocol.compiler import compile_protocol
from armctl.protocol.loader import load_protocol
from armctl.runner.result import RunResult
from armctl.runner.session import (
    LiveServer,
    RunSession,
    check_out,
    check_time_scale,
    make_run_observers,
    release,
    rig_file,
)
from armctl.runner.setup import (
    DEFAULT_RUNS_DIR,
    LIVE_STEPS,
    backend_options,
    default_tracker,
    free_out_path,
)
from armctl.version import __version__

if TYPE_CHECKING:
    from armctl.hal.base import PressureBackend
    from armctl.protocol.cameras import CameraSetup


@dataclass
class RunOptions:
    """Everything ``armctl run`` accepts (field names are the keyword arguments of
    :func:`execute_protocol`)."""

    out: str | Path | None = None  # default runs/<UTC timestamp>-<protocol name>.mcap
    backend: str = "fake"
    port: str | None = None
    backend_opts: dict[str, str] = field(default_factory=dict)
    rig: str | Path | None = None
    arm: str | Path | None = None
    rate_hz: float | None = None
    time_scale: float = 1.0
    cameras: str | None = None  # None: the protocol's ``cameras:`` block, else "none"
    camera_config: str | Path | None = None
    camera_opts: dict[str, str] = field(default_factory=dict)
    tracker: str | None = None  # None: "fake" on the fake backend, "none" otherwise
    true_arm: str | Path | None = None
    stereo: str | Path | None = None  # stereo.yaml: calibrations logged; --tracker stereo
    predict: bool = True
    force: bool = False  # replace an existing --out (armctl.outputs)
    runs_dir: str | Path = DEFAULT_RUNS_DIR
    progress: Any = None  # callable(ProgressInfo), from the log thread
    time_source: Any = None  # see run_schedule
    install_signals: bool = True
    realtime: bool = False  # SCHED_FIFO for the loop and log threads (best effort)
    command_line: list[str] | None = None  # recorded in the log's "run" metadata


@dataclass
class PreparedRun:
    """A validated run, ready to start (nothing opened, no log yet)."""

    compiled: Any
    backend: PressureBackend
    observers: list[Any]
    out: Path
    options: RunOptions
    backend_options: dict[str, str]
    tracker: str
    cameras: CameraSetup | None = None  # the effective cameras (armctl.protocol.cameras)
    info: dict[str, Any] = field(default_factory=dict)


def compile_run(
    protocol: str | Path,
    *,
    arm: str | Path | None = None,
    rig: str | Path | None = None,
    rate_hz: float | None = None,
    time_scale: float = 1.0,
) -> Any:
    """Load and compile a protocol (the dry run's work): an ``armctl.protocol`` Compiled."""
    proto = load_protocol(protocol)
    return compile_protocol(proto, arm_path=arm, rate_hz=rate_hz, time_scale=time_scale, rig=rig)


def _tracker_kind(opts: RunOptions) -> str:
    return default_tracker(opts.tracker, opts.backend)


@dataclass
class CheckedRun:
    """Every option of a run checked against the compiled protocol (nothing opened)."""

    compiled: Any
    backend: Any  # built, not opened
    backend_options: dict[str, str]
    tracker: str
    cameras: CameraSetup
    out: Path  # --out, else a free default name (runs/<UTC ms>-<name>.mcap)


def check_run(protocol: str | Path, opts: RunOptions) -> CheckedRun:
    """Validate the protocol and every option, as the dry run and the run both do: the
    backend name first, then the time scale, the protocol, backend options and port,
    tracker, cameras and ``--out`` when given. InputError on any problem; nothing opens."""
    backend_class(opts.backend)  # "unknown backend" before any rule about backends
    check_time_scale(opts.time_scale, opts.backend)
    compiled = compile_run(
        protocol, arm=opts.arm, rig=opts.rig, rate_hz=opts.rate_hz, time_scale=opts.time_scale
    )
    schedule = compiled.schedule
    bopts = backend_options(opts.backend, opts.backend_opts, 1.0 / float(opts.time_scale))
    tracker = _tracker_kind(opts)
    if tracker == "none" and opts.true_arm is not None:
        raise InputError("--true-arm needs --tracker fake", field="--true-arm")
    out = Path(opts.out) if opts.out else free_out_path(schedule.name, opts.runs_dir)
    cameras = resolve_cameras(
        compiled.protocol, opts.cameras, opts.camera_config, dict(opts.camera_opts or {})
    )
    check_out(out, opts.force, cameras.enabled)
    backend = create_backend(
        opts.backend,
        rig=compiled.rig,
        port=opts.port,
        options=bopts,
        n_channels=schedule.n_channels,
    )
    return CheckedRun(compiled, backend, bopts, tracker, cameras, out)


def prepare_run(protocol: str | Path, opts: RunOptions) -> PreparedRun:
    """Validate everything; raise InputError (nothing opened, no log) on any problem."""
    c = check_run(protocol, opts)
    # last: cameras may hold devices
    observers = make_run_observers(
        c.cameras, c.tracker, true_arm=opts.true_arm, stereo=opts.stereo
    )
    kinds = {s.kind for s in c.compiled.schedule.segments} & set(LIVE_STEPS.names())
    try:
        for kind in sorted(kinds):  # live segments (closed loops) get their controllers
            observers += LIVE_STEPS.load(kind)(c.compiled, observers, float(opts.time_scale))
    except BaseException:
        release(observers)
        raise
    return PreparedRun(
        c.compiled, c.backend, observers, c.out, opts, c.backend_options, c.tracker, c.cameras
    )


def _run_meta(prep: PreparedRun) -> dict[str, Any]:
    opts, compiled = prep.options, prep.compiled
    schedule, proto = compiled.schedule, compiled.protocol
    meta: dict[str, Any] = {
        "protocol_file": str(Path(proto.path).resolve()),
        "description": schedule.meta.get("description") or "",
        "time_scale": float(opts.time_scale),
        "protocol_rate_hz": schedule.meta.get("protocol_rate_hz", schedule.rate_hz),
        "rig": str(getattr(compiled.rig, "source", "")),
        "backend_options": prep.backend_options,
        "port": opts.port or "",
        "cameras": prep.cameras.backend if prep.cameras else "none",
        "camera_setup": prep.cameras.meta() if prep.cameras else {},
        "tracker": prep.tracker,
        "out": str(prep.out),
        "run_dir": str(prep.out.with_suffix("")),
        "command_line": " ".join(opts.command_line or sys.argv),
        "compile_warnings": list(compiled.warnings or []),
        "armctl": __version__,
    }
    if schedule.meta.get("metadata"):
        meta["protocol_metadata"] = schedule.meta["metadata"]
    return meta


def start_prepared(prep: PreparedRun, live: LiveServer | None = None) -> RunResult:
    """Open the log, attach the run's files and run (the safe state is run_schedule's)."""
    opts, compiled = prep.options, prep.compiled
    with RunSession(
        prep.out, given=bool(opts.out), force=opts.force, backend=prep.backend,
        observers=prep.observers, live=live,
    ) as session:  # fmt: skip
        prep.out = session.out
        proto = compiled.protocol
        session.attach(f"protocol/{Path(proto.path).name}", proto.text.encode("utf-8"))
        rig = rig_file(compiled.rig)
        if rig is not None:
            session.attach(f"rig/{rig[0]}", rig[1])
        if prep.cameras and prep.cameras.enabled:
            session.attach_file("cameras", prep.cameras.config)
        meta = _run_meta(prep)
        result = session.run(
            compiled.schedule,
            arm=compiled.arm,
            time_source=opts.time_source,
            progress=opts.progress,
            predict=opts.predict,
            run_meta=meta,
            install_signals=opts.install_signals,
            realtime=opts.realtime,
            options={"time_scale": float(opts.time_scale), "backend": opts.backend},
        )
    result.warnings = list(meta["compile_warnings"])
    return result


def execute_protocol(protocol: str | Path, **options: Any) -> RunResult:
    """Validate, run and log ``protocol``; keyword arguments are :class:`RunOptions` fields.
    InputError before anything moves; every run-time fault is in the result's exit_code."""
    known = set(RunOptions.__dataclass_fields__)
    unknown = set(options) - known
    if unknown:
        raise TypeError(f"execute_protocol: unknown option(s) {', '.join(sorted(unknown))}")
    opts = RunOptions(**options)
    return start_prepared(prepare_run(protocol, opts))
