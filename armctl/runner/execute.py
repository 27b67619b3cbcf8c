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

import contextlib
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from armctl.errors import ArmctlError, InputError
from armctl.runner.result import RunResult
from armctl.runner.setup import (  # default_out_path: also imported from here (goto)
    DEFAULT_RUNS_DIR,
    _candidates,
    backend_options,
    default_out_path,  # noqa: F401
    default_tracker,
    free_out_path,
)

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


def _check_out(out: Path, force: bool, cameras: bool = False) -> Path:
    """The log path (and, with cameras, its frame folder) follows armctl.outputs' rule."""
    from armctl.outputs import check_output

    check_output(out, "--out", force=force, suffix=".mcap")
    frames = out.with_suffix("") / "cameras"
    if cameras and not force and frames.exists():
        raise InputError(
            f"frame folder {frames} already exists (use --force to write into it)",
            field="--out",
        )
    return out


def compile_run(
    protocol: str | Path,
    *,
    arm: str | Path | None = None,
    rig: str | Path | None = None,
    rate_hz: float | None = None,
    time_scale: float = 1.0,
) -> Any:
    """Load and compile a protocol (the dry run's work): an ``armctl.protocol`` Compiled."""
    from armctl.protocol import compile_protocol, load_protocol

    proto = load_protocol(protocol)
    return compile_protocol(proto, arm_path=arm, rate_hz=rate_hz, time_scale=time_scale, rig=rig)


def _make_observers(opts: RunOptions, tracker: str, cameras: CameraSetup) -> list[Any]:
    observers: list[Any] = []
    if cameras.enabled:
        try:
            from armctl.cameras import make_observer
        except ImportError as e:
            raise InputError(
                f"cameras are not available in this build ({e})", field="--cameras"
            ) from None
        obs = make_observer(cameras.backend, cameras.config, dict(cameras.options))
        if obs is not None:
            observers.append(obs)
            obs.true_arm_path = opts.true_arm
    try:
        _add_stereo(observers, opts, tracker)
        _add_tracker(observers, opts, tracker)
    except BaseException:
        for obs in observers:  # a camera observer made above may hold devices
            with contextlib.suppress(Exception):
                obs.stop()
        raise
    return observers


def _add_stereo(observers: list[Any], opts: RunOptions, tracker: str) -> None:
    """``--stereo FILE``: log its calibrations; with ``--tracker stereo`` also measure the
    markers live from the cameras' frames (armctl.vision.live)."""
    if opts.stereo is None:
        if tracker == "stereo":
            raise InputError("--tracker stereo needs --stereo stereo.yaml", field="--stereo")
        return
    cams = next((o for o in observers if hasattr(o, "frame_listeners")), None)
    if cams is None:
        raise InputError("--stereo needs cameras (--cameras fake|basler)", field="--stereo")
    from armctl.vision.live import StereoLiveTracker

    live = StereoLiveTracker(opts.stereo, live=tracker == "stereo")
    live.attach(cams)
    observers.append(live)


def _add_tracker(observers: list[Any], opts: RunOptions, tracker: str) -> None:
    from armctl.trackers import make_tracker

    if tracker == "stereo":
        return  # added by _add_stereo
    if tracker != "none":
        obs = make_tracker(tracker, opts.true_arm)
        if obs is not None:
            observers.append(obs)
    elif opts.true_arm is not None:
        raise InputError("--true-arm needs --tracker fake", field="--true-arm")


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
    from armctl.hal.registry import backend_class, create_backend
    from armctl.protocol.cameras import resolve_cameras

    backend_class(opts.backend)  # "unknown backend" before any rule about backends
    if opts.time_scale is None or not float(opts.time_scale) > 0:
        raise InputError(f"must be above 0, got {opts.time_scale!r}", field="--time-scale")
    if float(opts.time_scale) < 1 and opts.backend != "fake":
        raise InputError(
            f"--time-scale {opts.time_scale:g} speeds the protocol up: only allowed on the fake "
            f"backend, not {opts.backend!r} (real regulators and the slew limits run in real time)",
            field="--time-scale",
        )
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
    _check_out(out, opts.force, cameras.enabled)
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
    observers = _make_observers(opts, c.tracker, c.cameras)  # last: cameras may hold devices
    if any(s.kind == "goto" for s in c.compiled.schedule.segments):  # closed loop: live segments
        from armctl.control.steps import attach_loops

        try:
            observers += attach_loops(c.compiled, observers, float(opts.time_scale))
        except BaseException:
            for obs in observers:
                with contextlib.suppress(Exception):
                    obs.stop()
            raise
    return PreparedRun(
        c.compiled, c.backend, observers, c.out, opts, c.backend_options, c.tracker, c.cameras
    )


