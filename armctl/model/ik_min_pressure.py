"""The ``min-pressure`` IK objective: among the pressures that reach a target, the least total.

minimise sum(p) (kPa)  subject to  tip(p) = target,  lo <= p <= hi

by SLSQP (scipy) with the analytic Jacobian of the tip, from several starts: the ``any``
solution, and the nearest samples of the workspace cloud with the lowest total pressure (a
redundant arm's solutions form a 3-D set per target, with several local minima of the total).
Every SLSQP result is polished by the bounded least-squares iterations of
:mod:`armctl.model.ik` to the tolerance (SLSQP's equality constraint is met to ~1e-8 mm,
not necessarily below a tight ``tol_mm``), and only results that then reach the target count.
The lowest total wins, so the answer is never above the ``any`` solution's total; a target no
start reaches keeps the ``any`` answer (the nearest point found) unchanged.
"""

from __future__ import annotations

import dataclasses
import weakref

import numpy as np

from armctl.model.ik_search import StartTable, _cloud, _lm

CANDIDATES = 512  # nearest cloud samples considered for extra starts ...
LOW_STARTS = 6  # ... of which this many with the lowest total pressure are tried
SPARSE_SAMPLES = 32768
SPARSE_STARTS = 6  # nearest samples of the sparse cloud tried

_SPARSE: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def sparse_pressures(arm, n: int = SPARSE_SAMPLES, seed: int = 11) -> np.ndarray:
    """Seeded samples where each segment has at most two chambers above their lower bound
    (none, one or two adjacent, uniformly among the 7 patterns), the others at it."""
    lo, hi = arm.pressure_range_kpa()
    rng = np.random.default_rng(seed)
    patterns = np.array(
        [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0], [0, 1, 1], [1, 0, 1]], bool
    )
    mask = patterns[rng.integers(0, len(patterns), (n, arm.n_segments))].reshape(n, -1)
    return lo + (hi - lo) * rng.random((n, arm.n_chambers)) * mask


def _sparse(arm):
    t = _SPARSE.get(arm)
    if t is None:
        t = _SPARSE[arm] = StartTable(arm, pressures=sparse_pressures(arm))
    return t


def _slsqp(arm, target: np.ndarray, p0: np.ndarray, lo: np.ndarray, hi: np.ndarray):
    from scipy.optimize import minimize  # lazy: scipy (~0.3 s), only for objective min-pressure

    sa = arm.single
    ones = np.ones(len(p0))

    def cons(p):
        return np.asarray(sa.tip_pressures(p.tolist())) - target

    def cons_jac(p):
        return np.asarray(sa.tip_and_jacobian_pressures(p.tolist())[1])

    sol = minimize(
        lambda p: float(np.sum(p)),
        p0,
        jac=lambda p: ones,
        method="SLSQP",
        bounds=list(zip(lo, hi, strict=True)),
        constraints=[{"type": "eq", "fun": cons, "jac": cons_jac}],
        options={"maxiter": 200, "ftol": 1e-10},
    )
    return np.clip(sol.x, lo, hi), int(sol.nit)


SNAP_KPA = 1e-6


def _snap(sa, target: np.ndarray, q: list[float], tip, err: float, tol_mm: float):
    """Chambers within SNAP_KPA of their lower bound put on it when the target stays
    reached (the polish leaves 1e-13 kPa where SLSQP had the bound)."""
    lo = sa.lo
    snapped = [lo[j] if lo[j] < v <= lo[j] + SNAP_KPA else v for j, v in enumerate(q)]
    if snapped == q:
        return q, tip, err
    t = sa.tip_pressures(snapped)
    e = float(np.linalg.norm(np.subtract(t, target)))
    return (snapped, t, e) if e <= tol_mm else (q, tip, err)


def least_pressure(arm, first, search, max_iter: int):
    """The min-pressure answer from the ``any`` answer ``first`` (an IKResult) and the
    ``_Search`` that found it."""
    if not first.reachable:
        return dataclasses.replace(first, objective="min-pressure")
    lo, hi = arm.pressure_range_kpa()
    target = first.target_mm
    cloud = _cloud(arm)
    near = cloud.pressures[cloud.nearest_index(target, CANDIDATES)]
    low = near[np.argsort(near.sum(axis=1), kind="stable")[:LOW_STARTS]]
    sparse = _sparse(arm).nearest(target, SPARSE_STARTS)
    sa = arm.single
    best = (first.total_pressure_kpa, first.pressures_kpa, first.tip_mm, first.residual_mm)
    iterations = first.iterations
    for p0 in [first.pressures_kpa, *low, *sparse]:
        p, nit = _slsqp(arm, target, np.asarray(p0, dtype=float), lo, hi)
        iterations += nit
        q, tip, err, it = _lm(sa, target.tolist(), p.tolist(), sa.lo, sa.hi, search.stop, max_iter)
        iterations += it
        q, tip, err = _snap(sa, target, q, tip, err, first.tol_mm)
        total = float(np.sum(q))
        if err <= first.tol_mm and total < best[0]:
            best = (total, np.array(q), np.array(tip), float(err))
    return dataclasses.replace(
        first,
        pressures_kpa=best[1],
        tip_mm=best[2],
        residual_mm=best[3],
        iterations=iterations,
        objective="min-pressure",
    )
