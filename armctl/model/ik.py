"""Inverse kinematics: a target tip position (mm) -> chamber pressures (kPa) in range.

Damped least squares (Levenberg-Marquardt) on the pressures with the analytic Jacobian of the
tip through the calibration, bounded to each chamber's calibrated range by projection (a
chamber sitting on a bound whose descent direction points outward is frozen for the step).
The iterations run on one configuration at a time in plain floats
(:mod:`armctl.model.single`, the same formulas as the vectorized kernels), which is ~10x
cheaper than numpy calls on 6-element arrays.

Starts, in two rounds, each tried nearest first until one reaches the tolerance:

1. ``starts`` (4) samples of a seeded 4096-sample table whose tips are nearest the target
   (plus ``initial_kpa`` first when given): nearly every reachable target is solved here.
2. Only when round 1 did not reach the target: ``retry_starts`` (64) samples of a larger
   cached cloud of the workspace (65,536 samples drawn like ``armctl workspace``'s: the box's
   corners, its faces and its inside; built once per arm, ~0.1 s) whose tips are nearest the
   target. Near the rest pose most nearby samples sit at low pressures on the box's corner,
   where the distance has local minima; deeper starts among the nearest samples escape them.

A target that no start reaches is unreachable: the answer is the nearest reachable point
found (a local minimum of the distance over the calibrated box), ``reachable`` is false and
``residual_mm`` is the distance left. ``armctl reach`` still exits 0 with that answer.

Objectives (``objective``): ``any`` (default) returns the first solution found, which may
co-pressurise every chamber. ``min-pressure`` returns, among solutions that reach the target,
the one with the least total pressure sum(p) (kPa): SLSQP (scipy) minimises sum(p) subject to
tip(p) = target and the calibrated bounds, from the ``any`` solution, from the nearest
cloud samples with the lowest total pressure and from the nearest samples with at most two
chambers per segment pressurised (:mod:`armctl.model.ik_min_pressure`); each result is
polished by the least-squares iterations to the tolerance, and the lowest total that reaches
the target wins (never higher than the ``any`` solution's).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from armctl.errors import InputError
from armctl.model.ik_min_pressure import least_pressure
from armctl.model.ik_search import RETRY_SAMPLES as RETRY_SAMPLES
from armctl.model.ik_search import _cloud, _Search, _table
from armctl.model.ik_search import warm as warm

DEFAULT_TOL_MM = 1e-3
DEFAULT_STARTS = 4
RETRY_STARTS = 64
OBJECTIVES = ("any", "min-pressure")


@dataclass(frozen=True)
class IKResult:
    target_mm: np.ndarray  # (3,)
    pressures_kpa: np.ndarray  # (n_ch,)
    tip_mm: np.ndarray  # (3,)
    residual_mm: float
    reachable: bool
    iterations: int
    tol_mm: float
    objective: str = "any"

    @property
    def total_pressure_kpa(self) -> float:
        return float(np.sum(self.pressures_kpa))

    def to_dict(self) -> dict:
        return {
            "target_mm": self.target_mm.tolist(),
            "pressures_kpa": self.pressures_kpa.tolist(),
            "tip_mm": self.tip_mm.tolist(),
            "residual_mm": float(self.residual_mm),
            "reachable": bool(self.reachable),
            "tol_mm": float(self.tol_mm),
            "iterations": int(self.iterations),
            "objective": self.objective,
            "total_pressure_kpa": self.total_pressure_kpa,
        }


def _rows(a: np.ndarray) -> list[list[float]]:
    return [[float(v) for v in row] for row in a]


def _check(arm, target_mm, tol_mm: float, objective: str) -> np.ndarray:
    target = np.asarray(target_mm, dtype=float)
    if target.shape != (3,) or not np.all(np.isfinite(target)):
        raise InputError(
            "the target must be three finite numbers (x, y, z in mm)", field="target_mm"
        )
    if not (tol_mm > 0 and np.isfinite(tol_mm)):
        raise InputError("the tolerance must be a positive number", field="tol_mm")
    if objective not in OBJECTIVES:
        raise InputError(
            f"unknown objective {objective!r} (choose from {', '.join(OBJECTIVES)})",
            field="objective",
        )
    return target


def solve(
    arm,
    target_mm,
    *,
    tol_mm: float = DEFAULT_TOL_MM,
    starts: int = DEFAULT_STARTS,
    retry_starts: int = RETRY_STARTS,
    max_iter: int = 200,
    initial_kpa=None,
    objective: str = "any",
) -> IKResult:
    """Pressures whose predicted tip is ``target_mm`` (3,), within the calibrated range.

    ``tol_mm``: the residual at or below which the target counts as reached. ``starts``: how
    many starting points (nearest table samples) round 1 may try, nearest first, until one
    reaches the tolerance; ``retry_starts``: how many nearest samples of the workspace cloud
    round 2 tries when round 1 did not (0: no round 2). An unreachable target tries them all
    and keeps the nearest point. ``initial_kpa``: an extra first start (n_ch,).
    ``objective``: ``any`` or ``min-pressure`` (module doc).
    """
    target = _check(arm, target_mm, tol_mm, objective)
    sa = arm.single
    first = _rows(_table(arm).nearest(target, max(starts, 1)))
    if initial_kpa is not None:
        p0 = arm.check_pressures(np.asarray(initial_kpa, dtype=float), field="initial_kpa")
        first.insert(0, [float(v) for v in p0])
    search = _Search(sa, [float(v) for v in target], float(tol_mm), max_iter)
    if not search.run(first) and retry_starts > 0:
        search.run(_rows(_cloud(arm).nearest(target, retry_starts)))
    assert search.best is not None  # round 1 always has a start
    p, tip, err = search.best
    res = IKResult(
        target_mm=target,
        pressures_kpa=np.array(p),
        tip_mm=np.array(tip),
        residual_mm=float(err),
        reachable=bool(err <= tol_mm),
        iterations=search.iterations,
        tol_mm=float(tol_mm),
    )
    if objective == "min-pressure":
        return least_pressure(arm, res, search, max_iter)
    return res
