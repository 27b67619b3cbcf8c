"""Chamber lengths from measured marker positions, by inverting the kinematics per segment.

Segment i's end marker (``s{i}_end``; ``tip`` for the last segment) fixes three numbers, and a
segment has three chamber lengths, so each segment is solved in turn from the base: with
segments 1..i-1 at their solved lengths, segment i's lengths are those whose forward
kinematics (the model's, dead sections included) puts the end of segment i at its marker.
Solved by ``scipy.optimize.least_squares`` from a start guess (the model's lengths at the
commanded pressures); the residual says how well the marker was matched.
"""

from __future__ import annotations

from typing import Any

import numpy as np


def segment_marker_names(n_segments: int) -> list[str]:
    return [f"s{i + 1}_end" for i in range(n_segments - 1)] + ["tip"]


def solve_lengths(
    arm: Any, markers_mm: np.ndarray, guess_mm: np.ndarray, segments: list[int] | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Chamber lengths (n_ch,) matching marker positions (n_seg, 3) (NaN rows = unknown).

    Segments whose marker is unknown (and every later one) keep the guess. Returns
    (lengths_mm, residual_mm per segment).
    """
    from scipy.optimize import least_squares  # lazy: scipy (~0.3 s), only when lengths are solved

    n_seg = int(arm.n_segments)
    lengths = np.array(guess_mm, dtype=float).copy()
    resid = np.full(n_seg, np.nan)
    todo = range(n_seg) if segments is None else sorted(s - 1 for s in segments)
    lo = 0.2 * lengths.min()
    for i in todo:
        target = np.asarray(markers_mm[i], dtype=float)
        if not np.isfinite(target).all():
            break
        sl = slice(3 * i, 3 * i + 3)

        def f(x: np.ndarray, i: int = i, sl: slice = sl, target: np.ndarray = target) -> np.ndarray:
            trial = lengths.copy()
            trial[sl] = x
            fw = arm.forward_lengths(trial)
            end = fw.tip_mm if i == n_seg - 1 else np.asarray(fw.frames)[i, :3, 3]
            return np.asarray(end, dtype=float) - target

        x0 = lengths[sl]
        sol = least_squares(f, x0, bounds=(lo, np.inf), x_scale=10.0, xtol=1e-10, ftol=1e-10)
        lengths[sl] = sol.x
        resid[i] = float(np.linalg.norm(sol.fun))
    return lengths, resid


def solve_lengths_batch(
    arm: Any,
    markers_mm: np.ndarray,
    guess_mm: np.ndarray,
    iterations: int = 60,
    tol_mm: float = 1e-7,
) -> tuple[np.ndarray, np.ndarray]:
    """Vectorized :func:`solve_lengths` for W configurations at once.

    ``markers_mm`` (W, n_seg, 3), ``guess_mm`` (W, n_ch). Levenberg-Marquardt per segment
    (3x3 systems, finite-difference Jacobian from batched forward kinematics), base first.
    Returns (lengths (W, n_ch), residual_mm (W, n_seg)).
    """
    n_seg = int(arm.n_segments)
    L = np.array(guess_mm, dtype=float).copy()
    W = L.shape[0]
    resid = np.full((W, n_seg), np.nan)
    floor = 0.2 * float(np.min(L)) if L.size else 1.0
    h = 1e-5

    def end_of(lengths: np.ndarray, i: int) -> np.ndarray:
        fw = arm.forward_lengths(lengths)
        if i == n_seg - 1:
            return np.asarray(fw.tip_mm, dtype=float)
        return np.asarray(fw.frames, dtype=float)[:, i, :3, 3]

    for i in range(n_seg):
        target = np.asarray(markers_mm[:, i], dtype=float)
        ok = np.isfinite(target).all(axis=1)
        if not ok.any():
            break
        sl = slice(3 * i, 3 * i + 3)
        lam = np.full(W, 1e-3)
        r = end_of(L, i) - target
        cost = np.einsum("wi,wi->w", r, r)
        for _ in range(iterations):
            J = np.empty((W, 3, 3))
            for k in range(3):
                Lk = L.copy()
                Lk[:, 3 * i + k] += h
                J[:, :, k] = (end_of(Lk, i) - (r + target)) / h
            JtJ = np.einsum("wik,wil->wkl", J, J)
            g = np.einsum("wik,wi->wk", J, r)
            A = JtJ + lam[:, None, None] * (
                np.eye(3) * (np.einsum("wkk->wk", JtJ)[:, :, None] + 1e-9)
            )
            step = np.linalg.solve(A, -g[..., None])[..., 0]
            step[~ok] = 0.0
            Ln = L.copy()
            Ln[:, sl] = np.maximum(L[:, sl] + step, floor)
            rn = end_of(Ln, i) - target
            cn = np.einsum("wi,wi->w", rn, rn)
            better = (cn < cost) & ok
            L[better] = Ln[better]
            r[better] = rn[better]
            cost[better] = cn[better]
            lam = np.where(better, lam * 0.3, lam * 10.0)
            if np.all(np.sqrt(cost[ok]) < tol_mm) or np.all(np.abs(step[ok]) < 1e-10):
                break
        resid[:, i] = np.where(ok, np.sqrt(cost), np.nan)
        if not ok.all():
            break
    return L, resid
