"""The fixed-rate run loop and its safe state.

    from armctl.runner.engine import run_schedule
    result = run_schedule(schedule, backend, arm=arm, log=LogWriter(path), run_dir=path.parent)

Timing: sample ``k`` is due at ``t0 + k * period`` (absolute deadlines on the monotonic
clock, so nothing drifts). A sample that starts one period or more after its deadline is
skipped and counted as missed; the schedule keeps wall time (the skipped commands are never
sent). Per sample the loop commands ``Segment.command(j)`` through ``backend.exchange``,
checks the interlock (any measured pressure above ``schedule.max_pressure_kpa``, or any
fault flag from the backend, aborts within that sample), runs settle-hold logic, fires
capture marks (observers' ``on_capture``), takes a live segment's command from its
controller (``Segment.live``: read each sample, ends the segment when done) and hands
``(sample, t, command, reading)`` to ONE log thread (:mod:`armctl.runner.logthread`), which
predicts, writes every topic and calls observers' ``on_sample``.

Safe state, on every exit path (normal end, exception, Ctrl-C, SIGTERM, SIGHUP, backend
error, interlock, observer or log fault): ``backend.vent()`` (retried once), the zero command
logged, observers stopped, the log thread drained, ``log.close(status)`` and
``backend.close()``. run_schedule owns ``backend``, ``log`` and the observers once called:
it opens the backend and always closes both; every observer is stopped, also one whose
``start()`` failed half-way or never came (they may hold devices made at set-up). The log
is a :class:`armctl.runner.observers.RunLog`, checked once before anything else.
"""

from __future__ import annotations

import contextlib
import gc
import os
import socket
import sys
import time
import traceback
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from armctl.errors import (
    EXIT_FAILED,
    EXIT_INVALID,
    EXIT_OK,
    EXIT_SIGINT,
    ArmctlError,
    BackendError,
    CommandRejected,
    InputError,
    InterlockError,
    LogWriteFailed,
    RunAborted,
)
from armctl.hal.base import Paced, PressureBackend
from armctl.model.arm import Arm
from armctl.protocol.schedule import Schedule
from armctl.runner.clock import MonotonicClock, as_clock
from armctl.runner.cursor import ScheduleCursor
from armctl.runner.heap import fix_mmap_threshold
from armctl.runner.lateness import LatenessStats
from armctl.runner.logthread import LogThread, ProgressInfo
from armctl.runner.messages import Capture, Event, Final, Kind, Sample, Step
from armctl.runner.observers import (
    Observer,
    ReportsWriteFailure,
    RunClock,
    RunContext,
    RunLog,
    not_an_observer,
)
from armctl.runner.publish import PREDICTION_RATE_HZ, Publisher, channel_names
from armctl.runner.realtime import raise_helper_threads, realtime_priority, restore_threads
from armctl.runner.result import RunResult
from armctl.runner.signals import RunInterrupted, SignalGuard
from armctl.version import __version__

SWITCH_INTERVAL_S = 0.0001  # GIL hand-over while running (the default 5 ms would wreck p99)
AUTO_REALTIME_HZ = 500.0  # from this rate the loop takes SCHED_FIFO by itself when permitted


def _check_compatible(schedule: Schedule, backend: PressureBackend, arm: Arm | None) -> None:
    n = schedule.n_channels
    if int(backend.n_channels) != n:
        raise InputError(
            f"the schedule drives {n} chambers but backend {backend.name!r} "
            f"has {backend.n_channels} channels",
            field="backend",
        )
    if arm is not None and arm.n_chambers != n:
        raise InputError(
            f"the schedule drives {n} chambers but the arm has {arm.n_chambers}", field="arm"
        )
    if not schedule.segments:
        raise InputError("the schedule has no samples", field="steps")
    if not (schedule.rate_hz > 0 and np.isfinite(schedule.rate_hz)):
        raise InputError(f"invalid sample rate {schedule.rate_hz!r}", field="rate_hz")


