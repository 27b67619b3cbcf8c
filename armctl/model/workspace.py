"""Workspace of the arm (the paper's Fig. 3): sample the pressure box, the tip cloud, metrics.

Metrics (all mm, from the sampled cloud, so they converge as ``samples`` grows):

* ``extent_mm``: {"x": [min, max], "y": ..., "z": ...} and ``size_mm``: [dx, dy, dz];
* ``outer_reach_radius_mm``: largest distance of a tip from the base origin;
* ``inner_reach_radius_mm``: smallest distance of a tip from the base origin;
* ``radial_reach_mm``: largest distance of a tip from the z axis;
* ``hollow``: the region around the z axis the tip cannot reach, per height slice
  (:mod:`armctl.model.hollow`): ``radius_mm`` and ``centre_mm`` of its widest slice between
  the base and the tip at rest, ``z_range_mm``, ``slice_mm`` and the per-slice ``profile``.
  From samples a slice's radius can only be too large; :func:`compute` lowers each by
  descent from the samples nearest the axis, so it converges fast as ``samples`` grows.

Random sampling alone misses the extremes (the straight arm at full pressure is a corner of
the pressure box), so ``method="random"`` always includes the box's corners (when
``samples`` >= 2 * 2**n_chambers, n_chambers <= 12) and spends a third of the remaining
samples on its faces (each chamber pinned to a bound with probability 1/2); the rest is
uniform inside. ``compute`` refines every extreme from its best sample by projected gradient
ascent (:func:`extremes`), reports the configuration behind it (``extremes``) and how far
each figure moves when half the random samples are left out (``uncertainty_mm``): figures
are printed to that precision.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from armctl.errors import InputError
from armctl.model.hollow import hollow_from_tips, refine_hollow
from armctl.outputs import save_figure

METHODS = ("random", "grid")


def corners(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Every corner of the pressure box, (2**n, n)."""
    n = len(lo)
    bits = (np.arange(2**n)[:, None] >> np.arange(n)[None, :]) & 1
    return np.where(bits == 1, hi, lo).astype(float)


MAX_CORNER_CHAMBERS = 12


def _random_parts(arm, samples: int, seed: int) -> tuple[np.ndarray, int]:
    """(pressures, how many leading rows are fixed corners): corners, faces, interior."""
    lo, hi = arm.pressure_range_kpa()
    n = arm.n_chambers
    rng = np.random.default_rng(seed)
    fixed = (
        corners(lo, hi) if n <= MAX_CORNER_CHAMBERS and samples >= 2 * 2**n else np.zeros((0, n))
    )
    n_rest = int(samples) - len(fixed)
    u = rng.random((n_rest, n))
    n_face = n_rest // 3
    pin = rng.random((n_face, n)) < 0.5
    face = u[:n_face]
    face[pin] = rng.integers(0, 2, int(pin.sum()))
    return np.vstack([fixed, lo + (hi - lo) * u]), len(fixed)


def sample_pressures(arm, samples: int, method: str = "random", seed: int = 0) -> np.ndarray:
    """Pressures (N, n_ch) covering the calibrated box: seeded random with the corners and
    faces included (module doc), or a full grid of ``round(samples ** (1 / n_ch))`` levels
    per chamber (at least 2)."""
    if samples < 1:
        raise InputError("must be at least 1", field="samples")
    lo, hi = arm.pressure_range_kpa()
    if method == "random":
        return _random_parts(arm, samples, seed)[0]
    if method == "grid":
        levels = max(2, int(round(samples ** (1.0 / arm.n_chambers))))
        axes = [np.linspace(lo[i], hi[i], levels) for i in range(arm.n_chambers)]
        mesh = np.meshgrid(*axes, indexing="ij")
        return np.stack([m.ravel() for m in mesh], axis=-1)
    raise InputError(
        f"unknown method {method!r} (choose from {', '.join(METHODS)})", field="method"
    )


