"""The search of :mod:`armctl.model.ik`: start tables (a seeded table of the pressure box and
a cached cloud of the workspace, per arm) and the bounded Levenberg-Marquardt iterations run
from them. :mod:`armctl.model.ik_min_pressure` polishes its SLSQP answers with the same
iterations from the same cloud."""

from __future__ import annotations

import math
import weakref
from typing import Any

import numpy as np

from armctl.model.workspace import sample_pressures

RETRY_SAMPLES = 65536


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
