"""Tip-space protocol steps: ``goto`` and ``path``, compiled and attached to a run.

Compile time (:func:`compile_tip_step`, called by the protocol compiler): every target is
checked against the arm's workspace with IK (a target the model cannot reach is an error at
the ``tip_mm`` / waypoint line, with its distance to the workspace), and becomes one schedule
segment of kind ``goto`` whose ``end_kpa`` is the open-loop (IK) estimate, used by the limit
checks and the dry-run envelope, and whose length is the step's timeout. The live controller
is attached only when the run starts (:func:`attach_loops`): one
:class:`armctl.control.loop.TipLoop` per segment, listening to the run's tracker.

``path`` with ``mode: learned``: the first and last waypoints run closed loop; the ones in
between go open loop (one move, one measurement, no correction) aimed at ``target - offset``,
where ``offset`` is the tip correction learned at the waypoint before (measured tip minus the
model's tip at the measured pressures).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from armctl.control.loop import LoopSettings, TipLoop
from armctl.errors import InputError
from armctl.hal.rig import DEFAULT_MAX_SLEW_KPA_S
from armctl.model.ik import warm
from armctl.runner.observers import MarkerSource

#: The closed loop's own pace (per sample), capped further by the slew limit in force
DEFAULT_MAX_STEP_KPA = 2.0
IK_TOL_MM = 0.01


def _target(cp: Any, tip: list[float], loc: tuple) -> tuple[np.ndarray, Any]:
    start = cp.cur if cp.cur.any() else None  # a path's next waypoint starts from the last
    res = cp.arm.reach(np.asarray(tip, dtype=float), tol_mm=IK_TOL_MM, initial_kpa=start)
    if not res.reachable:
        raise cp.err(
            f"tip_mm [{', '.join(f'{v:g}' for v in tip)}] is outside the workspace of the arm: "
            f"{res.residual_mm:.2f} mm from the nearest reachable point "
            f"[{', '.join(f'{v:.1f}' for v in res.tip_mm)}]",
            loc,
        )
    return res.pressures_kpa, res


def compile_tip_step(cp: Any, st: Any, loc: tuple) -> None:
    """Drafts for a GotoStep or PathStep (``cp``: the protocol compiler)."""
    if st.kind == "goto":
        points = [(st.tip_mm, (*loc, "tip_mm"))]
    else:
        points = [(w, (*loc, "waypoints_mm", i)) for i, w in enumerate(st.waypoints_mm)]
    n = len(points)
    name = "goto" if st.kind == "goto" else "path"
    base = st.label or name
    idx = cp.new_step(st.kind, base, loc, {"tolerance_mm": st.tolerance_mm})
    for i, (tip, tloc) in enumerate(points):
        p, res = _target(cp, tip, tloc)
        open_loop = st.kind == "path" and st.mode == "learned" and 0 < i < n - 1
        label = f"{base} {'waypoint ' + str(i + 1) + '/' + str(n) + ' ' if n > 1 else ''}" + (
            f"to [{', '.join(f'{v:g}' for v in tip)}] mm" + (" (open loop)" if open_loop else "")
        )
        tags = {
            "tip_mm": [float(v) for v in tip],
            "tolerance_mm": float(st.tolerance_mm),
            "max_iterations": int(st.max_iterations),
            "hold_s": float(st.hold_s),
            "open_loop": open_loop,
            "ik_residual_mm": float(res.residual_mm),
            "waypoint": i,
        }
        cp.add(
            idx,
            "goto",
            label,
            np.asarray(p, dtype=float),
            st.timeout_s + st.hold_s,
            (*loc, "timeout_s"),
            dict.fromkeys(range(len(p)), tloc),
            tags=tags,
        )


def loop_max_step_kpa(
    pace_kpa: float,
    *,
    max_slew_kpa_s: float,
    rate_hz: float,
    time_scale: float = 1.0,
    max_step_kpa: float | None = None,
) -> float:
    """The per-sample step of a closed loop: its pace ``pace_kpa``, held to the slew limit
    in force (and ``limits.max_step_kpa``) judged at protocol timing, as the compiler judges a
    ramp: at time scale ``ts`` below 1 (fake rig) a sample is ``ts / rate_hz`` s of protocol
    time, so a change of ``d`` per sample slews at ``d * rate_hz * ts``; at ``ts >= 1`` the
    physical slew ``d * rate_hz`` itself (as armctl.replay.envelope)."""
    judge = min(float(time_scale), 1.0)
    step = min(float(pace_kpa), float(max_slew_kpa_s) / (float(rate_hz) * judge))
    if max_step_kpa:
        step = min(step, float(max_step_kpa) / judge)
    return step


def _max_step(schedule: Any, time_scale: float) -> float:
    """A protocol's goto/path loops: the compiled limits (the protocol's slew limit, else the
    rig's default: ``schedule.max_slew_kpa_s``) at the run's rate and time scale."""
    lim = schedule.meta.get("limits", {})
    slew = schedule.max_slew_kpa_s or lim.get("max_slew_kpa_s")
    if not slew:  # pragma: no cover - the compiler always sets one (protocol or rig)
        slew = DEFAULT_MAX_SLEW_KPA_S
    return loop_max_step_kpa(
        DEFAULT_MAX_STEP_KPA,
        max_slew_kpa_s=float(slew),
        rate_hz=float(schedule.rate_hz),
        time_scale=time_scale,
        max_step_kpa=lim.get("max_step_kpa"),
    )


def attach_loops(compiled: Any, observers: list[Any], time_scale: float) -> list[Any]:
    """Give every ``goto`` segment of ``compiled.schedule`` its live TipLoop (replacing the
    schedule); returns the loops (observers to add after the tracker). InputError when the
    run has no live tracker."""
    sch = compiled.schedule
    if not any(s.kind == "goto" for s in sch.segments):
        return []
    trackers = [o for o in observers if isinstance(o, MarkerSource)]
    if not trackers:
        raise InputError(
            "goto and path steps need a live marker tracker (--tracker fake|stereo)",
            field="--tracker",
        )
    arm = compiled.arm
    warm(arm)  # a loop primes the next one with IK during the run: nothing to build then
    lo, hi = (np.asarray(x, dtype=float) for x in arm.pressure_range_kpa())
    hi = np.minimum(hi, np.asarray(sch.max_pressure_kpa, dtype=float))
    step = _max_step(sch, time_scale)
    segs, loops = [], []
    prev = None
    for seg in sch.segments:
        if seg.kind != "goto":
            segs.append(seg)
            prev = None if seg.kind != "vent" or np.any(seg.end_kpa) else prev
            continue
        t = seg.tags
        settings = LoopSettings(
            tolerance_mm=t["tolerance_mm"],
            max_iterations=t["max_iterations"],
            max_step_kpa=step,
            hold_s=t["hold_s"],
        )
        loop = TipLoop(
            arm,
            np.asarray(t["tip_mm"]),
            seg.end_kpa,
            lo,
            hi,
            settings=settings,
            ik_residual_mm=t["ik_residual_mm"],
            rate_hz=sch.rate_hz,
            time_scale=time_scale,
            label=seg.label,
            open_loop=t["open_loop"],
        )
        if prev is not None:
            prev.next_loop = loop
        trackers[0].add_listener(loop.on_markers)
        loops.append(loop)
        segs.append(dataclasses.replace(seg, live=loop))
        prev = loop
    compiled.schedule = dataclasses.replace(sch, segments=tuple(segs))
    return loops
