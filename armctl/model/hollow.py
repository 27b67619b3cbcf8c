"""The hollow around the arm's axis (the paper's Fig. 3), as a 3-D region: per height slice.

The cloud's z range is cut into ``HOLLOW_SLICES`` slices of equal height (half-open, the top
one closed). In each slice, ``radius_mm`` is the smallest distance of a tip from the z axis:
the disc of that radius around the axis at that height holds no tip, so the hollow is the
solid of revolution {(x, y, z): hypot(x, y) < radius(z)} made of those discs. A slice counts
as hollow when its tips (at least ``MIN_SLICE_TIPS``) surround the axis (the axis lies inside
their convex hull seen from above: no angular gap of half a turn between neighbouring tips)
and stay farther than ``AXIS_REACHED_MM`` from it; where the tip comes that close the axis is
reachable at that height.

From samples alone each radius can only be too large (a sparse slice misses the tips nearest
the axis). :func:`refine_hollow` lowers it to the nearest approach the descent finds: from the
samples nearest the axis in each third of the turn, and then from the neighbouring slices'
best configurations moved to its middle height (continuation: the hollow's wall is
continuous in height), projected gradient descent of the distance from the axis: each
iteration tries a step down its gradient and one along the directions that keep the height,
and keeps the nearer of those that get nearer and stay in the slice. The analytic Jacobian,
all starts in one batch. Last, for every slice still hollow, the IK
(:func:`armctl.model.ik.solve`, 0.25 mm, 4 retry starts) is asked for the axis point at the
slice's middle height: where it reaches it, the slice is not hollow.

The summary: ``radius_mm`` and ``centre_mm`` of the widest hollow slice between the base and
the tip at rest (the ``span``; any hollow slice if none lies there), ``z_range_mm`` of the
run of consecutive hollow slices around it, the slice height ``slice_mm``, and ``profile``:
every slice's ``z_mm`` [bottom, top], ``radius_mm`` (null without tips), ``enclosed`` and
``hollow``.
"""

from __future__ import annotations

import numpy as np

HOLLOW_SLICES = 64
AXIS_REACHED_MM = 0.5
MIN_SLICE_TIPS = 8  # fewer tips in a slice say nothing about what they surround
STARTS_PER_THIRD = 3  # samples nearest the axis per slice and third of the turn
CONTINUATION_SWEEPS = 3
AXIS_TOL_MM = 0.25  # the IK check of a hollow slice's axis point (module doc) ...
AXIS_RETRY = 4  # ... with this many retry starts


def slice_index(edges: np.ndarray, z: np.ndarray) -> np.ndarray:
    """The slice of each height (half-open slices, the top one closed; clipped)."""
    return np.clip(np.searchsorted(edges, z, side="right") - 1, 0, len(edges) - 2)


def _edges(z: np.ndarray, slices: int) -> np.ndarray:
    zmin, zmax = float(z.min()), float(z.max())
    return np.linspace(zmin, max(zmax, zmin + 1e-9), slices + 1)


def _enclosed(tips: np.ndarray, k: np.ndarray, slices: int) -> np.ndarray:
    """Per slice: do its tips (at least MIN_SLICE_TIPS) surround the axis (no angular gap of
    half a turn or more between neighbours)?"""
    ang = np.arctan2(tips[:, 1], tips[:, 0])
    order = np.lexsort((ang, k))
    ks, a = k[order], ang[order]
    out = np.zeros(slices, bool)
    bounds = np.searchsorted(ks, np.arange(slices + 1))
    for i in range(slices):
        s = a[bounds[i] : bounds[i + 1]]
        if s.size >= MIN_SLICE_TIPS:
            gaps = np.diff(np.concatenate([s, s[:1] + 2 * np.pi]))
            out[i] = bool(gaps.max() < np.pi)
    return out