def metrics(tips: np.ndarray, axis_span: tuple[float, float] | None = None) -> dict:
    """Workspace metrics of a tip cloud (N, 3); ``axis_span``: z range of hollow centres."""
    tips = np.asarray(tips, dtype=float).reshape(-1, 3)
    lo, hi = tips.min(axis=0), tips.max(axis=0)
    dist = np.linalg.norm(tips, axis=1)
    return {
        "count": int(tips.shape[0]),
        "extent_mm": {k: [float(lo[i]), float(hi[i])] for i, k in enumerate("xyz")},
        "size_mm": (hi - lo).tolist(),
        "outer_reach_radius_mm": float(dist.max()),
        "inner_reach_radius_mm": float(dist.min()),
        "radial_reach_mm": float(np.hypot(tips[:, 0], tips[:, 1]).max()),
        "hollow": hollow_from_tips(tips, axis_span),
    }


# Each extreme: (feature index in _features, sign: +1 largest, -1 smallest).
EXTREMES = {
    "outer_reach": (0, 1.0),
    "inner_reach": (0, -1.0),
    "radial_reach": (1, 1.0),
    "x_min": (2, -1.0),
    "x_max": (2, 1.0),
    "y_min": (3, -1.0),
    "y_max": (3, 1.0),
    "z_min": (4, -1.0),
    "z_max": (4, 1.0),
}


