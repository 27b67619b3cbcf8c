"""``armctl calibrate LOG.mcap``: identify the whole arm from its markers, with held-out
validation (docs/analysis.md).

1. Captures and their marker samples (:mod:`armctl.analysis.identify_data`).
2. The fit on every capture (:mod:`armctl.analysis.identify_fit`).
3. Folds by capture group (never by sample): each fold's groups are left out, the model is
   refitted on the others (from the full fit's solution, the same free parameters) and
   predicts the left-out groups. Per group: the base arm's tip error, the calibrated arm's
   in-sample error and its held-out error (mean, p95, max, n over the group's captures).
4. A group whose held-out mean error is above the base arm's by more than the marker noise
   can explain (2 SD of the group's mean: 2 s / sqrt(m), s the fit's per-sample residual RMS,
   m the group's marker samples) makes the calibration refused: nothing is written unless
   ``force`` (the CLI then exits 1). Groups above the base arm within that margin are listed
   (``above_base_groups``) but do not refuse.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from armctl.analysis.identify_data import Captures
from armctl.analysis.identify_fit import (
    FitResult,
    ParamSpace,
    fit,
    folds,
    group_stats,
    predict_markers,
    tip_errors,
)

N_FOLDS = 5


def spec_dict(spec: Any) -> dict[str, Any]:
    """The fitted spec as arm-file data (the ArmConfig layout)."""
    segs = []
    for s in spec.segments:
        d: dict[str, Any] = {}
        if s.name is not None:
            d["name"] = s.name
        d["chamber_offset_mm"] = float(s.chamber_offset_mm)
        d["chamber_angles_deg"] = [round(float(a), 9) for a in s.chamber_angles_deg]
        d["rest_lengths_mm"] = [round(float(v), 9) for v in s.rest_lengths_mm]
        d["dead_length_mm"] = float(s.dead_length_mm)
        d["chamber_calibration"] = [
            {
                kind: {
                    "pressure_kpa": [float(x) for x in getattr(c, kind).pressure_kpa],
                    "length_mm": [round(float(y), 9) for y in getattr(c, kind).length_mm],
                }
                for kind in ("actuated", "passive")
            }
            for c in s.chamber_calibration
        ]
        if s.ballooning is not None:
            off = [float(s.chamber_offset_mm)] + [
                round(float(v), 9) for v in s.ballooning.offset_mm[1:]
            ]
            for i in range(1, len(off)):  # rounding must not make it decrease
                off[i] = max(off[i], off[i - 1])
            d["ballooning"] = {
                "pressure_kpa": [float(x) for x in s.ballooning.pressure_kpa],
                "offset_mm": off,
            }
            if s.ballooning.length_loss is not None:
                loss = [0.0] + [round(float(v), 9) for v in s.ballooning.length_loss[1:]]
                for i in range(1, len(loss)):  # rounding must not make it decrease
                    loss[i] = max(loss[i], loss[i - 1])
                d["ballooning"]["length_loss"] = loss
        if s.marker_offset_mm is not None:
            d["marker_offset_mm"] = [round(float(v), 9) for v in s.marker_offset_mm]
        segs.append(d)
    out: dict[str, Any] = {"name": spec.name}
    if spec.description:
        out["description"] = spec.description
    out["segments"] = segs
    if spec.gravity_sag is not None:
        c = float(spec.gravity_sag.per_mm2)
        sign = 1.0 if c >= 0 else -1.0  # the file's coefficient is >= 0: flip the direction
        out["gravity_sag"] = {
            "per_mm2": abs(c),
            "direction": [sign * float(v) for v in spec.gravity_sag.direction],
        }
    return out


def dense_levels(caps: Captures, base: Any, at_least: int = 4, apart_kpa: float = 2.0):
    """Pressures (kPa, whole) that at least ``at_least`` captures hold as a segment's
    highest pressure, at least ``apart_kpa`` from the base arm's knots and from each other
    (measured pressures scatter around a commanded level): where the ballooning table gets
    knots of its own."""
    n = int(base.n_segments)
    p = caps.pressures_kpa if caps.commanded_kpa is None else caps.commanded_kpa
    pm = np.round(p.reshape(-1, n, 3).max(axis=-1)).ravel()
    vals, counts = np.unique(pm[pm > 0], return_counts=True)
    taken = [float(x) for c in base.calibration.actuated for x in c.x]
    out: list[float] = []
    for v, c in sorted(zip(vals, counts, strict=True), key=lambda t: -t[1]):
        if c >= at_least and all(abs(v - t) >= apart_kpa for t in taken + out):
            out.append(float(v))
    return sorted(out)


def validate(caps: Captures, space: ParamSpace, full: FitResult, k: int = N_FOLDS):
    """(per-group rows, fold of each capture): base, in-sample and held-out tip errors."""
    fold = folds(caps.groups, k)
    held_out = np.full(caps.n, np.nan)
    free = np.array([n not in full.held_reasons for n in space.names])
    for f in np.unique(fold):
        train = fold != f
        if not train.any():
            continue
        r = fit(caps.subset(train), space, start=full.values, free=free, hold=False, max_nfev=8)
        held_out[~train] = tip_errors(r.arm, caps.subset(~train))
    base = group_stats(tip_errors(space.base, caps), caps.groups)
    ins = group_stats(tip_errors(full.arm, caps), caps.groups)
    out = group_stats(held_out, caps.groups)
    rows = []
    n_samples = np.bincount(caps.sample_capture, minlength=caps.n)
    for g in base:
        strict = (
            out[g]["mean_mm"] is not None
            and base[g]["mean_mm"] is not None
            and out[g]["mean_mm"] > base[g]["mean_mm"]
        )
        m = int(sum(n_samples[i] for i in range(caps.n) if caps.groups[i] == g))
        # what the marker noise alone can move a group's mean error by (2 SD of its mean)
        margin = 2.0 * full.rms_mm / np.sqrt(max(m, 1))
        worse = strict and out[g]["mean_mm"] > base[g]["mean_mm"] + margin
        fi = sorted({int(fold[i]) for i in range(caps.n) if caps.groups[i] == g})
        rows.append(
            {
                "group": g,
                "fold": fi[0],
                "base": base[g],
                "in_sample": ins[g],
                "held_out": out[g],
                "worse_than_base": bool(worse),
                "above_base": bool(strict),
                "noise_margin_mm": float(margin),
            }
        )
    return rows, fold


def identify(
    caps: Captures, base: Any, *, gravity: bool = False, k: int = N_FOLDS
) -> dict[str, Any]:
    """Fit + validation; returns the report (with ``_fit`` and ``_space`` for the caller)."""
    space = ParamSpace(base, gravity=gravity, balloon_levels=dense_levels(caps, base))
    full = fit(caps, space)
    t0 = time.perf_counter()
    rows, fold = validate(caps, space, full, k)
    t_val = time.perf_counter() - t0
    params = []
    for n, v, b, sd in zip(full.names, full.values, space.base_values(), full.sd, strict=True):
        params.append(
            {
                "name": n,
                "value": float(v),
                "base": float(b),
                "sd": None if not np.isfinite(sd) else float(sd),
                "held": n in full.held_reasons,
                "why_held": full.held_reasons.get(n),
            }
        )
    all_base = tip_errors(base, caps)
    all_in = tip_errors(full.arm, caps)
    return {
        "captures": caps.n,
        "marker_samples": full.n_samples,
        "groups": len(rows),
        "folds": int(fold.max()) + 1,
        "fit_seconds": full.seconds,
        "validation_seconds": t_val,
        "fit_evaluations": full.nfev,
        "fit_rms_mm": full.rms_mm,
        "tip_error_mm": {
            "base_mean": float(np.nanmean(all_base)),
            "in_sample_mean": float(np.nanmean(all_in)),
        },
        "per_group": rows,
        "worse_groups": [r["group"] for r in rows if r["worse_than_base"]],
        "above_base_groups": [r["group"] for r in rows if r["above_base"]],
        "parameters": params,
        "held_parameters": list(full.held),
        "not_fitted": {
            "chamber_offset_mm": "a common scale of d and the chambers' length differences "
            "moves no marker: kept at the base arm's",
            "dead_length_mm": "the base arm's (the last one is the tip marker's z offset)",
        },
        "_fit": full,
        "_space": space,
    }


def plot_identification(caps: Captures, base: Any, full: FitResult, rows: list, path: Path):
    """Per marker: measured against fitted positions (x, y, z), and the residual of the base
    and the calibrated arm against the highest chamber pressure; per group: the calibrated
    arm's in-sample and held-out mean tip error against the base arm's; tip error against
    pressure."""
    import matplotlib  # lazy: matplotlib (~0.5 s), only with --plot

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # lazy: after choosing the Agg backend

    mean = caps.mean_markers()
    fitted = predict_markers(full.arm, caps.pressures_kpa)
    before = predict_markers(base, caps.pressures_kpa)
    pmax = caps.pressures_kpa.max(axis=1)
    n_m = mean.shape[1]
    fig, axes = plt.subplots(2, n_m + 1, figsize=(5.2 * (n_m + 1), 9.5))
    for m in range(n_m):
        ax = axes[0, m]
        for a, col in zip(range(3), ("tab:red", "tab:green", "tab:blue"), strict=True):
            ax.scatter(mean[:, m, a], fitted[:, m, a], s=6, c=col, label="xyz"[a])
        lim = [float(np.nanmin(mean[:, m])), float(np.nanmax(mean[:, m]))]
        ax.plot(lim, lim, "k-", lw=0.6)
        ax.set_title(f"{caps.marker_names[m]}: measured against fitted (calibrated arm)")
        ax.set_xlabel("measured (mm)")
        ax.set_ylabel("fitted (mm)")
        ax.legend(fontsize=7)
        ax = axes[1, m]
        ax.scatter(pmax, np.linalg.norm(before[:, m] - mean[:, m], axis=-1), s=6, label="base")
        ax.scatter(
            pmax, np.linalg.norm(fitted[:, m] - mean[:, m], axis=-1), s=6, label="calibrated"
        )
        ax.set_yscale("log")
        ax.set_title(f"{caps.marker_names[m]}: |fitted - measured| per capture")
        ax.set_xlabel("highest chamber pressure (kPa)")
        ax.set_ylabel("distance (mm)")
        ax.legend(fontsize=7)
    ax = axes[0, n_m]
    b = np.array([r["base"]["mean_mm"] or np.nan for r in rows])
    ins = np.array([r["in_sample"]["mean_mm"] or np.nan for r in rows])
    out = np.array([r["held_out"]["mean_mm"] or np.nan for r in rows])
    worse = np.array([r["worse_than_base"] for r in rows], bool)
    ax.scatter(b, ins, s=10, label="in-sample", marker="x")
    ax.scatter(b, out, s=10, label="held-out")
    if worse.any():
        ax.scatter(b[worse], out[worse], s=40, facecolors="none", edgecolors="r",
                   label="held-out worse than base")  # fmt: skip
    lim = [float(np.nanmin([b, ins, out])), float(np.nanmax([b, ins, out]))]
    ax.plot(lim, lim, "k-", lw=0.6)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("base arm: mean tip error of the group (mm)")
    ax.set_ylabel("calibrated arm (mm)")
    ax.set_title(f"per group ({len(rows)}): below the line is better")
    ax.legend(fontsize=7)
    ax = axes[1, n_m]
    ax.scatter(pmax, tip_errors(base, caps), s=6, label="base arm")
    ax.scatter(pmax, tip_errors(full.arm, caps), s=6, label="calibrated (in-sample)")
    ax.set_xlabel("highest chamber pressure (kPa)")
    ax.set_ylabel("tip error (mm)")
    ax.set_title("tip error per capture")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def header_for(src: Path, base: Any, rep: dict[str, Any]) -> str:
    held = rep["held_parameters"]
    return (
        f"Arm identified by 'armctl calibrate' from the markers of {src.name}\n"
        f"({rep['captures']} captures, {rep['marker_samples']} marker samples, "
        f"{rep['groups']} groups; base arm: {base.source}).\n"
        f"Robust least squares on every marker sample; fit RMS {rep['fit_rms_mm']:.3f} mm.\n"
        f"Held at the base arm's values ({len(held)}): "
        + (", ".join(held) if held else "none")
        + ".\nchamber_offset_mm and dead_length_mm are the base arm's (markers cannot tell d)."
    )