def summary(
    edges: np.ndarray,
    radius: np.ndarray,
    enclosed: np.ndarray,
    span: tuple[float, float] | None,
) -> dict:
    """The hollow dict (module doc) from the per-slice radii."""
    hollow = enclosed & np.isfinite(radius) & (radius > AXIS_REACHED_MM)
    mid = 0.5 * (edges[:-1] + edges[1:])
    dz = float(edges[1] - edges[0])
    pick = hollow.copy()
    if span is not None:
        pick &= (edges[1:] >= span[0]) & (edges[:-1] <= span[1])
    if not pick.any():
        pick = hollow
    out: dict = {
        "radius_mm": 0.0,
        "centre_mm": None,
        "z_range_mm": None,
        "slice_mm": dz,
        "profile": [
            {
                "z_mm": [float(edges[i]), float(edges[i + 1])],
                "radius_mm": float(radius[i]) if np.isfinite(radius[i]) else None,
                "enclosed": bool(enclosed[i]),
                "hollow": bool(hollow[i]),
            }
            for i in range(len(radius))
        ],
    }
    if pick.any():
        i = int(np.argmax(np.where(pick, radius, -np.inf)))
        a = b = i
        while a > 0 and hollow[a - 1]:
            a -= 1
        while b < len(radius) - 1 and hollow[b + 1]:
            b += 1
        out.update(
            radius_mm=float(radius[i]),
            centre_mm=[0.0, 0.0, float(mid[i])],
            z_range_mm=[float(edges[a]), float(edges[b + 1])],
        )
    return out


