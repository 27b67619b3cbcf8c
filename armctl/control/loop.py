"""The closed loop of one tip target, as the runner sees it: a live setpoint and an observer.

:class:`TipLoop` is both

* the ``live`` object of a schedule segment (:mod:`armctl.protocol.schedule`): the run loop
  calls :meth:`TipLoop.command` every sample (the setpoint, approached by at most
  ``max_step_kpa`` per sample) and ends the segment once :attr:`TipLoop.done` is true; and
* a run observer (:mod:`armctl.runner.observers`) and a marker listener: on the log thread it
  sees every sample's measured pressures (``on_sample``) and every marker measurement
  (``on_markers``, from the tracker), and decides the next setpoint.

Threads: the loop thread only reads ``_plan`` and ``done`` (each replaced by one
attribute store) and owns ``_last``; everything else happens on the log thread.

One iteration: the command reaches the setpoint, always from below: every move first dips
``backoff_kpa`` under the new command and then rises to it (a regulator with a dead band and
hysteresis, like the ITV0030's 0.2 % and 0.5 % of 500 kPa F.S., then ends every move on the
same branch, so its output is the command minus a constant offset and small corrections are not
swallowed by the dead band); the regulators settle (at least ``settle_min_s``, then the mean
measured pressure of the last ``settle_window`` samples moves by at most ``settle_tol_kpa``
against the window before, or ``settle_timeout_s`` passed); ``n_markers`` fresh tip
measurements (``n_markers_fine`` near the target) are averaged with the measured pressures over
the same time; the error to the target decides: within the tolerance -> converged (hold
``hold_s``, then done); otherwise a damped correction through the Jacobian (the model's at the
first measured point, then Broyden-updated from each observed move of the measured pressures).
It gives up at the iteration limit or when ``patience`` iterations in a row did not improve on
the best error: a fault (the run aborts through the safe state, exit 1), except for a target
outside the workspace (the model's IK says so, or the best point has a chamber at its upper
limit and is more than 3x the tolerance off), where the nearest point is the answer
("nearest", exit 0, reachable false). When the model's Jacobian pins every chamber on its
bounds, one probe move off the bounds lets the Broyden update learn what the model gets wrong.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from armctl.control.correction import broyden_update, condition_number, damped_step

TARGET_TOPIC = "/control/target"
ERROR_TOPIC = "/control/error"
TIP_MARKER = "tip"


@dataclass(frozen=True)
class LoopSettings:
    """How the loop iterates (defaults tuned on the fake rig; units in the names)."""

    tolerance_mm: float = 0.5
    max_iterations: int = 15
    max_step_kpa: float = 2.0  # per sample: the command approaches the setpoint this fast
    max_correction_kpa: float = 10.0  # per iteration
    damping: float = 1e-3
    gain: float = 1.0
    settle_tol_kpa: float = 0.15
    settle_window: int = 10
    settle_min_s: float = 0.5
    settle_timeout_s: float = 2.0
    floor_kpa: float = 5.0  # corrections lift chambers below this in the null space
    probe_kpa: float = 4.0  # off-bound probe when the model's Jacobian pins every chamber
    backoff_kpa: float = 4.0  # dip below each new command (rounded up to whole max steps)
    n_markers: int = 10  # tip measurements averaged per iteration ...
    n_markers_fine: int = 40  # ... and once the error is within fine_factor x tolerance
    fine_factor: float = 4.0
    patience: int = 4  # iterations without a better best error ...
    patience_fine: int = 8  # ... and once the best is within 2x the tolerance (noise-limited)
    gain_fine: float = 0.7  # correction gain once within fine_factor x the tolerance
    lost_timeout_s: float = 1.0
    hold_s: float = 0.0
    min_broyden_kpa: float = 1.0  # smaller observed moves are noise: no update


@dataclass
class Iteration:
    index: int
    tip_mm: np.ndarray
    measured_kpa: np.ndarray
    command_kpa: np.ndarray
    error_norm_mm: float


@dataclass
class LoopOutcome:
    """What the loop reached (read after the run)."""

    converged: bool = False
    stopped: str = ""  # converged | nearest | iteration limit | stalled | "" (interrupted)
    iterations: int = 0  # corrections made after the open-loop start
    open_loop_error_mm: float | None = None
    best: Iteration | None = None
    last: Iteration | None = None
    history: list[Iteration] = field(default_factory=list)
    t_converge_s: float | None = None


class TipLoop:
    name = "control"

    def __init__(
        self,
        arm: Any,
        target_mm: np.ndarray,
        start_kpa: np.ndarray,
        lo_kpa: np.ndarray,
        hi_kpa: np.ndarray,
        *,
        settings: LoopSettings | None = None,
        reachable: bool = True,
        aim_mm: np.ndarray | None = None,  # the open-loop (IK) target, if not the target
        ik_residual_mm: float = 0.0,
        rate_hz: float = 100.0,
        time_scale: float = 1.0,
        label: str = "goto",
        open_loop: bool = False,
        observations: list[tuple[np.ndarray, np.ndarray]] | None = None,
    ) -> None:
        self.arm = arm
        self.s = settings or LoopSettings()
        self.target = np.asarray(target_mm, dtype=float)
        self.aim = self.target if aim_mm is None else np.asarray(aim_mm, dtype=float)
        self.lo = np.asarray(lo_kpa, dtype=float)
        self.hi = np.asarray(hi_kpa, dtype=float)
        self.start_kpa = np.clip(np.asarray(start_kpa, dtype=float), self.lo, self.hi)
        self.reachable = bool(reachable)
        self.ik_residual_mm = float(ik_residual_mm)
        self.rate_hz = float(rate_hz)
        self.time_scale = float(time_scale)
        self.label = label
        self.open_loop = bool(open_loop)  # one move and one measurement, no correction
        self.next_loop: TipLoop | None = None  # primed with the learned correction when done
        # loop-thread state (the plan is made at the first command, from the command then)
        self._last = np.zeros(self.start_kpa.size)
        self._setpoint = self.start_kpa.copy()
        self._plan: tuple[np.ndarray, ...] | None = None
        self._plan_seen: tuple[np.ndarray, ...] | None = None
        self._leg = 0
        self.first_sample: int | None = None  # set by the loop thread at its first command
        self.done = False
        # log-thread state
        self.outcome = LoopOutcome()
        self.observations = observations if observations is not None else []
        self._fault: str | None = None
        self._ctx: Any = None
        self._phase = "moving"
        self._window: deque[np.ndarray] = deque(maxlen=2 * max(1, self.s.settle_window))
        self._phase_t: int | None = None
        self._tips: list[np.ndarray] = []
        self._press: list[np.ndarray] = []
        self._jac: np.ndarray | None = None
        self._prev: Iteration | None = None
        self._since_best = 0
        self._probed = False
        self._mu = self.s.damping
        self._hold_left = 0
        self._last_tip_ns: int | None = None
        self._t_start: int | None = None
        self._cmd_at_measure: np.ndarray | None = None
        self._measure_t: int | None = None  # when the measuring phase began (mono ns)

    # ------------------------------------------------------------------ loop thread
    def _route(self, current: np.ndarray, final: np.ndarray) -> tuple[np.ndarray, ...]:
        """Waypoints to ``final``: the changed chambers dip below it first (see the module
        docstring); the dip is a whole number of max steps, so the last step is a full one."""
        step = self.s.max_step_kpa
        back = step * math.ceil(self.s.backoff_kpa / step - 1e-9)
        changed = final != current
        dip = np.where(changed, np.maximum(final - back, self.lo), final)
        return (dip, final) if changed.any() else (final,)

    def command(self, k: int, last_kpa: np.ndarray) -> np.ndarray:
        """The command of sample ``k`` (loop thread; ``last_kpa`` the previous command):
        towards the plan's waypoints, at most ``max_step_kpa`` per sample and chamber."""
        if self._plan is None:  # the segment starts: route from where the previous one ended
            self._last = np.array(last_kpa, dtype=float)
            self._plan = self._route(self._last, self._setpoint)
            self.first_sample = k
        plan = self._plan  # one attribute read: a whole plan, old or new
        if plan is not self._plan_seen:
            self._plan_seen, self._leg = plan, 0
        wp = plan[self._leg]
        last = self._last
        step = self.s.max_step_kpa
        c = np.minimum(np.maximum(wp, last - step), last + step)
        if self._leg < len(plan) - 1 and np.array_equal(c, wp):
            self._leg += 1
        self._last = c
        return c

    # ------------------------------------------------------------------ observer API
    def start(self, ctx: Any) -> None:
        self._ctx = ctx
        ctx.log.register(TARGET_TOPIC, "armctl.ControlTarget")
        ctx.log.register(ERROR_TOPIC, "armctl.ControlError")

    def _write_target(self, t_ns: int, sample: int | None) -> None:
        msg = {
            "t_mono_ns": int(t_ns),
            "sample": sample,
            "target_mm": self.target.tolist(),
            "aim_mm": self.aim.tolist(),
            "tolerance_mm": float(self.s.tolerance_mm),
            "max_iterations": int(self.s.max_iterations),
            "start_kpa": self.start_kpa.tolist(),
            "ik_residual_mm": self.ik_residual_mm,
            "reachable": self.reachable,
            "label": self.label,
        }
        self._ctx.log.write(TARGET_TOPIC, msg, self._ctx.clock.wall_ns(t_ns))

    def on_capture(self, mono_ns: int, sample: int, label: str, tags: dict[str, Any]) -> None:
        return None

    def fault(self) -> str | None:
        return self._fault

    def wants_markers(self) -> bool:
        """Is this target active (a tracker that films on demand, the stereo one, asks)?"""
        return (self._ctx is not None and self._t_start is not None and not self.done
                and self._fault is None)

    def stop(self) -> None:
        self._ctx = None

    def _fail(self, why: str) -> None:
        if self._fault is None:
            self._fault = why

    def _elapsed_s(self, t0: int | None, t: int) -> float:
        """Seconds of the (possibly sped-up) experiment between two monotonic times."""
        return 0.0 if t0 is None else (t - t0) / 1e9 / self.time_scale

    def on_sample(
        self, mono_ns: int, sample: int, command_kpa: np.ndarray, measured_kpa: np.ndarray
    ) -> None:
        if self._ctx is None or self.done or self._fault is not None:
            return
        first = self.first_sample
        if first is None or sample < first:
            return  # another segment's sample: this target is not active yet
        if self._t_start is None:
            self._t_start = mono_ns
            self._last_tip_ns = mono_ns
            self._write_target(mono_ns, sample)
        if self._last_tip_ns is not None and (
            self._elapsed_s(self._last_tip_ns, mono_ns) > self.s.lost_timeout_s
        ):
            self._fail(
                f"the tracker lost the tip marker (not seen for {self.s.lost_timeout_s:g} s)"
            )
            return
        m = np.asarray(measured_kpa, dtype=float)
        if not np.isfinite(m).all():
            return
        if self._phase == "holding":
            self._hold_left -= 1
            if self._hold_left <= 0:
                self.done = True
            return
        if not np.array_equal(command_kpa, self._setpoint):
            return  # still ramping towards the setpoint (or an older sample)
        if self._phase == "moving":
            if self._phase_t is None:
                self._phase_t = mono_ns
                self._window.clear()
            self._window.append(m)
            waited = self._elapsed_s(self._phase_t, mono_ns)
            w = self.s.settle_window
            still = False
            if len(self._window) == self._window.maxlen and waited >= self.s.settle_min_s:
                hist = np.asarray(self._window)
                drift = np.abs(hist[w:].mean(axis=0) - hist[:w].mean(axis=0))
                still = bool(np.all(drift <= self.s.settle_tol_kpa))
            if still or waited >= self.s.settle_timeout_s:
                self._phase = "measuring"
                self._tips, self._press = [], []
                self._cmd_at_measure = np.array(command_kpa, dtype=float)
                self._measure_t = mono_ns
        elif self._phase == "measuring":
            self._press.append(m)

    def on_markers(self, mono_ns: int, sample: int, names: list[str], pos: np.ndarray) -> None:
        """Marker listener (log thread): one tracker measurement."""
        if self._ctx is None or self.done or self._fault is not None or self._t_start is None:
            return
        try:
            i = names.index(TIP_MARKER)
        except ValueError:
            i = len(names) - 1
        tip = np.asarray(pos[i], dtype=float)
        if not np.isfinite(tip).all():
            return  # not seen: on_sample notices when it has been too long
        self._last_tip_ns = max(mono_ns, self._last_tip_ns or mono_ns)
        if self._phase != "measuring" or mono_ns < (self._measure_t or 0):
            return  # a frame filmed before the regulators settled (delivered late)
        self._tips.append(tip)
        if len(self._tips) >= self._n_markers() and self._press:
            try:
                self._iterate(mono_ns, sample)
            except Exception as e:  # noqa: BLE001 - a controller failure aborts the run safely
                self._fail(f"controller failed: {type(e).__name__}: {e}")

    def _outside(self) -> bool:
        """Is the target outside the workspace? The model says so, or the arm's best point
        has a chamber at its upper limit and is clearly (3x the tolerance) off: the real arm
        cannot get closer than that boundary point (e.g. ballooning at 80 kPa)."""
        best = self.outcome.best
        if not self.reachable:
            return True
        return bool(best is not None and best.error_norm_mm > 3 * self.s.tolerance_mm
                    and np.any(best.command_kpa >= self.hi - 1e-9))

    def _n_markers(self) -> int:
        last = self.outcome.last
        fine = last is not None and last.error_norm_mm <= self.s.fine_factor * self.s.tolerance_mm
        return self.s.n_markers_fine if fine else self.s.n_markers

    # ------------------------------------------------------------------ one iteration
    def _iterate(self, t_ns: int, sample: int) -> None:
        s = self.s
        y = np.mean(self._tips, axis=0)
        p = np.mean(self._press, axis=0)
        cmd = self._cmd_at_measure if self._cmd_at_measure is not None else self._setpoint
        e = self.target - y
        err = float(np.linalg.norm(e))
        out = self.outcome
        it = Iteration(len(out.history), y, p, cmd.copy(), err)
        out.history.append(it)
        out.last = it
        self.observations.append((p.copy(), y.copy()))
        if self._jac is None:
            _, jac = self.arm.jacobian_pressures(np.clip(p, self.lo, self.hi))
            self._jac = np.asarray(jac, dtype=float)
            out.open_loop_error_mm = err
        elif self._prev is not None:
            dp = p - self._prev.measured_kpa
            if float(np.max(np.abs(dp))) >= s.min_broyden_kpa:
                self._jac = broyden_update(self._jac, dp, y - self._prev.tip_mm)
        improved = out.best is None or err < out.best.error_norm_mm * 0.95 - 0.02
        if out.best is None or err < out.best.error_norm_mm:
            out.best = it
        if improved:
            self._since_best = 0
            self._mu = max(self._mu * 0.5, s.damping)
        else:
            self._since_best += 1
            self._mu = min(self._mu * 4.0, 10.0)
        decision, nxt = "correct", None
        if self.open_loop:
            decision = "open"
        elif err <= s.tolerance_mm:
            decision = "converged"
        elif self._since_best >= (s.patience_fine if out.best.error_norm_mm
                                  <= 2 * s.tolerance_mm else s.patience):
            decision = "nearest" if self._outside() else "stalled"
        elif it.index >= s.max_iterations:
            decision = "nearest" if self._outside() else "limit"
        else:
            fine = err <= s.fine_factor * s.tolerance_mm
            dp = damped_step(self._jac, e, cmd, self.lo, self.hi, damping=self._mu,
                             gain=s.gain_fine if fine else s.gain, max_kpa=s.max_correction_kpa,
                             floor_kpa=np.minimum(s.floor_kpa, self.hi))
            if float(np.max(np.abs(dp))) < 1e-6 and not self._probed:
                # pinned on the bounds by the Jacobian: probe once, moving the chambers off
                # their bounds, so the Broyden update learns what the model gets wrong there
                self._probed = True
                at_hi = cmd >= self.hi - 1e-9
                at_lo = cmd <= self.lo + 1e-9
                probe = min(s.probe_kpa, s.max_correction_kpa)
                dp = np.where(at_hi, -probe, np.where(at_lo, probe, 0.0))
                dp = np.clip(cmd + dp, self.lo, self.hi) - cmd
            if float(np.max(np.abs(dp))) < 1e-6:  # pinned on the bounds: nowhere to go
                decision = "nearest" if self._outside() else "stalled"
            else:
                nxt = cmd + dp
        self._write_error(t_ns, sample, it, e, cmd, p, nxt, decision)
        self._prev = it
        if nxt is not None:
            out.iterations += 1
            self._phase = "moving"
            self._phase_t = None
            self._setpoint = nxt
            self._plan = self._route(cmd, nxt)  # one store: the loop sees all or nothing
            return
        out.stopped = {"converged": "converged", "nearest": "nearest", "stalled": "stalled",
                       "limit": "iteration limit", "open": "open loop"}[decision]
        if decision == "converged":
            out.converged = True
            out.t_converge_s = self._elapsed_s(self._t_start, t_ns)
        if decision in ("converged", "nearest", "open"):
            if self.next_loop is not None:  # before done: the next segment starts primed
                model_tip = self.arm.tips_from_pressures(np.clip(p, self.lo, self.hi))
                self.next_loop.prime(y - np.asarray(model_tip, dtype=float), p)
            self._hold_left = int(round(s.hold_s * self.time_scale * self.rate_hz))
            self._phase = "holding"
            if self._hold_left <= 0:
                self.done = True
            return
        best = out.best
        why = "the iteration limit" if decision == "limit" else "the error stopped shrinking"
        self._fail(
            f"goto did not converge ({why}): best error {best.error_norm_mm:.3f} mm at "
            f"iteration {best.index}, tolerance {s.tolerance_mm:g} mm"
        )

    def prime(self, offset_mm: np.ndarray, from_kpa: np.ndarray) -> None:
        """Start from the learned tip correction (log thread, before this loop's segment
        begins): the open-loop start aims the model at ``target - offset``, IK started from
        ``from_kpa`` (where the previous target ended, so a path moves smoothly)."""
        self.aim = self.target - np.asarray(offset_mm, dtype=float)
        res = self.arm.reach(self.aim, tol_mm=0.01, initial_kpa=np.clip(from_kpa, self.lo,
                                                                         self.hi))
        self.ik_residual_mm = float(res.residual_mm)
        self.start_kpa = np.clip(res.pressures_kpa, self.lo, self.hi)
        self._setpoint = self.start_kpa.copy()

    def _write_error(self, t_ns, sample, it, e, cmd, p, nxt, decision) -> None:
        cond = condition_number(self._jac) if self._jac is not None else None
        msg = {
            "t_mono_ns": int(t_ns),
            "sample": int(sample),
            "iteration": int(it.index),
            "target_mm": self.target.tolist(),
            "tip_mm": it.tip_mm.tolist(),
            "error_mm": (self.target - it.tip_mm).tolist(),
            "error_norm_mm": float(it.error_norm_mm),
            "command_kpa": [float(v) for v in cmd],
            "measured_kpa": p.tolist(),
            "next_command_kpa": None if nxt is None else [float(v) for v in nxt],
            "jacobian_condition": cond if cond is not None and math.isfinite(cond) else None,
            "markers_averaged": len(self._tips),
            "decision": decision,
        }
        self._ctx.log.write(ERROR_TOPIC, msg, self._ctx.clock.wall_ns(t_ns))