def run_schedule(
    schedule: Schedule,
    backend: PressureBackend,
    *,
    arm: Arm | None,
    log: RunLog,
    observers: Sequence[Observer] = (),
    run_dir: str | Path | None = None,
    time_source: Any = None,
    progress: Callable[[ProgressInfo], None] | None = None,
    predict: bool = True,
    run_meta: dict[str, Any] | None = None,
    install_signals: bool = True,
    options: dict[str, Any] | None = None,
    prediction_rate_hz: float | None = PREDICTION_RATE_HZ,
    realtime: bool = False,
    auto_realtime_hz: float | None = AUTO_REALTIME_HZ,
) -> RunResult:
    """Run ``schedule`` on ``backend``, logging to ``log``; return a :class:`RunResult`.

    ``time_source``: None (the real monotonic clock), a :class:`armctl.runner.clock.LoopClock`
    (e.g. ``VirtualClock`` to run without waiting) or a ``() -> ns`` callable.
    ``progress(info)`` is called from the log thread about ten times a second.
    Predictions are logged every sample up to ``prediction_rate_hz`` (None: every sample
    whatever the rate), every n-th sample above it. ``run_meta`` is merged into the log's
    ``run`` metadata. ``realtime``: SCHED_FIFO for the loop and log threads (a note when the
    OS refuses); without it a run at ``auto_realtime_hz`` or faster on the real clock takes
    SCHED_FIFO when the OS permits it (None: never), else runs at normal priority with a
    note. ``result.extra["scheduling"]`` says which. Never raises for run-time faults:
    they end up in ``result.exit_code``/``reason``. Invalid input found before the first
    exchange (an incompatible schedule/backend/arm, a serial port that does not exist, an
    observer's bad configuration) raises :class:`InputError` after the safe state, with the
    log closed (``run_status`` exit code 2) and the backend closed: nothing moved.
    """
    observers = tuple(observers)
    try:
        if not isinstance(log, RunLog):
            raise InputError(f"{type(log).__name__} is not a RunLog (armctl.runner.observers)",
                             field="log")
        for o in observers:
            if not isinstance(o, Observer):
                raise InputError(not_an_observer(o), field="observers")
        _check_compatible(schedule, backend, arm)
    except InputError as e:
        _close_quietly(log, backend, {"exit_code": EXIT_INVALID, "reason": f"invalid input: {e}"})
        for obs in reversed(tuple(observers)):  # made at set-up, never started: still released
            with contextlib.suppress(Exception):
                obs.stop()
        raise
    runner = _Run(
        RunSpec(
            schedule=schedule,
            backend=backend,
            arm=arm,
            log=log,
            observers=tuple(observers),
            run_dir=Path(run_dir) if run_dir is not None else Path("."),
            clock=as_clock(time_source),
            progress=progress,
            predict=predict,
            run_meta=dict(run_meta or {}),
            options=dict(options or {}),
            prediction_rate_hz=prediction_rate_hz,
            realtime=realtime,
            auto_realtime_hz=auto_realtime_hz,
        )
    )
    if install_signals:
        with SignalGuard() as guard:
            return runner.run(guard)
    return runner.run(None)


def _close_quietly(log: Any, backend: PressureBackend, status: dict[str, Any]) -> None:
    with contextlib.suppress(Exception):  # closing must not raise here
        log.close({k: str(v) for k, v in status.items()})
    with contextlib.suppress(Exception):
        backend.close()


@dataclass(frozen=True)
class RunSpec:
    """Everything one run is made of (what :func:`run_schedule` was given)."""

    schedule: Schedule
    backend: PressureBackend
    arm: Arm | None  # None: no predictions
    log: RunLog  # armctl.log.writer.LogWriter (or anything with its methods)
    observers: tuple[Observer, ...]
    run_dir: Path
    clock: Any  # armctl.runner.clock.LoopClock
    progress: Callable[[ProgressInfo], None] | None
    predict: bool
    run_meta: dict[str, Any]
    options: dict[str, Any]  # handed to observers (RunContext.options)
    prediction_rate_hz: float | None
    realtime: bool = False
    auto_realtime_hz: float | None = AUTO_REALTIME_HZ