def profile_of(hollow: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(edges, radius with inf for empty slices, hollow flags) of a hollow dict."""
    prof = hollow["profile"]
    edges = np.array([s["z_mm"][0] for s in prof] + [prof[-1]["z_mm"][1]])
    radius = np.array([np.inf if s["radius_mm"] is None else s["radius_mm"] for s in prof])
    return edges, radius, np.array([s["hollow"] for s in prof])


def hollow_from_tips(
    tips: np.ndarray, span: tuple[float, float] | None = None, slices: int = HOLLOW_SLICES
) -> dict:
    """The hollow of a tip cloud (N, 3) from the samples alone."""
    tips = np.asarray(tips, dtype=float).reshape(-1, 3)
    edges = _edges(tips[:, 2], slices)
    k = slice_index(edges, tips[:, 2])
    radius = np.full(slices, np.inf)
    np.minimum.at(radius, k, np.hypot(tips[:, 0], tips[:, 1]))
    return summary(edges, radius, _enclosed(tips, k, slices), span)


def _descend(arm, p: np.ndarray, z0: np.ndarray, z1: np.ndarray, iterations: int) -> np.ndarray:
    """Lower each row's distance from the axis while its height stays in [z0, z1]: each
    iteration tries a step down the gradient and one along the height-keeping directions, and
    keeps the nearer of those that stay in the slice."""
    lo, hi = arm.pressure_range_kpa()
    p = p.copy()
    step = np.full(len(p), 5.0)  # kPa
    for _ in range(iterations):
        tp, jac = arm.jacobian_pressures(p)
        r = np.hypot(tp[:, 0], tp[:, 1])
        gr = (tp[:, :1] * jac[:, 0] + tp[:, 1:2] * jac[:, 1]) / np.maximum(r, 1e-12)[:, None]
        free = ~(((p <= lo) & (gr > 0)) | ((p >= hi) & (gr < 0)))
        gr, gz = gr * free, jac[:, 2] * free
        gz2 = np.maximum(np.einsum("ij,ij->i", gz, gz), 1e-300)
        gt = gr - (np.einsum("ij,ij->i", gr, gz) / gz2)[:, None] * gz
        live = (step > 1e-3) & (r > 1e-9)  # converged to 0.001 kPa, or on the axis
        if not live.any():
            break
        best_r, best_q = r.copy(), p.copy()
        for g in (gr, gt):
            n = np.linalg.norm(g, axis=1)
            q = np.clip(p - (step / np.maximum(n, 1e-300))[:, None] * g, lo, hi)
            tq = np.asarray(arm.tips_from_pressures(q))
            rq = np.hypot(tq[:, 0], tq[:, 1])
            ok = live & (n > 1e-12) & (rq < best_r - 1e-12) & (tq[:, 2] >= z0) & (tq[:, 2] <= z1)
            best_r[ok], best_q[ok] = rq[ok], q[ok]
        moved = best_r < r
        p = best_q
        step = np.where(moved, step * 1.5, step * 0.5)
    return p


def _to_height(arm, p: np.ndarray, zt: np.ndarray, iterations: int = 8) -> np.ndarray:
    """Move each row to height ``zt`` by minimal-norm Newton steps in the pressure box."""
    lo, hi = arm.pressure_range_kpa()
    p = p.copy()
    for _ in range(iterations):
        tp, jac = arm.jacobian_pressures(p)
        gz = jac[:, 2]
        gz2 = np.maximum(np.einsum("ij,ij->i", gz, gz), 1e-300)
        p = np.clip(p + ((zt - tp[:, 2]) / gz2)[:, None] * gz, lo, hi)
    return p


def refine_hollow(
    arm,
    pressures: np.ndarray,
    tips: np.ndarray,
    hollow: dict,
    span: tuple[float, float] | None = None,
    iterations: int = 60,
) -> dict:
    """The hollow with each slice's radius lowered by descent (module doc)."""
    edges, radius, _ = profile_of(hollow)
    enclosed = np.array([s["enclosed"] for s in hollow["profile"]])
    slices = len(radius)
    t = np.asarray(tips, dtype=float).reshape(-1, 3)
    inside = (t[:, 2] >= edges[0]) & (t[:, 2] <= edges[-1])
    k = slice_index(edges, t[:, 2])
    rho = np.hypot(t[:, 0], t[:, 1])
    third = ((np.arctan2(t[:, 1], t[:, 0]) + np.pi) / (2 * np.pi / 3)).astype(int) % 3
    key = np.where(inside, k * 3 + third, -1)
    order = np.lexsort((rho, key))
    order = order[key[order] >= 0]
    ks = key[order]
    rank = np.arange(ks.size) - np.searchsorted(ks, ks)  # place within its (slice, third)
    idx = order[rank < STARTS_PER_THIRD]
    if idx.size == 0:
        return summary(edges, radius, enclosed, span)
    best_p = np.full((slices, pressures.shape[1]), np.nan)
    best_r = radius.copy()

    def keep(p: np.ndarray) -> bool:
        tp = np.asarray(arm.tips_from_pressures(p)).reshape(-1, 3)
        kt = slice_index(edges, tp[:, 2])
        r = np.hypot(tp[:, 0], tp[:, 1])
        improved = False
        for j in np.argsort(-r):  # the smallest per slice written last
            if r[j] < best_r[kt[j]] - 1e-9:
                best_r[kt[j]], best_p[kt[j]] = r[j], p[j]
                improved = True
        return improved

    sl = k[idx]
    keep(_descend(arm, np.array(pressures[idx], dtype=float), edges[sl], edges[sl + 1], iterations))
    mid = 0.5 * (edges[:-1] + edges[1:])
    for _ in range(CONTINUATION_SWEEPS):  # each slice from its neighbours' best
        src = np.flatnonzero(~np.isnan(best_p[:, 0]))
        rows, dest = [], []
        for off in (-1, 1):
            d = src + off
            ok = (d >= 0) & (d < slices)
            rows.append(best_p[src[ok]])
            dest.append(d[ok])
        p0, di = np.vstack(rows), np.concatenate(dest)
        if p0.size == 0:
            break
        p1 = _to_height(arm, p0, mid[di])
        if not keep(_descend(arm, p1, edges[di], edges[di + 1], iterations)):
            break
    radius = np.minimum(radius, best_r)
    _axis_check(arm, edges, radius, enclosed)
    return summary(edges, radius, enclosed, span)


def _axis_check(arm, edges: np.ndarray, radius: np.ndarray, enclosed: np.ndarray) -> None:
    """For every slice still hollow, ask the IK for the axis point at its middle height; a
    tip it finds within AXIS_TOL_MM of that point lowers its slice's radius (in place)."""
    mid = 0.5 * (edges[:-1] + edges[1:])
    for i in np.flatnonzero(enclosed & np.isfinite(radius) & (radius > AXIS_REACHED_MM)):
        res = arm.reach(
            [0.0, 0.0, float(mid[i])], tol_mm=AXIS_TOL_MM, retry_starts=AXIS_RETRY, max_iter=30
        )
        if res.reachable:
            j = int(slice_index(edges, np.array([res.tip_mm[2]]))[0])
            radius[j] = min(radius[j], float(np.hypot(res.tip_mm[0], res.tip_mm[1])))
