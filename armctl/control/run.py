"""``goto``: put the tip at a target with measured markers in the loop (what ``armctl goto`` calls).

    from armctl.control import goto
    res = goto([-20, 10, 150], out="runs/goto.mcap", tolerance_mm=0.5)
    res.exit_code, res.converged, res.final_error_mm, res.to_dict()

Everything is validated before anything moves (target, options, arm, rig, backend, tracker,
output path): InputError, exit 2, no log. The run itself is an ordinary run of the runner
(:func:`armctl.runner.engine.run_schedule`): one schedule segment whose command comes from a
:class:`armctl.control.loop.TipLoop`, the same log, safe state and signal handling as
``armctl run``. Exit 0: converged (or an unreachable target's nearest point); 1: the loop gave
up (iteration limit, the error stopped shrinking, timeout, the tracker lost the tip) or any
other run fault, always through the safe state; 130/143/129: a signal.
"""

from __future__ import annotations

import contextlib
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from armctl.cameras.config import load_camera_config
from armctl.cameras.registry import check_camera_kind
from armctl.control.loop import LoopOutcome, LoopSettings, TipLoop
from armctl.control.steps import loop_max_step_kpa
from armctl.errors import EXIT_OK, InputError
from armctl.hal.registry import create_backend
from armctl.hal.rig import load_rig
from armctl.model import load_arm
from armctl.outputs import check_output
from armctl.protocol.cameras import CameraSetup
from armctl.protocol.models import MAX_RATE_HZ
from armctl.protocol.schedule import Schedule, Segment
from armctl.runner.observers import MarkerSource
from armctl.runner.session import (
    LiveServer,
    RunSession,
    check_out,
    check_time_scale,
    make_run_observers,
    release,
    rig_file,
)
from armctl.runner.setup import default_out_path
from armctl.trackers import check_kind
from armctl.trackers import make_tracker as make_run_tracker
from armctl.version import __version__

DEFAULT_RATE_HZ = 100.0
MIN_RATE_HZ = 1.0  # the loop's sample rate, at least (the tracker runs at tens of Hz)
DEFAULT_MAX_PRESSURE_KPA = 100.0  # interlock on measured pressure (as for protocols)


@dataclass
class GotoOptions:
    """Everything ``armctl goto`` accepts (keyword arguments of :func:`goto`)."""

    tolerance_mm: float = 0.5
    max_iterations: int = 15
    tracker: str = "fake"
    true_arm: str | Path | None = None
    stereo: str | Path | None = None  # stereo.yaml (armctl stereo calibrate): --tracker stereo
    cameras: str | None = None  # the stereo tracker's cameras: fake | basler
    camera_config: str | Path | None = None
    camera_opts: dict[str, str] = field(default_factory=dict)
    backend: str = "fake"
    port: str | None = None
    backend_opts: dict[str, str] = field(default_factory=dict)
    rig: str | Path | None = None
    arm: Any = None  # a path, an Arm, or None (built-in)
    rate_hz: float = DEFAULT_RATE_HZ
    out: str | Path | None = None
    force: bool = False
    runs_dir: str | Path = "runs"
    timeout_s: float = 60.0
    hold_s: float = 0.0
    max_pressure_kpa: float | None = None  # commands stay at or below (default: calibrated)
    max_step_kpa: float = 2.0  # per sample
    max_correction_kpa: float = 10.0  # per iteration
    time_scale: float = 1.0  # < 1 speeds the fake rig up (regulators, tracker, timeouts)
    learn: str | Path | None = None  # write the learned arm file here
    ik_start_kpa: Any = None  # IK's first start (e.g. the configuration a target came from)
    install_signals: bool = True
    command_line: list[str] | None = None
    progress: Any = None  # called with the runner's ProgressInfo ~10 times a second (a bar)