def _features(tips: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(values (m, 5), gradients (m, 5, 3)) of |tip|, hypot(x, y), x, y, z."""
    t = np.asarray(tips, dtype=float).reshape(-1, 3)
    n = np.linalg.norm(t, axis=1)
    r = np.hypot(t[:, 0], t[:, 1])
    vals = np.stack([n, r, t[:, 0], t[:, 1], t[:, 2]], axis=1)
    grads = np.zeros((len(t), 5, 3))
    grads[:, 0] = t / np.where(n > 0, n, 1.0)[:, None]
    grads[:, 1, :2] = t[:, :2] / np.where(r > 0, r, 1.0)[:, None]
    grads[:, 2, 0] = grads[:, 3, 1] = grads[:, 4, 2] = 1.0
    return vals, grads


def extremes(arm, pressures: np.ndarray, tips: np.ndarray, iterations: int = 40) -> dict:
    """The configuration behind each extreme: the best sample, then improved by projected
    gradient ascent inside the pressure box (analytic Jacobian, all extremes in one batch),
    so a figure is never worse than the samples' and usually the box's true local extreme.
    Returns {name: {value_mm, sampled_value_mm, pressures_kpa, tip_mm}}."""
    vals, _ = _features(tips)
    idx = np.array([f for f, _ in EXTREMES.values()])
    sign = np.array([s for _, s in EXTREMES.values()])
    rows = np.arange(len(idx))
    start = [int(np.argmax(sg * vals[:, f])) for f, sg in zip(idx, sign, strict=True)]
    p = np.array(pressures[start], dtype=float)
    sampled = vals[start, idx] * 1.0
    lo, hi = arm.pressure_range_kpa()
    t = np.asarray(arm.tips_from_pressures(p))
    best = sign * _features(t)[0][rows, idx]
    step = np.full(len(idx), 5.0)  # kPa along the unit gradient
    for _ in range(iterations):
        t, jac = arm.jacobian_pressures(p)
        g = np.einsum("mi,min->mn", sign[:, None] * _features(t)[1][rows, idx], jac)
        g[((p <= lo) & (g < 0)) | ((p >= hi) & (g > 0))] = 0.0  # pinned on a bound
        norm = np.linalg.norm(g, axis=1)
        live = (norm > 1e-12) & (step > 1e-3)  # converged to 0.001 kPa
        if not live.any():
            break
        q = np.clip(p + (step / np.where(norm > 0, norm, 1.0))[:, None] * g, lo, hi)
        v = sign * _features(np.asarray(arm.tips_from_pressures(q)))[0][rows, idx]
        up = live & (v > best + 1e-12)
        p[up], best[up] = q[up], v[up]
        step = np.where(up, step * 1.5, step * 0.5)
    t = np.asarray(arm.tips_from_pressures(p)).reshape(-1, 3)
    final = _features(t)[0][rows, idx]
    return {
        name: {
            "value_mm": float(final[k]),
            "sampled_value_mm": float(sampled[k]),
            "pressures_kpa": p[k].tolist(),
            "tip_mm": t[k].tolist(),
        }
        for k, name in enumerate(EXTREMES)
    }


def _apply_extremes(m: dict, ex: dict) -> None:
    """Put the refined extremes into the metrics (they only ever widen them)."""
    m["outer_reach_radius_mm"] = ex["outer_reach"]["value_mm"]
    m["inner_reach_radius_mm"] = ex["inner_reach"]["value_mm"]
    m["radial_reach_mm"] = ex["radial_reach"]["value_mm"]
    for k in "xyz":
        m["extent_mm"][k] = [ex[f"{k}_min"]["value_mm"], ex[f"{k}_max"]["value_mm"]]
    m["size_mm"] = [m["extent_mm"][k][1] - m["extent_mm"][k][0] for k in "xyz"]


def _figures(m: dict) -> dict[str, float]:
    out = {
        f"extent_{k}_{e}_mm": m["extent_mm"][k][i]
        for k in "xyz"
        for i, e in enumerate(("min", "max"))
    }
    for k in ("outer_reach_radius_mm", "inner_reach_radius_mm", "radial_reach_mm"):
        out[k] = m[k]
    out["hollow_radius_mm"] = m["hollow"]["radius_mm"]
    return out


def _summary(arm, p: np.ndarray, tips: np.ndarray, span) -> dict:
    m = metrics(tips, axis_span=span)
    m["hollow"] = refine_hollow(arm, p, tips, m["hollow"], span)
    m["extremes"] = extremes(arm, p, tips)
    _apply_extremes(m, m["extremes"])
    return m


def uncertainty(
    arm, p: np.ndarray, tips: np.ndarray, n_fixed: int, span, full: dict
) -> dict[str, float]:
    """How far each figure moves when every other random sample is left out (the fixed
    corners kept; extremes refined the same way): the largest change over the two halves.
    0 for a deterministic grid."""
    rest = np.arange(n_fixed, len(tips))
    ref = _figures(full)
    out = dict.fromkeys(ref, 0.0)
    if len(rest) < 4:
        return out
    for half in (rest[0::2], rest[1::2]):
        keep = np.concatenate([np.arange(n_fixed), half])
        m = _summary(arm, p[keep], tips[keep], span)
        for k, v in _figures(m).items():
            out[k] = max(out[k], abs(v - ref[k]))
    return out


def decimals(u: float) -> int:
    """Decimals that show a figure to one significant digit of its uncertainty (0-3); 2 for a
    figure no half of the samples changes."""
    if not np.isfinite(u) or u <= 0:
        return 2
    return int(min(3, max(0, -np.floor(np.log10(u)))))


def compute(arm, samples: int = 20000, method: str = "random", seed: int = 0):
    """(pressures (N, n_ch), tips (N, 3), metrics dict with ``extremes``, ``sampling`` and
    ``uncertainty_mm``)."""
    if method == "random":
        if samples < 1:
            raise InputError("must be at least 1", field="samples")
        p, n_fixed = _random_parts(arm, samples, seed)
    else:
        p, n_fixed = sample_pressures(arm, samples, method, seed), 0
    tips = arm.tips_from_pressures(p)
    lo, _ = arm.pressure_range_kpa()
    rest_z = float(arm.tips_from_pressures(lo)[2])
    span = (min(0.0, rest_z), max(0.0, rest_z))
    out = _summary(arm, p, tips, span)
    n_face = (len(p) - n_fixed) // 3 if method == "random" else 0
    out.update(
        {
            "method": method,
            "seed": seed if method == "random" else None,
            "sampling": {
                "corners": n_fixed,
                "faces": n_face,
                "interior": len(p) - n_fixed - n_face,
            }
            if method == "random"
            else {"grid_levels": int(round(len(p) ** (1 / p.shape[1])))},
            "uncertainty_mm": (
                uncertainty(arm, p, tips, n_fixed, span, out)
                if method == "random"
                else dict.fromkeys(_figures(out), 0.0)
            ),
        }
    )
    return p, tips, out


def cloud_3d(fig, ax, tips: np.ndarray, title: str | None = None, colorbar: bool = True) -> None:
    """Draw a tip cloud on a 3-D axis: points coloured by z with a colour bar, the base
    origin marked, labels with room to fit (shared by ``plot`` and experiments/fig3)."""
    sc = ax.scatter(
        tips[:, 0],
        tips[:, 1],
        tips[:, 2],
        s=0.4 if len(tips) > 500 else 10,
        c=tips[:, 2],
        cmap="viridis",
        rasterized=True,
    )
    ax.scatter([0], [0], [0], c="red", s=14, label="base (origin)")
    ax.set_xlabel("x (mm)", labelpad=6)
    ax.set_ylabel("y (mm)", labelpad=6)
    ax.set_zlabel("z (mm)", labelpad=8)
    ax.tick_params(labelsize=7)
    ax.set_box_aspect(None, zoom=0.82)  # keeps the z label inside the axes box
    if title:
        ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7, loc="upper left")
    if colorbar:
        cb = fig.colorbar(sc, ax=ax, shrink=0.6, pad=0.12)
        cb.set_label("z of the point (mm)", fontsize=8)
        cb.ax.tick_params(labelsize=7)


def _hollow_run(hollow: dict) -> list[dict]:
    """The profile slices of the reported hollow (its run of consecutive hollow slices)."""
    if hollow["z_range_mm"] is None:
        return []
    z0, z1 = hollow["z_range_mm"]
    return [s for s in hollow["profile"] if s["hollow"] and z0 <= s["z_mm"][0] < z1]


def _draw_hollow_3d(ax, run: list[dict]) -> None:
    """The hollow as a translucent surface of revolution (its stepped wall)."""
    if not run:
        return
    z = np.array([v for s in run for v in s["z_mm"]])
    r = np.array([s["radius_mm"] for s in run for _ in (0, 1)])
    a = np.linspace(0.0, 2 * np.pi, 37)
    ax.computed_zorder = False  # drawn over the far half of the cloud, which lies behind it
    ax.plot_surface(
        r[:, None] * np.cos(a)[None, :],
        r[:, None] * np.sin(a)[None, :],
        np.repeat(z[:, None], a.size, axis=1),
        color="red",
        alpha=0.5,
        linewidth=0,
        shade=False,
        zorder=5,
    )


def _section_xy(a, tips: np.ndarray, hollow: dict) -> None:
    """The tips of the reported hollow slice (``centre_mm``) seen from above, with its
    tip-free disc."""
    zc = None if hollow["centre_mm"] is None else hollow["centre_mm"][2]
    widest = next((s for s in _hollow_run(hollow) if s["z_mm"][0] <= zc <= s["z_mm"][1]), None)
    if widest is None:
        a.set_title("no hollow around the axis", fontsize=9)
        a.scatter(tips[:, 0], tips[:, 1], s=0.3, c="tab:blue", alpha=0.4, rasterized=True)
        return
    z0, z1 = widest["z_mm"]
    m = (tips[:, 2] >= z0) & (tips[:, 2] < z1)
    a.scatter(
        tips[m, 0],
        tips[m, 1],
        s=1.5,
        c="tab:blue",
        alpha=0.6,
        rasterized=True,
        label=f"tips in the slice ({int(m.sum())})",
    )
    a.add_patch(
        _disc(
            (0.0, 0.0),
            widest["radius_mm"],
            label=(f"hollow there: radius {widest['radius_mm']:.1f} mm"),
        )
    )
    a.set_title(f"section at z {z0:.0f}..{z1:.0f} mm (the reported hollow slice)", fontsize=9)


def _disc(centre, radius: float, label: str):
    from matplotlib.patches import Circle  # lazy: matplotlib (~0.5 s), only with --plot

    return Circle(centre, radius, facecolor=(1, 0, 0, 0.25), edgecolor="red", lw=1.0, label=label)


def _radial(a, tips: np.ndarray, hollow: dict) -> None:
    """Distance from the axis against height: a solid of revolution's meridian section, the
    hollow shaded (no tip falls in it)."""
    rho = np.hypot(tips[:, 0], tips[:, 1])
    a.scatter(rho, tips[:, 2], s=0.3, c="tab:blue", alpha=0.4, rasterized=True, label="tips")
    run = _hollow_run(hollow)
    for i, s in enumerate(run):
        a.fill_betweenx(
            s["z_mm"],
            0.0,
            s["radius_mm"],
            color="red",
            alpha=0.3,
            lw=0,
            label="hollow (per slice)" if i == 0 else None,
        )
    a.set_xlim(left=0.0)
    a.set_xlabel("distance from the z axis (mm)")
    a.set_ylabel("z (mm)")
    a.set_title("distance from the axis by height", fontsize=9)


def plot(
    tips: np.ndarray,
    path: str | Path,
    info: dict,
    title: str = "workspace",
    max_points: int = 20000,
    force: bool = False,
) -> Path:
    """Write a PNG (matplotlib, Agg): a 3-D view cut open with the hollow in red, the section
    through the hollow's reported slice seen from above, the xz projection, and the distance
    from the axis against height with the hollow shaded."""
    import matplotlib  # lazy: matplotlib (~0.5 s), only with --plot

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # after choosing the Agg backend

    path = Path(path)
    if path.suffix.lower() != ".png":
        raise InputError("the plot file must end in .png", field="plot")
    full = np.asarray(tips, dtype=float)
    tips = full
    shown = tips.shape[0]
    if tips.shape[0] > max_points:
        idx = np.random.default_rng(0).choice(tips.shape[0], max_points, replace=False)
        tips = tips[idx]
        shown = max_points
    hollow = info["hollow"]
    fig = plt.figure(figsize=(10, 8), dpi=90)
    ax = fig.add_subplot(2, 2, 1, projection="3d")
    # cut open toward the viewer (matplotlib's default view looks from -y): the far half
    far = tips[tips[:, 1] >= 0.0]
    cloud_3d(fig, ax, far if len(far) else tips, "3-D view, near half (y < 0) cut away")
    _draw_hollow_3d(ax, _hollow_run(hollow))
    panels = [
        lambda a: _section_xy(a, full, hollow),
        lambda a: a.scatter(
            tips[:, 0],
            tips[:, 2],
            s=0.3,
            c="tab:blue",
            alpha=0.4,
            rasterized=True,
            label="tips (projected)",
        ),
        lambda a: _radial(a, tips, hollow),
    ]
    labels: list[tuple[str, str] | None] = [("x (mm)", "y (mm)"), ("x (mm)", "z (mm)"), None]
    for k, (draw, xy) in enumerate(zip(panels, labels, strict=True)):
        a = fig.add_subplot(2, 2, k + 2)
        draw(a)
        a.plot([0], [0], "r.", ms=6, label="base (origin)")
        if xy is not None:
            a.set_xlabel(xy[0])
            a.set_ylabel(xy[1])
            a.set_aspect("equal", adjustable="datalim")
        a.grid(True, lw=0.3)
        a.legend(fontsize=7, loc="upper right", markerscale=3)
    count = f"{info['count']} tips" + (f" ({shown} drawn)" if shown < info["count"] else "")
    if hollow["z_range_mm"] is None:
        about = "no hollow around the axis"
    else:
        z0, z1 = hollow["z_range_mm"]
        about = (
            f"hollow radius {hollow['radius_mm']:.1f} mm at z {hollow['centre_mm'][2]:.0f} mm "
            f"(hollow from z {z0:.0f} to {z1:.0f} mm)"
        )
    fig.suptitle(
        f"{title}: {count}; outer reach {info['outer_reach_radius_mm']:.1f} mm, {about}",
        fontsize=10,
    )
    fig.tight_layout()
    save_figure(fig, path, force=force)
    return path
