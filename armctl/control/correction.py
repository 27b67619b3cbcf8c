"""The numerical core of the closed loop: damped, bounded corrections and the Broyden update.

Pure functions on small numpy arrays (no I/O, no threads), so they are tested directly.

* :func:`damped_step`: the pressure change ``dp`` that moves the tip by ``e`` (mm) to first
  order, ``J dp ~ e``, as damped least squares (Levenberg-Marquardt, the minimum-norm solution
  ``J^T (J J^T + lambda I)^-1 e``), scaled by a gain, with every chamber kept inside
  ``[lo, hi]`` (a chamber that would leave its box is pinned there and the others solved
  again) and the largest change capped at ``max_kpa``. With ``floor_kpa``, chambers below it
  are first lifted towards it in the null space of ``J`` (the arm is redundant: six chambers
  for three coordinates), which leaves the tip where it is to first order and keeps chambers
  out of the regulators' venting range near 0 kPa, where they cannot be controlled.
* :func:`broyden_update`: Broyden's rank-one ("good") update of the tip/pressure Jacobian from
  one observed move ``(dp, dy)``: the smallest change of ``J`` with ``J_new dp = dy``.
"""

from __future__ import annotations

import numpy as np


def damped_step(
    jac: np.ndarray,
    error_mm: np.ndarray,
    p_kpa: np.ndarray,
    lo_kpa: np.ndarray,
    hi_kpa: np.ndarray,
    *,
    damping: float,
    gain: float = 1.0,
    max_kpa: float | None = None,
    floor_kpa: np.ndarray | float | None = None,
) -> np.ndarray:
    """A pressure change (n_ch,) towards ``p + dp`` with ``jac @ dp ~ gain * error_mm``.

    ``damping`` is relative: lambda = damping * trace(J J^T) / 3. The result satisfies
    ``lo <= p + dp <= hi`` and ``max |dp| <= max_kpa`` exactly.
    """
    jac = np.asarray(jac, dtype=float)
    e = gain * np.asarray(error_mm, dtype=float)
    p = np.asarray(p_kpa, dtype=float)
    lo = np.asarray(lo_kpa, dtype=float)
    hi = np.asarray(hi_kpa, dtype=float)
    n = p.size
    free = np.ones(n, dtype=bool)
    dp = np.zeros(n)
    if floor_kpa is not None:  # redundancy: lift chambers off the floor in J's null space
        lift = np.maximum(np.asarray(floor_kpa, dtype=float) - p, 0.0)
        if lift.any():
            proj = np.eye(n) - np.linalg.pinv(jac) @ jac
            dp = proj @ lift
            p = p + dp
            e = e - jac @ dp  # ~0: the lift leaves the tip where it is, to first order
    step = np.zeros(n)
    for _ in range(n + 1):
        jf = jac[:, free]
        if jf.shape[1] == 0:
            break
        a = jf @ jf.T
        lam = damping * max(float(np.trace(a)) / 3.0, 1e-12)
        # the chambers pinned on a bound contribute their pinned move to the residual
        r = e - jac[:, ~free] @ step[~free]
        step[free] = jf.T @ np.linalg.solve(a + lam * np.eye(a.shape[0]), r)
        new = p + step
        out = free & ((new < lo) | (new > hi))
        if not out.any():
            break
        step[out] = np.clip(new[out], lo[out], hi[out]) - p[out]
        free &= ~out
    p0 = np.asarray(p_kpa, dtype=float)
    dp = np.clip(p + step, lo, hi) - p0
    if max_kpa is not None:
        big = float(np.max(np.abs(dp))) if dp.size else 0.0
        if big > max_kpa:
            dp *= max_kpa / big
    return dp


def broyden_update(
    jac: np.ndarray, dp_kpa: np.ndarray, dy_mm: np.ndarray, *, weight: float = 1.0
) -> np.ndarray:
    """``J + weight * (dy - J dp) dp^T / (dp^T dp)``; ``J`` unchanged when ``dp`` is 0."""
    jac = np.asarray(jac, dtype=float)
    dp = np.asarray(dp_kpa, dtype=float)
    dy = np.asarray(dy_mm, dtype=float)
    nn = float(dp @ dp)
    if nn <= 0.0:
        return jac.copy()
    return jac + weight * np.outer(dy - jac @ dp, dp) / nn


def condition_number(jac: np.ndarray) -> float:
    """Ratio of the largest to the smallest singular value (inf when rank-deficient)."""
    s = np.linalg.svd(np.asarray(jac, dtype=float), compute_uv=False)
    return float(s[0] / s[-1]) if s[-1] > 0 else float("inf")