@dataclass
class GotoResult:
    exit_code: int
    reason: str
    target_mm: list[float]
    outcome: LoopOutcome
    reachable_model: bool
    ik: dict[str, Any]
    run: dict[str, Any]
    log: str | None
    learned: dict[str, Any] | None = None

    @property
    def converged(self) -> bool:
        return self.outcome.converged

    @property
    def report(self):
        """The point reported: the last iteration if converged, else the best one."""
        o = self.outcome
        return o.last if o.converged else o.best

    @property
    def final_error_mm(self) -> float | None:
        r = self.report
        return None if r is None else float(r.error_norm_mm)

    def to_dict(self) -> dict[str, Any]:
        o = self.outcome
        r = self.report
        return {
            "ok": self.exit_code == EXIT_OK,
            "exit_code": self.exit_code,
            "reason": self.reason,
            "target_mm": self.target_mm,
            "tip_mm": None if r is None else r.tip_mm.tolist(),
            "pressures_kpa": None if r is None else r.command_kpa.tolist(),
            "measured_kpa": None if r is None else r.measured_kpa.tolist(),
            "open_loop_error_mm": o.open_loop_error_mm,
            "final_error_mm": self.final_error_mm,
            "iterations": o.iterations,
            "converged": o.converged,
            "reachable": bool(o.converged or (self.reachable_model and o.stopped != "nearest")),
            "stopped": o.stopped or None,
            "time_to_converge_s": o.t_converge_s,
            "errors_mm": [float(i.error_norm_mm) for i in o.history],
            "ik": self.ik,
            "log": self.log,
            "learned": self.learned,
            "run": self.run,
        }


def _number(
    v: Any,
    name: str,
    lo: float,
    *,
    lo_open: bool = True,
    integer: bool = False,
    hi: float | None = None,
):
    try:
        x = int(v) if integer else float(v)
        finite = bool(np.isfinite(float(x)))  # an int too big for a float: OverflowError
    except (TypeError, ValueError, OverflowError):
        raise InputError(f"must be a number, got {v!r}", field=name) from None
    if integer and x != v:
        raise InputError(f"must be a whole number, got {v!r}", field=name)
    bad = not finite or (x <= lo if lo_open else x < lo)
    if bad:
        raise InputError(f"must be {'above' if lo_open else 'at least'} {lo:g}, got {v!r}",
                         field=name)
    if hi is not None and x > hi:
        raise InputError(f"must be at most {hi:g}, got {v!r}", field=name)
    return x


def validate_target(target_mm: Any) -> np.ndarray:
    t = np.asarray(target_mm, dtype=float) if target_mm is not None else np.array([])
    if t.shape != (3,) or not np.isfinite(t).all():
        raise InputError("the target must be three finite numbers (X Y Z in mm)",
                         field="target_mm")
    return t


