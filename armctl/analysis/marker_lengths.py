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
    from scipy.optimize import least_squares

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
