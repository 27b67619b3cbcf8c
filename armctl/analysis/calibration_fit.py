"""Fit the pressure -> chamber-length calibration from identification data (paper Fig. 5).

Identification data: one segment at a time, one chamber pressurised at a level, the three
chamber lengths of that segment measured (the paper: levels 40-80 kPa, five repetitions).
Sources: a lengths CSV (:func:`read_lengths_csv`) or a log with markers, where lengths come
from inverting the kinematics per segment (:mod:`armctl.analysis.lengths_from_markers`).

Fit, per segment and per curve (``actuated``: the pressurised chamber; ``passive``: the other
two): the mean length at each pressure level, then a weighted isotonic regression (pool
adjacent violators) so the table is monotone -- non-decreasing for the actuated curve, and for
the passive curve in the direction of its least-squares slope. The point at 0 kPa is the
segment's rest length (the mean of the 0 kPa rows, or of the arm file it starts from when the
data has none). Residuals are data minus the fitted table at the data's level.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from armctl.analysis.csv_table import CsvRow, CsvTable
from armctl.errors import InputError
from armctl.model import arm_from_text
from armctl.model.calibration import Curve
from armctl.outputs import open_output, save_figure, write_output

LENGTHS_COLUMNS = ("segment", "chamber", "pressure_kpa", "l1_mm", "l2_mm", "l3_mm")


@dataclass
class IdentRecord:
    """Identification data as arrays (n rows). ``chamber`` is 1-3, 0 for a rest row."""

    segment: np.ndarray  # (n,) 1-based
    chamber: np.ndarray  # (n,) 1-based actuated chamber within the segment; 0 = none
    pressure_kpa: np.ndarray  # (n,)
    lengths_mm: np.ndarray  # (n, 3) the segment's three chamber lengths
    repetition: np.ndarray | None = None
    source: str = ""


@dataclass
class CurveFit:
    pressure_kpa: np.ndarray  # fitted table, sorted, starts at 0
    length_mm: np.ndarray
    data_pressure_kpa: np.ndarray
    data_length_mm: np.ndarray
    residual_mm: np.ndarray
    direction: int  # +1 non-decreasing, -1 non-increasing

    def as_dict(self) -> dict[str, Any]:
        r = self.residual_mm
        return {
            "table": [
                [float(p), float(v)] for p, v in zip(self.pressure_kpa, self.length_mm, strict=True)
            ],
            "n_points": int(len(self.data_pressure_kpa)),
            "direction": "increasing" if self.direction > 0 else "decreasing",
            "residual_rms_mm": float(np.sqrt(np.mean(r**2))) if len(r) else None,
            "residual_max_mm": float(np.max(np.abs(r))) if len(r) else None,
        }


@dataclass
class SegmentFit:
    segment: int  # 1-based
    rest_mm: float
    actuated: CurveFit
    passive: CurveFit
    warnings: list[str] = field(default_factory=list)


def isotonic(y: np.ndarray, w: np.ndarray | None = None, increasing: bool = True) -> np.ndarray:
    """Weighted least-squares monotone fit (pool adjacent violators), O(n)."""
    y = np.asarray(y, dtype=float)
    w = np.ones_like(y) if w is None else np.asarray(w, dtype=float)
    if not increasing:
        return -isotonic(-y, w, True)
    vals: list[float] = []
    wts: list[float] = []
    cnt: list[int] = []
    for yi, wi in zip(y, w, strict=True):
        vals.append(float(yi))
        wts.append(float(wi))
        cnt.append(1)
        while len(vals) > 1 and vals[-2] > vals[-1]:
            wsum = wts[-2] + wts[-1]
            v = (vals[-2] * wts[-2] + vals[-1] * wts[-1]) / wsum
            c = cnt[-2] + cnt[-1]
            vals[-2:], wts[-2:], cnt[-2:] = [v], [wsum], [c]
    return np.repeat(vals, cnt)


def fit_curve(
    p: np.ndarray,
    length: np.ndarray,
    rest_mm: float,
    direction: int | None = None,
    level_decimals: int = 3,
) -> CurveFit:
    """Monotone table through level means, anchored at (0 kPa, rest_mm)."""
    p = np.asarray(p, dtype=float)
    length = np.asarray(length, dtype=float)
    ok = np.isfinite(p) & np.isfinite(length)
    p, length = p[ok], length[ok]
    levels, inv = np.unique(np.round(p, level_decimals), return_inverse=True)
    sums = np.bincount(inv, weights=length, minlength=len(levels))
    counts = np.bincount(inv, minlength=len(levels)).astype(float)
    means = sums / counts
    if levels.size == 0 or levels[0] > 0:
        levels = np.concatenate([[0.0], levels])
        means = np.concatenate([[rest_mm], means])
        counts = np.concatenate([[max(1.0, counts.max() if counts.size else 1.0)], counts])
        inv = inv + 1
    if direction is None:
        if len(levels) > 1 and np.ptp(levels) > 0:
            slope = np.polyfit(levels, means, 1, w=np.sqrt(counts))[0]
        else:
            slope = 0.0
        direction = 1 if slope >= 0 else -1
    fitted = isotonic(means, counts, increasing=direction > 0)
    return CurveFit(
        pressure_kpa=levels,
        length_mm=fitted,
        data_pressure_kpa=p,
        data_length_mm=length,
        residual_mm=length - fitted[inv],
        direction=direction,
    )


def fit_segments(
    rec: IdentRecord, rest_default_mm: dict[int, float] | None = None
) -> list[SegmentFit]:
    """Fit the actuated and passive curves of every segment with rows that pressurise one of
    its chambers; a segment with only rest rows (or none) is not fitted (the caller takes it
    from the base arm). InputError when no segment has such rows."""
    out: list[SegmentFit] = []
    pressurised = (rec.chamber >= 1) & (rec.chamber <= 3) & (rec.pressure_kpa > 0)
    if not pressurised.any():
        raise InputError(
            "no rows with a pressurised chamber in any segment (identification data "
            "pressurises one chamber of a segment at a time, as "
            "protocols/identification.yaml does)"
        )
    for seg in sorted({int(s) for s in rec.segment[pressurised]}):
        m = rec.segment == seg
        ch = rec.chamber[m].astype(int)
        p = rec.pressure_kpa[m]
        ls = rec.lengths_mm[m]
        warns: list[str] = []
        rest_rows = (ch == 0) | (p == 0)
        if rest_rows.any():
            rest = float(np.nanmean(ls[rest_rows]))
        elif rest_default_mm and seg in rest_default_mm:
            rest = float(rest_default_mm[seg])
            warns.append(f"segment {seg}: no 0 kPa rows, rest length {rest:.2f} mm from the arm")
        else:
            raise InputError(f"segment {seg}: no 0 kPa rows and no rest length to start from")
        act = (ch >= 1) & (ch <= 3) & (p > 0)
        idx = np.nonzero(act)[0]
        a_len = ls[idx, ch[idx] - 1]
        others = np.array([[j for j in range(3) if j != c - 1] for c in ch[idx]])
        p_len = np.take_along_axis(ls[idx], others, axis=1)
        actuated = fit_curve(p[idx], a_len, rest, direction=1)
        passive = fit_curve(np.repeat(p[idx], 2), p_len.reshape(-1), rest)
        if actuated.length_mm[-1] <= actuated.length_mm[0]:
            warns.append(f"segment {seg}: the actuated chamber does not elongate with pressure")
        out.append(SegmentFit(seg, rest, actuated, passive, warns))
    return out


def read_lengths_csv(path: str | Path) -> IdentRecord:
    """Identification CSV: ``segment,chamber,pressure_kpa,l1_mm,l2_mm,l3_mm[,repetition]``.

    ``segment`` and ``chamber`` are 1-based (``chamber`` = the pressurised chamber of that
    segment, 0 for a rest row at 0 kPa); ``l1_mm..l3_mm`` the segment's three measured chamber
    lengths. '#' starts a comment line; extra columns are ignored.
    """
    table = CsvTable(path, LENGTHS_COLUMNS)
    seg, ch, pr, ls, rep = [], [], [], [], []
    for row in table:

        def num(name: str, row: CsvRow = row) -> float:
            return row.number(name, default="")  # a short row: '' is not a number

        s, c, pk = num("segment"), num("chamber"), num("pressure_kpa")
        if s < 1 or s != int(s):
            raise row.error("must be a segment number >= 1", "segment")
        if c not in (0, 1, 2, 3):
            raise row.error("must be 1, 2 or 3 (0 for a rest row)", "chamber")
        if pk < 0:
            raise row.error("must be >= 0", "pressure_kpa")
        lens = [num(f"l{j}_mm") for j in (1, 2, 3)]
        for j, v in enumerate(lens, start=1):
            if v <= 0:
                raise row.error("length must be > 0", f"l{j}_mm")
        seg.append(int(s))
        ch.append(int(c))
        pr.append(pk)
        ls.append(lens)
        rep.append(num("repetition") if row.has("repetition") else math.nan)
    if table.header is None or not seg:
        raise InputError(
            f"no data rows (expected a header {','.join(LENGTHS_COLUMNS)} and rows)", file=str(path)
        )
    return IdentRecord(
        np.array(seg),
        np.array(ch),
        np.array(pr, dtype=float),
        np.array(ls, dtype=float),
        np.array(rep),
        source=str(table.path),
    )


def write_lengths_csv(path: str | Path, rec: IdentRecord, force: bool = False) -> None:
    with open_output(path, force=force, text=True, flag="--lengths-csv") as f:
        w = csv.writer(f)
        w.writerow([*LENGTHS_COLUMNS, "repetition"])
        reps = rec.repetition if rec.repetition is not None else np.full(len(rec.segment), -1)
        for s, c, p, lens, r in zip(
            rec.segment, rec.chamber, rec.pressure_kpa, rec.lengths_mm, reps, strict=True
        ):
            w.writerow(
                [
                    int(s),
                    int(c),
                    f"{p:g}",
                    *(f"{v:.4f}" for v in lens),
                    "" if not np.isfinite(r) else int(r),
                ]
            )


def plot_fits(
    fits: list[SegmentFit],
    path: str | Path,
    title: str = "Pressure-length calibration",
    force: bool = False,
) -> None:
    """Fig. 5-like figure: length vs pressure and relative elongation. Raw points (every
    measured row) are small dots; the fitted table's knots are circles; the curve through them
    is the monotone PCHIP interpolant the model evaluates, not straight segments."""
    import matplotlib  # lazy: matplotlib (~0.5 s), only with --plot

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # lazy: after choosing the Agg backend

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(9.5, 4.0), dpi=110)
    colors: dict[int, str] = {}
    for f in fits:
        for curve, style in ((f.actuated, "-"), (f.passive, "--")):
            kind = "pressurised chamber" if curve is f.actuated else "passive chambers"
            x = np.asarray(curve.pressure_kpa, dtype=float)
            y = np.asarray(curve.length_mm, dtype=float)
            xs = np.linspace(x[0], x[-1], 200)
            ys = Curve(x, y)(xs) if len(x) > 1 else np.full_like(xs, y[0])
            (line,) = a1.plot(xs, ys, style, lw=1.4, label=f"segment {f.segment}, {kind}: fit")
            colors.setdefault(f.segment, line.get_color())
            a1.plot(x, y, "o", ms=4, mfc="none", color=line.get_color())
            a1.plot(
                curve.data_pressure_kpa,
                curve.data_length_mm,
                ".",
                ms=3,
                color=line.get_color(),
                alpha=0.45,
            )
        x = np.asarray(f.actuated.pressure_kpa, dtype=float)
        y = np.asarray(f.actuated.length_mm, dtype=float)
        xs = np.linspace(x[0], x[-1], 200)
        ys = Curve(x, y)(xs) if len(x) > 1 else np.full_like(xs, y[0])
        (line,) = a2.plot(
            xs,
            (ys - f.rest_mm) / f.rest_mm * 100,
            lw=1.4,
            color=colors[f.segment],
            label=f"segment {f.segment}: fit",
        )
        a2.plot(x, (y - f.rest_mm) / f.rest_mm * 100, "o", ms=4, mfc="none", color=line.get_color())
    # one legend entry each for what the marker styles mean
    a1.plot([], [], "o", ms=4, mfc="none", color="0.3", label="fitted table (knots)")
    a1.plot([], [], ".", ms=3, color="0.3", alpha=0.6, label="measured rows")
    a1.set_xlabel("pressure (kPa)")
    a1.set_ylabel("chamber length (mm)")
    a1.set_title("chamber length", fontsize=9)
    a1.legend(fontsize=6.5)
    a1.grid(alpha=0.3)
    a2.set_xlabel("pressure (kPa)")
    a2.set_ylabel("elongation (%)")
    a2.set_title("elongation of the pressurised chamber", fontsize=9)
    a2.legend(fontsize=7)
    a2.grid(alpha=0.3)
    fig.suptitle(title + " (curves: monotone PCHIP, as the model interpolates)", fontsize=10)
    fig.tight_layout()
    save_figure(fig, path, force=force)


MIN_STEP_MM = 1e-3


def strictly_increasing(y: np.ndarray, step: float = MIN_STEP_MM) -> np.ndarray:
    """``y`` made strictly increasing: a flat stretch gets ``step`` mm per point."""
    out = np.array(y, dtype=float)
    for i in range(1, len(out)):
        out[i] = max(out[i], out[i - 1] + step)
    return out


def arm_config_with_fits(
    base_config: Any, fits: list[SegmentFit], name: str | None = None
) -> dict[str, Any]:
    """The base arm's config as a dict with the fitted segments' calibration replaced."""
    cfg = base_config.model_dump(mode="json")
    n = len(cfg["segments"])
    for f in fits:
        if not 1 <= f.segment <= n:
            raise InputError(f"the data has segment {f.segment} but the arm has {n} segments")
        seg = cfg["segments"][f.segment - 1]
        act = strictly_increasing(f.actuated.length_mm)
        seg["rest_lengths_mm"] = [round(float(f.rest_mm), 4)] * 3
        seg["calibration"] = {
            "actuated": {
                "pressure_kpa": [float(p) for p in f.actuated.pressure_kpa],
                "length_mm": [round(float(v), 4) for v in act],
            },
            "passive": {
                "pressure_kpa": [float(p) for p in f.passive.pressure_kpa],
                "length_mm": [round(float(v), 4) for v in f.passive.length_mm],
            },
        }
    if name:
        cfg["name"] = name
    return cfg


def arm_yaml(path: str | Path, cfg: dict[str, Any], header: str) -> tuple[str, Any]:
    """(the arm YAML text, the Arm loaded back from it): InputError, before anything is
    written, when the fitted calibration is not a usable arm."""
    import yaml  # lazy: yaml, only when the arm file is written

    text = "".join(f"# {line}\n" if line else "#\n" for line in header.splitlines())
    text += yaml.safe_dump(cfg, sort_keys=False, default_flow_style=None, width=100)
    try:
        arm = arm_from_text(text, str(path))
    except InputError as e:
        raise InputError(f"the fitted calibration is not a usable arm: {e}") from None
    return text, arm


def write_arm_yaml(path: str | Path, cfg: dict[str, Any], header: str, force: bool = False) -> Any:
    """Write the arm YAML (validated by loading it back first); returns the Arm."""
    text, arm = arm_yaml(path, cfg, header)
    write_output(path, text, force=force, flag="--out")
    return arm