def command_box(arm: Any, max_pressure_kpa: float | None) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) every goto command stays in: the calibrated range, capped by the limit."""
    lo, hi = (np.asarray(x, dtype=float) for x in arm.pressure_range_kpa())
    if max_pressure_kpa is not None:
        if max_pressure_kpa <= float(np.max(lo)):
            raise InputError(
                f"{max_pressure_kpa:g} kPa leaves no room above the calibrated minimum",
                field="--max-pressure-kpa",
            )
        hi = np.minimum(hi, float(max_pressure_kpa))
    return lo, hi


def make_tracker(kind: str, true_arm: Any, time_scale: float) -> Any:
    """The live marker tracker: an observer with ``add_listener`` (InputError if none). The
    fake tracker's rate follows ``time_scale`` (it films the sped-up simulated arm); the
    stereo one needs cameras and a stereo file (:func:`make_observers`)."""
    k = check_kind(kind)
    if k == "none":
        raise InputError("goto needs a live marker tracker (--tracker fake|stereo)",
                         field="--tracker")
    if k == "fake":
        # lazy: the fake tracker's true arm pulls scipy, only with --tracker fake
        from armctl.sim.tracker import FakeTracker
        from armctl.sim.truearm import load_true_arm

        ta = load_true_arm(true_arm)
        return FakeTracker(ta, rate_hz=ta.config.tracker.rate_hz / time_scale)
    tr = make_run_tracker(k, true_arm)
    if not isinstance(tr, MarkerSource):
        raise InputError(f"tracker {k!r} does not deliver live markers to a closed loop",
                         field="--tracker")
    return tr


def camera_setup(opts: GotoOptions) -> Any:
    """The cameras of a goto (``--cameras``, ``--camera-config``, ``--camera-opt``), checked
    as ``armctl run`` checks them (nothing opened)."""
    kind = check_camera_kind(opts.cameras or "none")
    cfg = None if opts.camera_config is None else Path(opts.camera_config)
    options = {str(k): str(v) for k, v in (opts.camera_opts or {}).items()}
    if kind == "none":
        if cfg is not None or options:
            raise InputError("--camera-config/--camera-opt need --cameras fake|basler",
                             field="--cameras")
        return CameraSetup()
    load_camera_config(cfg, options)
    return CameraSetup(kind, cfg, options, {"backend": "command line"})


def make_observers(opts: GotoOptions, time_scale: float, cameras: Any) -> tuple[list[Any], Any]:
    """(the run's observers before the loop, the tracker among them). The stereo tracker
    comes with its camera observer (as in ``armctl run``: :mod:`armctl.runner.session`)."""
    k = check_kind(opts.tracker)
    if k != "stereo":
        if cameras.enabled or opts.stereo is not None:
            raise InputError("--cameras and --stereo go with --tracker stereo in goto",
                             field="--cameras" if cameras.enabled else "--stereo")
        tracker = make_tracker(k, opts.true_arm, time_scale)
        return [tracker], tracker
    observers = make_run_observers(cameras, k, true_arm=opts.true_arm, stereo=opts.stereo)
    return observers, next(o for o in observers if isinstance(o, MarkerSource))


def _load_arm(arm: Any) -> Any:
    if arm is not None and not isinstance(arm, (str, Path)):
        return arm
    return load_arm(arm)


@dataclass
class Prepared:
    arm: Any
    rig: Any
    backend: Any
    tracker: Any
    loop: TipLoop
    observers: list[Any]
    schedule: Any
    out: Path
    ik: Any
    opts: GotoOptions
    bopts: dict[str, str]


def max_step_from(opts: GotoOptions, rig: Any) -> tuple[float, float]:
    """(the loop's per-sample step, the slew limit in force): ``--max-step-kpa`` held to the
    rig file's ``default_max_slew_kpa_s`` at ``--rate`` (and ``--time-scale``, judged at
    protocol timing as for a protocol; :func:`armctl.control.steps.loop_max_step_kpa`)."""
    slew = float(rig.default_max_slew_kpa_s)
    step = loop_max_step_kpa(
        float(opts.max_step_kpa),
        max_slew_kpa_s=slew,
        rate_hz=float(opts.rate_hz),
        time_scale=float(opts.time_scale),
    )
    return step, slew


def settings_from(opts: GotoOptions, max_step_kpa: float | None = None) -> LoopSettings:
    """The loop's settings; ``max_step_kpa``: the step in force (:func:`max_step_from`),
    else ``opts.max_step_kpa`` as given."""
    return LoopSettings(
        tolerance_mm=opts.tolerance_mm,
        max_iterations=opts.max_iterations,
        max_step_kpa=opts.max_step_kpa if max_step_kpa is None else max_step_kpa,
        max_correction_kpa=opts.max_correction_kpa,
        hold_s=opts.hold_s,
    )


def prepare(target_mm: Any, opts: GotoOptions) -> Prepared:
    """Validate everything and build the run; InputError (nothing opened) on any problem."""
    target = validate_target(target_mm)
    _number(opts.tolerance_mm, "--tolerance-mm", 0.0)
    _number(opts.max_iterations, "--max-iterations", 1, lo_open=False, integer=True)
    # a loop rate a run can keep (a protocol's limits): 1e300 Hz never ended, 1e-300 Hz raised
    _number(opts.rate_hz, "--rate", MIN_RATE_HZ, lo_open=False, hi=MAX_RATE_HZ)
    _number(opts.timeout_s, "--timeout-s", 0.0)
    _number(opts.hold_s, "--hold-s", 0.0, lo_open=False)
    _number(opts.max_step_kpa, "--max-step-kpa", 0.0)
    _number(opts.max_correction_kpa, "--max-correction-kpa", 0.0)
    ts = check_time_scale(_number(opts.time_scale, "--time-scale", 0.0), opts.backend)
    if opts.max_pressure_kpa is not None:
        _number(opts.max_pressure_kpa, "--max-pressure-kpa", 0.0)
    arm = _load_arm(opts.arm)
    rig = load_rig(opts.rig, n_channels=arm.n_chambers)
    lo, hi = command_box(arm, opts.max_pressure_kpa)
    step, slew = max_step_from(opts, rig)
    interlock = np.minimum(np.asarray(rig.max_kpa(), float)[: arm.n_chambers],
                           DEFAULT_MAX_PRESSURE_KPA)
    if np.any(hi > interlock):
        raise InputError(
            f"commands up to {float(np.max(hi)):g} kPa would exceed the interlock limit "
            f"{float(np.min(interlock)):g} kPa of the rig", field="--max-pressure-kpa")
    cameras = camera_setup(opts)
    out = Path(opts.out) if opts.out else default_out_path("goto", opts.runs_dir)
    check_out(out, opts.force, cameras.enabled)
    if opts.learn is not None:
        check_output(opts.learn, "--learn", force=opts.force, suffix=(".yaml", ".yml"))
    ik = arm.reach(target, tol_mm=min(0.01, 0.1 * float(opts.tolerance_mm)),
                   initial_kpa=opts.ik_start_kpa)
    bopts = {str(k): str(v) for k, v in (opts.backend_opts or {}).items()}
    if opts.backend == "fake" and "time_scale" not in bopts and ts != 1:
        bopts["time_scale"] = repr(1.0 / ts)
    observers, tracker = make_observers(opts, ts, cameras)  # last: cameras may hold devices
    loop = TipLoop(
        arm, target, ik.pressures_kpa, lo, hi,
        settings=settings_from(opts, step), reachable=ik.reachable,
        ik_residual_mm=float(ik.residual_mm), rate_hz=float(opts.rate_hz), time_scale=ts,
        label=f"goto {' '.join(f'{v:g}' for v in target)}",
    )
    try:
        tracker.add_listener(loop.on_markers)
        backend = create_backend(opts.backend, rig=rig, port=opts.port, options=bopts,
                                 n_channels=arm.n_chambers)
    except BaseException:
        release(observers)
        raise
    n = max(1, int(round((opts.timeout_s + opts.hold_s) * ts * opts.rate_hz)))  # timeout
    zeros = np.zeros(arm.n_chambers)
    seg = Segment(step_index=0, kind="goto", label=loop.label, start_kpa=zeros,
                  end_kpa=loop.start_kpa, n_samples=n,
                  tags={"target_mm": target.tolist()}, live=loop)
    schedule = Schedule(
        name="goto", rate_hz=float(opts.rate_hz), n_channels=arm.n_chambers, segments=(seg,),
        max_pressure_kpa=interlock, max_slew_kpa_s=slew,
        meta={
            "protocol": "goto",
            "steps": [{"index": 0, "kind": "goto", "label": loop.label}],
            # the rig's default slew limit is in force (a replay of the log is checked on it)
            "limits": {"max_slew_kpa_s": slew, "max_slew_from": "rig", "max_step_kpa": None},
        },
    )
    return Prepared(arm, rig, backend, tracker, loop, [*observers, loop], schedule, out, ik,
                    opts, bopts)


def run_prepared(prep: Prepared, live: LiveServer | None = None) -> GotoResult:
    """Run a prepared goto (the safe state is the runner's) and report."""
    opts = prep.opts
    with RunSession(prep.out, given=opts.out is not None, force=opts.force,
                    backend=prep.backend, observers=prep.observers, live=live) as session:
        prep.out = session.out
        rig = rig_file(prep.rig)
        if rig is not None:
            session.attach(f"rig/{rig[0]}", rig[1])
        meta = {
            "command": "goto",
            "target_mm": ",".join(f"{v:g}" for v in prep.loop.target),
            "tolerance_mm": float(opts.tolerance_mm),
            "max_iterations": int(opts.max_iterations),
            "loop_step_kpa": float(prep.loop.s.max_step_kpa),  # per sample, within the slew limit
            "tracker": getattr(prep.tracker, "name", "?"),
            "time_scale": float(opts.time_scale),
            "backend_options": prep.bopts,
            "out": str(prep.out),
            "command_line": " ".join(opts.command_line or sys.argv),
            "armctl": __version__,
        }
        result = session.run(
            prep.schedule, arm=prep.arm, run_meta=meta, install_signals=opts.install_signals,
            progress=opts.progress,
            options={"time_scale": float(opts.time_scale), "backend": opts.backend},
        )
    outcome = prep.loop.outcome
    code, reason = result.exit_code, result.reason
    learned = None
    if opts.learn is not None and outcome.history:
        from armctl.control.learn import learn_arm  # lazy: the calibration fit, only with --learn

        learned = learn_arm(prep.arm, prep.loop.observations, opts.learn, force=opts.force)
    run = result.to_dict()
    run = {k: run[k] for k in ("samples", "missed", "duration_s", "rate_hz", "vented",
                              "signal", "lateness_ns", "extra")}
    return GotoResult(
        exit_code=code, reason=reason, target_mm=prep.loop.target.tolist(), outcome=outcome,
        reachable_model=bool(prep.ik.reachable), ik=prep.ik.to_dict(), run=run,
        log=str(prep.out), learned=learned,
    )


def goto(target_mm: Any, **options: Any) -> GotoResult:
    """Validate, run and log one closed-loop goto; keywords are :class:`GotoOptions` fields."""
    known = set(GotoOptions.__dataclass_fields__)
    unknown = set(options) - known
    if unknown:
        raise TypeError(f"goto: unknown option(s) {', '.join(sorted(unknown))}")
    opts = GotoOptions(**options)
    prep = prepare(target_mm, opts)
    try:
        return run_prepared(prep)
    finally:
        with contextlib.suppress(Exception):
            prep.backend.close()

