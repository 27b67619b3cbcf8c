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

import math
import weakref
from dataclasses import dataclass
from typing import Any

import numpy as np

from armctl.errors import InputError

DEFAULT_TOL_MM = 1e-3
DEFAULT_STARTS = 4
RETRY_STARTS = 64
RETRY_SAMPLES = 65536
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


class StartTable:
    """Samples of the pressure box and their tips, to pick starting points: seeded uniform
    ones (with the rest shape first), or the given ``pressures``."""

    def __init__(self, arm, n: int = 4096, seed: int = 12345, pressures=None) -> None:
        if pressures is None:
            lo, hi = arm.pressure_range_kpa()
            rng = np.random.default_rng(seed)
            pressures = lo + (hi - lo) * rng.random((n, arm.n_chambers))
            pressures[0] = lo  # the rest shape
        self.pressures = np.asarray(pressures, dtype=float)
        self.tips = arm.tips_from_pressures(self.pressures)
        self._half_sq = 0.5 * np.einsum("ij,ij->i", self.tips, self.tips)

    def nearest_index(self, target: np.ndarray, k: int) -> np.ndarray:
        """Rows of the k samples whose tips are nearest ``target``, nearest first."""
        # |x - t|^2 / 2 = |x|^2 / 2 - x.t + |t|^2 / 2, the last term common to all
        d = self._half_sq - self.tips @ target
        k = min(k, d.size)
        idx = np.argpartition(d, k - 1)[:k]
        return idx[np.argsort(d[idx])]

    def nearest(self, target: np.ndarray, k: int) -> np.ndarray:
        """Pressures of the k samples whose tips are nearest ``target``, nearest first."""
        return self.pressures[self.nearest_index(target, k)]


_TABLES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
_CLOUDS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _table(arm) -> StartTable:
    """The per-arm table of round 1 (built on first use)."""
    t = _TABLES.get(arm)
    if t is None:
        t = _TABLES[arm] = StartTable(arm)
    return t


def _cloud(arm) -> StartTable:
    """The per-arm workspace cloud of round 2 (built on first use)."""
    c = _CLOUDS.get(arm)
    if c is None:
        from armctl.model.workspace import sample_pressures

        c = _CLOUDS[arm] = StartTable(arm, pressures=sample_pressures(arm, RETRY_SAMPLES, seed=7))
    return c


def warm(arm) -> None:
    """Build the arm's start table and workspace cloud now (both are cached per arm), so that
    no later solve pays for them: e.g. before a run whose loop thread may call IK."""
    _table(arm)
    _cloud(arm)


def _solve3(a, r):
    """Solve the symmetric positive definite 3x3 system a x = r (Cramer's rule)."""
    (a00, a01, a02), (_, a11, a12), (_, _, a22) = a
    c00 = a11 * a22 - a12 * a12
    c01 = a02 * a12 - a01 * a22
    c02 = a01 * a12 - a02 * a11
    det = a00 * c00 + a01 * c01 + a02 * c02
    c11 = a00 * a22 - a02 * a02
    c12 = a01 * a02 - a00 * a12
    c22 = a00 * a11 - a01 * a01
    r0, r1, r2 = r
    return (
        (c00 * r0 + c01 * r1 + c02 * r2) / det,
        (c01 * r0 + c11 * r1 + c12 * r2) / det,
        (c02 * r0 + c12 * r1 + c22 * r2) / det,
    )


def _lm(sa, target, p, lo, hi, stop: float, max_iter: int):
    """Bounded Levenberg-Marquardt from one start: (p, tip, err, iterations)."""
    n = len(p)
    tx, ty, tz = target
    tip, jac = sa.tip_and_jacobian_pressures(p)
    e = (tx - tip[0], ty - tip[1], tz - tip[2])
    err = math.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2])
    mu = 1e-6
    it = 0
    j0, j1, j2 = jac
    while it < max_iter and err > stop:
        it += 1
        cols = []
        for j in range(n):
            g = j0[j] * e[0] + j1[j] * e[1] + j2[j] * e[2]  # descent direction J^T e
            if (p[j] <= lo[j] and g < 0.0) or (p[j] >= hi[j] and g > 0.0):
                continue  # frozen on its bound for this step
            cols.append(j)
        a00 = a01 = a02 = a11 = a12 = a22 = 0.0
        for j in cols:
            x, y, z = j0[j], j1[j], j2[j]
            a00 += x * x
            a01 += x * y
            a02 += x * z
            a11 += y * y
            a12 += y * z
            a22 += z * z
        scale = (a00 + a11 + a22) / 3.0
        if scale <= 0.0:
            break
        dmp = mu * scale
        y0, y1, y2 = _solve3(
            ((a00 + dmp, a01, a02), (a01, a11 + dmp, a12), (a02, a12, a22 + dmp)), e
        )
        p_new = list(p)
        for j in cols:
            v = p[j] + j0[j] * y0 + j1[j] * y1 + j2[j] * y2
            p_new[j] = lo[j] if v < lo[j] else (hi[j] if v > hi[j] else v)
        tip_n, jac_n = sa.tip_and_jacobian_pressures(p_new)
        e_n = (tx - tip_n[0], ty - tip_n[1], tz - tip_n[2])
        err_n = math.sqrt(e_n[0] * e_n[0] + e_n[1] * e_n[1] + e_n[2] * e_n[2])
        if err_n < err:
            gain = err - err_n
            p, tip, e, err = p_new, tip_n, e_n, err_n
            j0, j1, j2 = jac_n
            mu = max(mu * 0.1, 1e-12)
            if gain <= 1e-12 * (err + 1e-12):
                break  # converged to a point it cannot improve (the nearest reachable)
        else:
            mu *= 10.0
            if mu > 1e6:
                break
    return p, tip, err, it


class _Search:
    """LM runs from successive starts, keeping the nearest point found."""

    def __init__(self, sa, target: list[float], tol_mm: float, max_iter: int) -> None:
        self.sa, self.target, self.tol, self.max_iter = sa, target, tol_mm, max_iter
        self.stop = 0.01 * tol_mm  # polish a little below the tolerance (quadratic)
        self.best: tuple[Any, Any, float] | None = None
        self.iterations = 0

    @property
    def reached(self) -> bool:
        return self.best is not None and self.best[2] <= self.tol

    def run(self, starts) -> bool:
        """Try ``starts`` (rows of pressures) in order until one reaches the tolerance."""
        sa = self.sa
        for p0 in starts:
            p, tip, err, it = _lm(sa, self.target, p0, sa.lo, sa.hi, self.stop, self.max_iter)
            self.iterations += it
            if self.best is None or err < self.best[2]:
                self.best = (p, tip, err)
            if err <= self.tol:
                return True
        return False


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
        from armctl.model.ik_min_pressure import least_pressure

        return least_pressure(arm, res, search, max_iter)
    return res