def open_log_writer(out: Path, given: bool, force: bool = False) -> tuple[Any, Path]:
    """(LogWriter, its path). A given ``--out`` follows the output rule (``force``); a default
    name that another run created meanwhile (same millisecond) moves on to ``-2``, ``-3``..."""
    from armctl.log.writer import LogWriter

    if given:
        return LogWriter(out, force=force), out
    for path in _candidates(out):
        if os.path.lexists(path):
            continue
        try:
            return LogWriter(path), path
        except InputError:
            if os.path.lexists(path):  # taken between the check and the exclusive create
                continue
            raise
    raise InputError(f"no free log name like {out} (999 taken)", field="--out")


def _rig_text(rig: Any) -> tuple[str, bytes] | None:
    src = str(getattr(rig, "source", "") or "")
    if src and src != "built-in" and Path(src).is_file():
        return Path(src).name, Path(src).read_bytes()
    with contextlib.suppress(Exception):
        from importlib import resources

        from armctl.hal.rig import BUILTIN_RIG

        return BUILTIN_RIG, resources.files("armctl").joinpath("data", BUILTIN_RIG).read_bytes()
    return None


def start_prepared(prep: PreparedRun) -> RunResult:
    """Open the log, attach the run's files and run (the safe state is run_schedule's)."""
    from armctl import __version__
    from armctl.runner.engine import run_schedule

    opts = prep.options
    compiled = prep.compiled
    schedule = compiled.schedule
    try:
        log, prep.out = open_log_writer(prep.out, bool(opts.out), opts.force)
    except (OSError, ArmctlError) as e:
        for obs in prep.observers:
            with contextlib.suppress(Exception):
                obs.stop()
        if isinstance(e, ArmctlError):
            raise
        raise InputError(f"cannot write {prep.out}: {e.strerror or e}", field="--out") from None
    run_dir = prep.out.with_suffix("")
    try:
        proto = compiled.protocol
        log.attach(
            f"protocol/{Path(proto.path).name}", proto.text.encode("utf-8"), "application/yaml"
        )
        rig = _rig_text(compiled.rig)
        if rig is not None:
            log.attach(f"rig/{rig[0]}", rig[1], "application/yaml")
        cam_cfg = prep.cameras.config if prep.cameras and prep.cameras.enabled else None
        if cam_cfg is not None and cam_cfg.is_file():
            log.attach(f"cameras/{cam_cfg.name}", cam_cfg.read_bytes(), "application/yaml")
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
            "run_dir": str(run_dir),
            "command_line": " ".join(opts.command_line or sys.argv),
            "compile_warnings": list(getattr(compiled, "warnings", []) or []),
            "armctl": __version__,
        }
        if schedule.meta.get("metadata"):
            meta["protocol_metadata"] = schedule.meta["metadata"]
    except BaseException as e:
        log.close({"exit_code": "1", "reason": f"setup failed before any motion: {e}"})
        with contextlib.suppress(Exception):
            prep.backend.close()
        raise
    try:
        result = run_schedule(
            schedule,
            prep.backend,
            arm=compiled.arm,
            log=log,
            observers=prep.observers,
            run_dir=run_dir,
            time_source=opts.time_source,
            progress=opts.progress,
            predict=opts.predict,
            run_meta=meta,
            install_signals=opts.install_signals,
            realtime=opts.realtime,
            options={"time_scale": float(opts.time_scale), "backend": opts.backend},
        )
    except InputError:
        # nothing moved (e.g. the serial port does not exist): no log of a run that never was
        with contextlib.suppress(OSError):
            prep.out.unlink()
        raise
    result.log_path = str(prep.out)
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
