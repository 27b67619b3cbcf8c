"""Inverse kinematics: a target tip position (mm) -> chamber pressures (kPa) in range.

Damped least squares (Levenberg-Marquardt) on the pressures with the analytic Jacobian of the
tip through the calibration, bounded to each chamber's calibrated range by projection (a
chamber sitting on a bound whose descent direction points outward is frozen for the step).
Several starts run together as one vectorized batch: the pressures of the ``starts`` samples
of a seeded table whose tips are nearest the target (the table is built once per arm).

A target the arm cannot reach converges to the nearest reachable point found (a local
minimum of the distance over the calibrated box): ``reachable`` is then false and
``residual_mm`` is the distance left. ``armctl reach`` still exits 0 with that answer.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from armctl.errors import InputError

DEFAULT_TOL_MM = 1e-3


@dataclass(frozen=True)
class IKResult:
    target_mm: np.ndarray  # (3,)
    pressures_kpa: np.ndarray  # (n_ch,)
    tip_mm: np.ndarray  # (3,)
    residual_mm: float
    reachable: bool
    iterations: int
    tol_mm: float

    def to_dict(self) -> dict:
        return {
            "target_mm": self.target_mm.tolist(),
            "pressures_kpa": self.pressures_kpa.tolist(),
            "tip_mm": self.tip_mm.tolist(),
            "residual_mm": float(self.residual_mm),
            "reachable": bool(self.reachable),
            "tol_mm": float(self.tol_mm),
            "iterations": int(self.iterations),
        }


class StartTable:
    """Seeded samples of the pressure box and their tips, to pick starting points."""

    def __init__(self, arm, n: int = 4096, seed: int = 12345) -> None:
        lo, hi = arm.pressure_range_kpa()
        rng = np.random.default_rng(seed)
        p = lo + (hi - lo) * rng.random((n, arm.n_chambers))
        p[0] = lo  # the rest shape
        self.pressures = p
        self.tips = arm.tips_from_pressures(p)
        self._half_sq = 0.5 * np.einsum("ij,ij->i", self.tips, self.tips)

    def nearest(self, target: np.ndarray, k: int) -> np.ndarray:
        """Pressures of the k samples whose tips are nearest ``target``, nearest first."""
        # |x - t|^2 / 2 = |x|^2 / 2 - x.t + |t|^2 / 2, the last term common to all
        d = self._half_sq - self.tips @ target
        k = min(k, d.size)
        idx = np.argpartition(d, k - 1)[:k]
        return self.pressures[idx[np.argsort(d[idx])]]


def _table(arm) -> StartTable:
    if getattr(arm, "_ik_table", None) is None:
        arm._ik_table = StartTable(arm)
    return arm._ik_table


def solve(
    arm,
    target_mm,
    *,
    tol_mm: float = DEFAULT_TOL_MM,
    starts: int = 4,
    max_iter: int = 200,
    initial_kpa=None,
) -> IKResult:
    """Pressures whose predicted tip is ``target_mm`` (3,), within the calibrated range.

    ``tol_mm``: the residual at or below which the target counts as reached. ``starts``:
    how many starting points run together. ``initial_kpa``: optional extra start (n_ch,).
    """
    target = np.asarray(target_mm, dtype=float)
    if target.shape != (3,) or not np.all(np.isfinite(target)):
        raise InputError("the target must be three finite numbers (x, y, z in mm)",
                         field="target_mm")
    if not (tol_mm > 0 and np.isfinite(tol_mm)):
        raise InputError("the tolerance must be a positive number", field="tol_mm")
    lo, hi = arm.pressure_range_kpa()
    p = _table(arm).nearest(target, max(int(starts), 1))
    if initial_kpa is not None:
        p0 = arm.check_pressures(np.asarray(initial_kpa, dtype=float), field="initial_kpa")
        p = np.vstack([p0[None, :], p])
    stop = 0.01 * tol_mm  # polish a little below the tolerance (converges quadratically)
    tip, jac = arm.jacobian_pressures(p, check=False)
    err_v = target - tip
    err = np.sqrt(np.einsum("ij,ij->i", err_v, err_v))
    mu = np.full(err.shape, 1e-6)
    eye = np.eye(3)
    it = 0
    stalled = np.zeros(err.shape, dtype=bool)
    while it < max_iter:
        if err.min() <= stop or stalled.all():
            break
        it += 1
        # freeze chambers on a bound whose descent direction (J^T e) points outward
        grad = np.einsum("sij,si->sj", jac, err_v)
        free = ~(((p <= lo) & (grad < 0)) | ((p >= hi) & (grad > 0)))
        jf = jac * free[:, None, :]
        jjt = jf @ np.swapaxes(jf, 1, 2)
        scale = np.trace(jjt, axis1=1, axis2=2) / 3.0 + 1e-30
        y = np.linalg.solve(jjt + (mu * scale)[:, None, None] * eye, err_v[..., None])
        p_new = np.clip(p + (np.swapaxes(jf, 1, 2) @ y)[..., 0], lo, hi)
        tip_n, jac_n = arm.jacobian_pressures(p_new, check=False)
        ev_n = target - tip_n
        err_n = np.sqrt(np.einsum("ij,ij->i", ev_n, ev_n))
        better = err_n < err
        gain = np.where(better, err - err_n, 0.0)
        # a start has stalled when steps no longer help (tiny gain or huge damping)
        stalled = (~better & (mu > 1e6)) | (better & (gain <= 1e-12 * (err + 1e-12)))
        p = np.where(better[:, None], p_new, p)
        tip = np.where(better[:, None], tip_n, tip)
        jac = np.where(better[:, None, None], jac_n, jac)
        err_v = np.where(better[:, None], ev_n, err_v)
        err = np.where(better, err_n, err)
        mu = np.where(better, np.maximum(mu * 0.1, 1e-12), mu * 10.0)
    best = int(np.argmin(err))
    return IKResult(
        target_mm=target,
        pressures_kpa=p[best].copy(),
        tip_mm=tip[best].copy(),
        residual_mm=float(err[best]),
        reachable=bool(err[best] <= tol_mm),
        iterations=it,
        tol_mm=float(tol_mm),
    )
