"""Workspace of the arm (the paper's Fig. 3): sample the pressure box, the tip cloud, metrics.

Metrics (all mm, from the sampled cloud, so they converge as ``samples`` grows):

* ``extent_mm``: {"x": [min, max], "y": ..., "z": ...} and ``size_mm``: [dx, dy, dz];
* ``outer_reach_radius_mm``: largest distance of a tip from the base origin;
* ``inner_reach_radius_mm``: smallest distance of a tip from the base origin;
* ``radial_reach_mm``: largest distance of a tip from the z axis;
* ``hollow``: the hollow around the axis, the largest ball centred on the arm's rest axis
  (the z axis between the base and the tip at zero pressure) that contains no sampled tip
  and stays within the cloud's z range: ``radius_mm`` and ``centre_mm`` [0, 0, z]. With
  finite samples this over-estimates the true hollow slightly; it converges as ``samples``
  grows.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from armctl.errors import InputError

METHODS = ("random", "grid")


def sample_pressures(arm, samples: int, method: str = "random", seed: int = 0) -> np.ndarray:
    """Pressures (N, n_ch) covering the calibrated box: seeded uniform, or a full grid of
    ``round(samples ** (1 / n_ch))`` levels per chamber (at least 2)."""
    if samples < 1:
        raise InputError("must be at least 1", field="samples")
    lo, hi = arm.pressure_range_kpa()
    if method == "random":
        rng = np.random.default_rng(seed)
        return lo + (hi - lo) * rng.random((int(samples), arm.n_chambers))
    if method == "grid":
        levels = max(2, int(round(samples ** (1.0 / arm.n_chambers))))
        axes = [np.linspace(lo[i], hi[i], levels) for i in range(arm.n_chambers)]
        mesh = np.meshgrid(*axes, indexing="ij")
        return np.stack([m.ravel() for m in mesh], axis=-1)
    raise InputError(
        f"unknown method {method!r} (choose from {', '.join(METHODS)})", field="method"
    )


def _hollow(tips: np.ndarray, span: tuple[float, float] | None) -> tuple[float, float]:
    """(radius, centre z) of the largest tip-free ball centred on the axis within ``span``."""
    rho2 = tips[:, 0] ** 2 + tips[:, 1] ** 2
    z = tips[:, 2]
    zmin, zmax = float(z.min()), float(z.max())
    z0, z1 = zmin, zmax
    if span is not None:
        z0, z1 = max(z0, span[0]), min(z1, span[1])

    def radius(zc: np.ndarray, r2: np.ndarray, zz: np.ndarray) -> np.ndarray:
        out = np.full(zc.shape, np.inf)
        for s in range(0, zz.size, 4096):
            d = r2[s : s + 4096, None] + (zz[s : s + 4096, None] - zc[None, :]) ** 2
            np.minimum(out, d.min(axis=0), out=out)
        # a ball poking out of the cloud's z range is not enclosed: not a hollow
        return np.minimum(np.sqrt(out), np.minimum(zc - zmin, zmax - zc))

    zc = np.linspace(z0, z1, 257)
    # a subsample bounds every radius from above, so tips farther from the axis than the
    # largest bound can never be the nearest one: drop them before the full pass
    bound = float(radius(zc, rho2[:20000], z[:20000]).max())
    keep = rho2 <= bound * bound
    rho2, zk = rho2[keep], z[keep]
    if zk.size == 0:
        return bound, float(zc[0])
    r = radius(zc, rho2, zk)
    for _ in range(3):  # refine around the best centre
        i = int(np.argmax(r))
        if z1 <= z0:
            break
        zc = np.linspace(zc[max(i - 1, 0)], zc[min(i + 1, zc.size - 1)], 65)
        r = radius(zc, rho2, zk)
    i = int(np.argmax(r))
    return float(r[i]), float(zc[i])


def metrics(tips: np.ndarray, axis_span: tuple[float, float] | None = None) -> dict:
    """Workspace metrics of a tip cloud (N, 3); ``axis_span``: z range of hollow centres."""
    tips = np.asarray(tips, dtype=float).reshape(-1, 3)
    lo, hi = tips.min(axis=0), tips.max(axis=0)
    dist = np.linalg.norm(tips, axis=1)
    radius, zc = _hollow(tips, axis_span)
    return {
        "count": int(tips.shape[0]),
        "extent_mm": {k: [float(lo[i]), float(hi[i])] for i, k in enumerate("xyz")},
        "size_mm": (hi - lo).tolist(),
        "outer_reach_radius_mm": float(dist.max()),
        "inner_reach_radius_mm": float(dist.min()),
        "radial_reach_mm": float(np.hypot(tips[:, 0], tips[:, 1]).max()),
        "hollow": {"radius_mm": radius, "centre_mm": [0.0, 0.0, zc]},
    }


def compute(arm, samples: int = 20000, method: str = "random", seed: int = 0):
    """(pressures (N, n_ch), tips (N, 3), metrics dict)."""
    p = sample_pressures(arm, samples, method, seed)
    tips = arm.tips_from_pressures(p)
    lo, _ = arm.pressure_range_kpa()
    rest_z = float(arm.tips_from_pressures(lo)[2])
    out = metrics(tips, axis_span=(min(0.0, rest_z), max(0.0, rest_z)))
    out.update({"method": method, "seed": seed if method == "random" else None})
    return p, tips, out


def plot(
    tips: np.ndarray,
    path: str | Path,
    info: dict,
    title: str = "workspace",
    max_points: int = 20000,
) -> Path:
    """Write a PNG: a 3-D view and the xy, xz, yz projections (matplotlib, Agg)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    if path.suffix.lower() != ".png":
        raise InputError("the plot file must end in .png", field="plot")
    tips = np.asarray(tips, dtype=float)
    if tips.shape[0] > max_points:
        idx = np.random.default_rng(0).choice(tips.shape[0], max_points, replace=False)
        tips = tips[idx]
    fig = plt.figure(figsize=(9, 7.5), dpi=90)
    ax = fig.add_subplot(2, 2, 1, projection="3d")
    ax.scatter(
        tips[:, 0], tips[:, 1], tips[:, 2], s=0.3, c=tips[:, 2], cmap="viridis", rasterized=True
    )
    ax.scatter([0], [0], [0], c="red", s=12)
    ax.set_xlabel("x mm")
    ax.set_ylabel("y mm")
    ax.set_zlabel("z mm")
    hollow = info["hollow"]
    for k, (i, j) in enumerate([(0, 1), (0, 2), (1, 2)]):
        a = fig.add_subplot(2, 2, k + 2)
        a.scatter(tips[:, i], tips[:, j], s=0.3, c="tab:blue", alpha=0.4, rasterized=True)
        a.plot([0], [0], "r.", ms=6)
        if j == 2:  # the hollow around the axis
            zc = hollow["centre_mm"][2]
            a.add_patch(
                plt.Circle((0.0, zc), hollow["radius_mm"], fill=False, color="red", lw=1.0, ls="--")
            )
        a.set_xlabel("xyz"[i] + " mm")
        a.set_ylabel("xyz"[j] + " mm")
        a.set_aspect("equal", adjustable="datalim")
        a.grid(True, lw=0.3)
    fig.suptitle(
        f"{title}: {info['count']} tips; outer reach {info['outer_reach_radius_mm']:.1f} mm, "
        f"hollow radius {hollow['radius_mm']:.1f} mm",
        fontsize=10,
    )
    fig.tight_layout()
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path)
    except OSError as e:
        raise InputError(f"cannot write the plot: {e}", file=str(path), field="plot") from None
    finally:
        plt.close(fig)
    return path