class _Refused(Exception):
    """An InputError raised while setting up (before the first exchange): the run is
    refused as invalid input (exit 2). The same error raised later is a fault (exit 1)."""

    def __init__(self, error: InputError) -> None:
        super().__init__(str(error))
        self.error = error


class _Run:
    def __init__(self, spec: RunSpec) -> None:
        self.spec = spec
        self.prediction_rate_hz = spec.prediction_rate_hz
        self.asked_realtime = spec.realtime
        self.auto_realtime = (
            not spec.realtime
            and spec.auto_realtime_hz is not None
            and isinstance(spec.clock, MonotonicClock)
            and float(spec.schedule.rate_hz) >= spec.auto_realtime_hz
        )
        self.realtime = spec.realtime or self.auto_realtime  # tried; see self.scheduling
        self.scheduling: dict[str, Any] = {"policy": "normal", "why": "default"}
        self.rt_notes: list[str] = []
        self.helpers: list[tuple[int, int, Any]] = []
        self.schedule = schedule = spec.schedule
        self.backend = spec.backend
        self.arm = spec.arm
        self.log = spec.log
        self.observers = spec.observers
        self.run_dir = spec.run_dir
        self.clock = spec.clock
        self.progress = spec.progress
        self.predict = spec.predict and spec.arm is not None
        self.run_meta = spec.run_meta
        self.options = spec.options
        self.names = channel_names(schedule.n_channels)
        self.period_ns = max(1, round(1e9 / float(schedule.rate_hz)))
        self.lateness = LatenessStats()  # constant memory, however long the run
        self.samples = 0
        self.unconfirmed = 0  # exchanges without a valid reply in time (serial backends)
        self.missed = 0
        self.captures = 0
        self.settle_timeouts = 0
        self.k = 0  # wall-time sample index of the next sample
        self.t_first_ns: int | None = None
        self.t_end_ns: int | None = None
        self.last_command = np.zeros(schedule.n_channels)
        self.moved = False  # set before the first exchange: from then on it is not "input"
        self.meta_written = False
        self.publisher: Publisher | None = None
        self.worker: LogThread | None = None
        self.run_clock: RunClock | None = None

    # ------------------------------------------------------------------ top level
    def run(self, guard: SignalGuard | None) -> RunResult:
        exit_code, reason, sig, err = EXIT_FAILED, "not started", None, None
        input_error: InputError | None = None
        old_switch = sys.getswitchinterval()
        gc_was_enabled = gc.isenabled()
        try:
            try:
                sys.setswitchinterval(SWITCH_INTERVAL_S)
                # no automatic collection pauses in the loop: what exists now is frozen out of
                # the collector, the log thread collects the rest between deadlines
                gc.freeze()
                gc.disable()
                fix_mmap_threshold()  # big temporaries (camera frames) never fragment the heap
                try:
                    self._setup()
                except InputError as e:  # before the first exchange: the user's input
                    raise _Refused(e) from None
                with realtime_priority(self.realtime) as rt_note:
                    self._note_scheduling(rt_note)
                    if self.realtime and not rt_note:
                        self.helpers = raise_helper_threads()
                    tuning = (
                        self.clock.tune_thread() if isinstance(self.clock, MonotonicClock) else None
                    )
                    if tuning is not None:
                        self.scheduling["tuning"] = list(tuning.applied)
                    try:
                        self._loop()
                    finally:
                        if tuning is not None:
                            tuning.restore()
                exit_code, reason = EXIT_OK, "done"
            finally:
                if guard is not None:
                    guard.armed = False  # attribute store: no handler can run before it
        except RunInterrupted as e:
            exit_code, reason, sig = e.exit_code, f"interrupted by {e.signame}", e.signame
        except KeyboardInterrupt:
            exit_code, reason, sig = EXIT_SIGINT, "interrupted by SIGINT", "SIGINT"
        except InterlockError as e:
            exit_code, reason = EXIT_FAILED, f"interlock: {e}"
        except BackendError as e:
            exit_code, reason = EXIT_FAILED, f"backend fault: {e}"
        except (RunAborted, LogWriteFailed) as e:
            exit_code, reason = EXIT_FAILED, str(e)
        except CommandRejected as e:  # the backend refused a command: a fault of the run
            exit_code, reason = EXIT_FAILED, f"command rejected: {e}"
        except _Refused as e:  # e.g. the serial port does not exist: nothing moved
            exit_code, reason, input_error = EXIT_INVALID, f"invalid input: {e.error}", e.error
        except ArmctlError as e:
            exit_code, reason = EXIT_FAILED, f"{type(e).__name__}: {e}"
        except Exception as e:  # noqa: BLE001 - every error ends in the safe state
            exit_code, reason = EXIT_FAILED, f"internal error: {type(e).__name__}: {e}"
            err = "".join(traceback.format_exception(e)).strip()
        except BaseException as e:  # SystemExit and friends: still the safe state
            exit_code, reason = EXIT_FAILED, f"{type(e).__name__}: {e}"
        restore_threads(self.helpers)
        result = self._safe_state(exit_code, reason, sig, err)
        sys.setswitchinterval(old_switch)
        gc.unfreeze()
        if gc_was_enabled:
            gc.enable()
        if guard is not None and guard.received and result.signal is None:
            # a signal arrived while finishing: report it, the safe state already ran
            result.extra["signals_during_finish"] = len(guard.received)
        if input_error is not None:
            raise input_error
        return result

    # ------------------------------------------------------------------ setup
    def _setup(self) -> None:
        self.publisher = Publisher(
            self.log,
            self.arm,
            self.schedule,
            predict=self.predict,
            prediction_rate_hz=self.prediction_rate_hz,
        )
        self.publisher.register()
        mono0 = self.clock.now_ns()
        self.run_clock = RunClock(mono0_ns=mono0, wall0_ns=time.time_ns())
        self.worker = LogThread(
            self.publisher,
            self.observers,
            self.progress,
            rate_hz=self.schedule.rate_hz,
            total_samples=self.schedule.max_samples,
            run_clock=self.run_clock,
        )
        if self.arm is not None:
            text = self.arm.source_text
            if text:
                src = str(self.arm.source)
                name = Path(src).name if src not in ("built-in", "") else "default_arm.yaml"
                self.log.attach(f"arm/{name}", text.encode("utf-8"), "application/yaml")
        self.publisher.event(
            mono0, self.run_clock, None, "start", "info", f"run of {self.schedule.name!r} starting"
        )
        for w in self.run_meta.get("compile_warnings") or []:  # the dry run's warnings
            self.publisher.event(mono0, self.run_clock, None, "warning", "warning", str(w))
        try:
            self.backend.open()
            if isinstance(self.backend, Paced):  # serial: an exchange's time budget, link timeout
                self.backend.set_sample_period(self.period_ns / 1e9)
        finally:
            self._write_run_meta()
        ctx = RunContext(
            log=self.log,
            run_dir=self.run_dir,
            clock=self.run_clock,
            rate_hz=float(self.schedule.rate_hz),
            arm=self.arm,
            schedule=self.schedule,
            options=self.options,
        )
        for obs in self.observers:  # the safe state stops every observer, started or not: one
            obs.start(ctx)  # whose start() failed half-way (devices opened) is released too
        self.worker.realtime = self.realtime
        if isinstance(self.clock, MonotonicClock):
            self.clock.set_period(self.period_ns)
            self.worker.enable_yield(self.period_ns, self.clock.max_spin_for(self.period_ns))
        self.worker.start()

    def _write_run_meta(self) -> None:
        if self.meta_written:
            return
        self.meta_written = True
        try:
            desc = self.backend.describe()
        except Exception as e:  # noqa: BLE001
            desc = {"error": f"describe failed: {e}"}
        rc = self.run_clock
        assert rc is not None
        limits = self.schedule.meta.get("limits") or {}
        meta = {
            "armctl_version": __version__,
            "backend": self.backend.name,
            "backend_description": desc,
            "host": socket.gethostname(),
            "pid": os.getpid(),
            "python": sys.version.split()[0],
            "start_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(rc.wall0_ns / 1e9)),
            "start_wall_ns": rc.wall0_ns,
            "start_mono_ns": rc.mono0_ns,
            "protocol": self.schedule.name,
            "rate_hz": float(self.schedule.rate_hz),
            "n_channels": self.schedule.n_channels,
            "channels": ",".join(self.names),
            "max_samples": self.schedule.max_samples,
            "max_duration_s": round(self.schedule.max_duration_s, 6),
            "max_pressure_kpa": [float(x) for x in self.schedule.max_pressure_kpa],
            # the envelope a replay of this log is checked against (armctl.replay.envelope)
            "max_slew_kpa_s": self.schedule.max_slew_kpa_s or "",
            "max_step_kpa": limits.get("max_step_kpa") or "",
            "max_slew_from": limits.get("max_slew_from") or "",
            "observers": ",".join(o.name for o in self.observers),
            "arm": "" if self.arm is None else str(self.arm.source),
        }
        meta.update(self.run_meta)
        self.log.metadata("run", meta)

    def _note_scheduling(self, refused: str | None) -> None:
        """What the loop runs at (``result.extra["scheduling"]``, the log's run status);
        a refused automatic SCHED_FIFO is a note, not a failure."""
        why = "default"
        if self.asked_realtime:
            why = "asked (--realtime)"
        elif self.auto_realtime:
            why = f"automatic at >= {self.spec.auto_realtime_hz:g} Hz"
        if self.realtime and not refused:
            self.scheduling = {"policy": "SCHED_FIFO", "why": why}
            if self.auto_realtime:
                self.rt_notes.append(f"the loop runs at SCHED_FIFO ({why})")
            return
        self.scheduling = {"policy": "normal", "why": why}
        if refused:
            self.scheduling["refused"] = refused
            if self.auto_realtime:
                refused = f"{refused}: the loop runs at normal priority"
            self.rt_notes.append(refused)

    # ------------------------------------------------------------------ the loop
    def _loop(self) -> None:
        cur = ScheduleCursor(self.schedule)
        segs = cur.segments
        limit = np.asarray(self.schedule.max_pressure_kpa, dtype=float)
        period = self.period_ns
        clock = self.clock
        sleep_until, now_ns = clock.sleep_until, clock.now_ns
        exchange = self.backend.exchange
        worker = self.worker
        assert worker is not None
        put = worker.put
        lateness = self.lateness.add
        observers = self.observers
        failing = self.log if isinstance(self.log, ReportsWriteFailure) else None  # sticky
        SAMPLE, STEP, CAPTURE, EVENT = Kind.SAMPLE, Kind.STEP, Kind.CAPTURE, Kind.EVENT

        pending_captures: list[tuple[int, Any]] = []

        def entered(entries: list[tuple[int, int]], now: int) -> None:
            for at, si in entries:
                put(Step(STEP, at, now, si))
                if segs[si].capture:
                    pending_captures.append((at, segs[si]))

        t0 = now_ns() + period  # first deadline one period ahead: setup jitter settles
        self.t_first_ns = t0
        k = 0
        while not cur.done:
            deadline = t0 + k * period
            worker.next_deadline_ns = deadline  # the log thread keeps off the GIL around it
            sleep_until(deadline)
            now = now_ns()
            late = now - deadline
            if late >= period:
                skip = late // period
                # the schedule moves on over the skipped samples (wall time is kept)
                entered(cur.skip(k, skip), now)
                self.missed += skip
                k += skip
                late -= skip * period
                put(
                    Event(
                        EVENT,
                        k,
                        now,
                        "missed",
                        "warning",
                        f"{skip} sample(s) missed (late by {(late + skip * period) / 1e6:.3f} ms)",
                    )
                )
                if cur.done:
                    break
            entered(cur.enter(k), now)
            if pending_captures:
                for _at, cseg in pending_captures:
                    for obs in observers:
                        obs.on_capture(now, k, cseg.label, cseg.tags)
                    put(Capture(CAPTURE, k, now, cseg))
                    self.captures += 1
                pending_captures.clear()

            seg = cur.seg
            cmd = cur.command(k, self.last_command)
            self.moved = True
            reading = exchange(cmd)
            self.k = k + 1  # the next free sample index (the final zero command's, if we stop)
            self.last_command = cmd
            self.samples += 1
            confirmed = reading.confirmed
            if not confirmed:
                self.unconfirmed += 1
            lateness(late)
            m = reading.measured_kpa
            put(Sample(SAMPLE, k, now, late, seg.step_index, cmd, reading, cur.position, cur.seg_i))
            over = m > limit
            if over.any():
                i = int(np.argmax(over))
                raise InterlockError(
                    f"{self.names[i]} measured {float(m[i]):.1f} kPa > limit "
                    f"{float(limit[i]):.1f} kPa at sample {k} (t={(now - t0) / 1e9:.3f} s)"
                )
            if reading.faults:
                raise BackendError(
                    f"fault flag(s) {', '.join(map(str, reading.faults))} at sample {k}"
                )
            if failing is not None and failing.failure is not None:
                raise LogWriteFailed(f"the log could not be written: {failing.failure}")
            if worker.fault is not None:
                raise RunAborted(f"log fault: {worker.fault}")
            for obs in observers:
                f = obs.fault()
                if f:
                    raise RunAborted(f"observer {obs.name!r} fault: {f}")

            event = cur.advance(m, cmd, confirmed)
            if event is not None:
                put(Event(EVENT, k, now, *event))
                self.settle_timeouts = cur.settle_timeouts
            k += 1
            self.k = k
        self.k = k
        self.t_end_ns = now_ns()

    def _safe_state(
        self, exit_code: int, reason: str, sig: str | None, err: str | None
    ) -> RunResult:
        notes: list[str] = []
        vented = False
        if self.t_end_ns is None:
            try:
                self.t_end_ns = self.clock.now_ns()
            except Exception:  # noqa: BLE001
                self.t_end_ns = time.monotonic_ns()
        # 1. zero pressure on every chamber (retry once)
        for attempt in (1, 2):
            try:
                vented = bool(self.backend.vent())
            except BaseException as e:  # noqa: BLE001 - vent must never stop the finalizer
                notes.append(f"vent attempt {attempt} raised {type(e).__name__}: {e}")
                vented = False
            if vented:
                break
            notes.append(f"vent attempt {attempt} not confirmed")
        if not self.moved and not vented:  # nothing was ever commanded: nothing to vent
            notes = [n for n in notes if "not confirmed" not in n]
        if not vented and exit_code == EXIT_OK:
            exit_code, reason = EXIT_FAILED, "done, but the backend did not confirm the vent"
        t_vent = time.monotonic_ns() if self.run_clock is None else self._now_safe()
        zeros = np.zeros(self.schedule.n_channels)
        # 2. log the zero command and what happened
        worker_ok = self.worker is not None and self.worker.is_alive()
        level = "info" if exit_code == EXIT_OK else "error"
        if self.publisher is not None and self.run_clock is not None:
            msgs = [("end", level, f"run ended: {reason}")]
            if err:
                msgs.append(("traceback", "error", err))
            msgs += [("vent", "info" if vented else "error", n) for n in notes]
            if vented:
                vent_msg = "vented: every chamber commanded to 0 kPa"
            elif not self.moved:
                vent_msg = "nothing was commanded; the vent sent anyway was not confirmed"
            else:
                vent_msg = "VENT NOT CONFIRMED by the backend: check the rig"
            msgs.append(("vent", "info" if vented or not self.moved else "error", vent_msg))
            for name, lvl, text in msgs:
                self._emit(worker_ok, Event(Kind.EVENT, self.k, t_vent, name, lvl, text))
            self._emit(worker_ok, Final(Kind.FINAL, self.k, t_vent, zeros))
        # 3. observers
        for obs in reversed(self.observers):  # never-started ones too: they may hold devices
            try:
                obs.stop()
            except BaseException as e:  # noqa: BLE001
                notes.append(f"observer {getattr(obs, 'name', '?')!r} stop failed: {e}")
        # 4. drain the log thread
        stats: dict[str, int] = {}
        if self.worker is not None:
            if self.worker.is_alive() and not self.worker.stop(timeout_s=30.0):
                notes.append("log thread did not finish within 30 s")
            stats = self.worker.stats()
            if self.worker.rt_note and not (self.auto_realtime and "refused" in self.scheduling):
                notes.append(f"log thread: {self.worker.rt_note}")  # (one note when automatic)
            if self.worker.fault and "log fault" not in reason:
                notes.append(f"log thread fault: {self.worker.fault}")
        if not self.meta_written:
            try:
                self._write_run_meta()
            except BaseException as e:  # noqa: BLE001
                notes.append(f"run metadata failed: {e}")
        t0 = self.t_first_ns
        duration = 0.0 if t0 is None else max(0.0, (self.t_end_ns - t0) / 1e9)
        result = RunResult(
            exit_code=exit_code,
            reason=reason,
            samples=self.samples,
            unconfirmed=self.unconfirmed,
            missed=self.missed,
            lateness_p50_ns=self.lateness.percentile(50),
            lateness_p99_ns=self.lateness.percentile(99),
            lateness_max_ns=self.lateness.max_ns,
            duration_s=round(duration, 6),
            rate_hz=float(self.schedule.rate_hz),
            max_samples=self.schedule.max_samples,
            vented=vented,
            captures=self.captures,
            settle_timeouts=self.settle_timeouts,
            predictions_dropped=stats.get("predictions_dropped", 0),
            predictions_clipped=stats.get("predictions_clipped", 0),
            prediction_errors=stats.get("prediction_errors", 0),
            log_path=str(getattr(self.log, "path", "")) or None,
            signal=sig,
            error=err.splitlines()[-1] if err else None,
        )
        notes = self.rt_notes + notes
        result.extra["scheduling"] = dict(self.scheduling)
        if isinstance(self.clock, MonotonicClock) and self.clock.wakes:
            result.extra["scheduling"]["max_spin_us"] = round(self.clock.max_spin_seen_ns / 1e3)
        if not self.moved:
            result.extra["nothing_commanded"] = True
        failure = self.log.failure if isinstance(self.log, ReportsWriteFailure) else None
        if failure is not None:  # the CLI's first stderr line
            result.extra["log_failure"] = (
                f"the log {result.log_path} could not be written: {failure}"
            )
        if notes:
            result.extra["notes"] = notes
        # 5. finish the log, 6. release the backend
        status = result.status()
        status["scheduling"] = ", ".join(
            f"{k} {'/'.join(v) if isinstance(v, list) else v}"
            for k, v in result.extra["scheduling"].items()
        )
        if notes:
            status["notes"] = "; ".join(notes)
        try:
            self.log.close(status)
        except BaseException as e:  # noqa: BLE001
            result.extra.setdefault("notes", []).append(f"log close failed: {e}")
        try:
            self.backend.close()
        except BaseException as e:  # noqa: BLE001
            result.extra.setdefault("notes", []).append(f"backend close failed: {e}")
        return result

    def _now_safe(self) -> int:
        try:
            return int(self.clock.now_ns())
        except Exception:  # noqa: BLE001
            return time.monotonic_ns()

    def _emit(self, via_worker: bool, item: tuple) -> None:
        if via_worker and self.worker is not None:
            self.worker.put(item)
            return
        with contextlib.suppress(BaseException):  # the log may be the thing that failed
            if self.publisher is not None:
                self.publisher.handle_direct(item, self.run_clock)


def iter_observers(items: Iterable[Observer | None]) -> tuple[Observer, ...]:
    """Drop the ``None`` entries (an observer kind of "none")."""
    return tuple(o for o in items if o is not None)
