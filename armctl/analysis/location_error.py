"""Location error as in the paper's Fig. 6, and repeatability across repetitions.

A *trial* is one measurement point of a protocol: a pressure level (``level_kpa`` tag of the
protocol step) and a repetition, with the predicted tip (the model's prediction from the
MEASURED pressures) and the measured tip marker, each averaged over the trial's window.
Following the paper's definition, the trial's location error is the Euclidean distance between
the theoretical point and the average of the experimental points.

Per group of trials that commanded the same thing (sweep, chambers, level; see
:data:`GROUPING`) we report n (trials), mean, SD (sample SD, ddof=1; 0 for one trial), max
and min of the error, and the repeatability: per-axis SD of the measured tip across
repetitions and its
RMS distance from the group's mean measured point.

Windows (how samples are picked, see :func:`trial_windows`): every capture mark opens a window
from its sample over the still period that follows (the capture segment and the hold segments
of the same protocol step after it, pressures unchanged), at most ``window_s`` long; without
capture marks, the last ``window_s`` of every hold/settle step that carries a ``level_kpa``
tag (rest and vent phases excluded).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np


@dataclass
class Trial:
    level_kpa: float
    repetition: int | None
    label: str
    sample_start: int
    sample_end: int  # exclusive
    predicted_mm: np.ndarray  # (3,)
    measured_mm: np.ndarray  # (3,)
    n_predicted: int = 0
    n_measured: int = 0
    tags: dict[str, Any] = field(default_factory=dict)
    chambers: tuple[str, ...] = ()

    @property
    def error_mm(self) -> float:
        return float(np.linalg.norm(self.predicted_mm - self.measured_mm))

    def as_dict(self) -> dict[str, Any]:
        return {
            "group": group_name(group_key(self)),
            "level_kpa": self.level_kpa,
            "repetition": self.repetition,
            "label": self.label,
            "samples": [self.sample_start, self.sample_end],
            "predicted_mm": [float(v) for v in self.predicted_mm],
            "measured_mm": [float(v) for v in self.measured_mm],
            "error_mm": self.error_mm,
            "n_predicted": self.n_predicted,
            "n_measured": self.n_measured,
        }


def _sd(x: np.ndarray) -> float:
    return float(np.std(x, ddof=1)) if len(x) > 1 else 0.0


GROUPING = (
    "trials are grouped by what was commanded: the sweep (its name), the chambers pressurised "
    "together and the level; for tagged steps outside a sweep, the chambers above 0 kPa at "
    "the window and the level_kpa tag"
)


def group_key(t: Trial) -> tuple[str, tuple[str, ...], float]:
    """What a trial commanded: (sweep name or '', chambers pressurised, level)."""
    return (str(t.tags.get("sweep") or ""), tuple(t.chambers), t.level_kpa)


def group_name(key: tuple[str, tuple[str, ...], float]) -> str:
    sweep, chambers, level = key
    what = "+".join(chambers) or "no chamber"
    return f"{sweep + ': ' if sweep else ''}{what} {level:g} kPa"


def group_stats(trials: Sequence[Trial]) -> list[dict[str, Any]]:
    """Fig. 6 statistics per group of trials that commanded the same thing (see GROUPING).

    Groups come in protocol order of their (sweep, chambers), then by level."""
    first: dict[tuple[str, tuple[str, ...]], int] = {}
    groups: dict[tuple[str, tuple[str, ...], float], list[Trial]] = {}
    for t in trials:
        k = group_key(t)
        first.setdefault(k[:2], len(first))
        groups.setdefault(k, []).append(t)
    out: list[dict[str, Any]] = []
    for key in sorted(groups, key=lambda k: (first[k[:2]], k[2])):
        group = groups[key]
        err = np.array([t.error_mm for t in group])
        meas = np.array([t.measured_mm for t in group])
        pred = np.array([t.predicted_mm for t in group])
        centre = meas.mean(axis=0)
        spread = np.linalg.norm(meas - centre, axis=1)
        out.append(
            {
                "group": group_name(key),
                "sweep": key[0] or None,
                "chambers": list(key[1]),
                "level_kpa": key[2],
                "n": len(group),
                "mean_mm": float(err.mean()),
                "sd_mm": _sd(err),
                "max_mm": float(err.max()),
                "min_mm": float(err.min()),
                "mean_predicted_mm": pred.mean(axis=0).tolist(),
                "mean_measured_mm": centre.tolist(),
                "repeatability": {
                    "measured_sd_mm": [_sd(meas[:, k]) for k in range(3)],
                    "rms_from_mean_mm": float(np.sqrt(np.mean(spread**2))),
                    "max_from_mean_mm": float(spread.max()),
                },
            }
        )
    return out


def summarize_trials(trials: Sequence[Trial]) -> dict[str, Any]:
    """Everything ``armctl analyze --json`` reports about the trials."""
    err = np.array([t.error_mm for t in trials]) if trials else np.zeros(0)
    return {
        "n_trials": len(trials),
        "grouping": GROUPING,
        "groups": group_stats(trials),
        "overall": {
            "mean_mm": float(err.mean()) if len(err) else None,
            "sd_mm": _sd(err) if len(err) else None,
            "max_mm": float(err.max()) if len(err) else None,
        },
        "trials": [t.as_dict() for t in trials],
    }


def assign_chambers(
    windows: Sequence[Window],
    command_samples: np.ndarray,
    command_kpa: np.ndarray,
    names: Sequence[str],
) -> None:
    """Set each window's ``chambers``: the sweep's ``chambers`` tag, else the chambers
    commanded above 0 kPa at the window's first sample."""
    cs = np.asarray(command_samples, dtype=np.int64)
    for w in windows:
        tagged = w.tags.get("chambers")
        if isinstance(tagged, list) and tagged:
            w.chambers = tuple(str(c) for c in tagged)
            continue
        i = int(np.searchsorted(cs, w.start, side="right")) - 1
        if 0 <= i < len(cs):
            row = np.asarray(command_kpa[i], dtype=float)
            w.chambers = tuple(n for n, v in zip(names, row, strict=False) if v > 0)


# --- windows from the protocol's step and capture records ------------------------------------


@dataclass
class Window:
    start: int
    end: int  # exclusive
    level_kpa: float
    repetition: int | None
    label: str
    tags: dict[str, Any]
    chambers: tuple[str, ...] = ()


def _level(tags: dict[str, Any] | None) -> float | None:
    if not tags:
        return None
    v = tags.get("level_kpa")
    try:
        return None if v is None else float(v)
    except (TypeError, ValueError):
        return None


def _rep(tags: dict[str, Any]) -> int | None:
    v = tags.get("repetition")
    try:
        return None if v is None else int(v)
    except (TypeError, ValueError):
        return None


def trial_windows(
    steps: Sequence[dict[str, Any]],
    captures: Sequence[dict[str, Any]],
    rate_hz: float,
    n_samples_total: int,
    window_s: float = 0.2,
) -> list[Window]:
    """Sample windows for the trials (see the module doc).

    ``steps`` are ``armctl.ProtocolStep`` objects (sample, n_samples, step_index, tags),
    ``captures`` ``armctl.Capture`` objects, both in log order.
    """
    win = max(1, int(round(window_s * rate_hz)))
    steps = sorted(steps, key=lambda s: int(s.get("sample", 0)))
    # a step's actual end: the next step's start (a settle may end early), else its n_samples
    ends: list[int] = []
    for i, s in enumerate(steps):
        start = int(s.get("sample", 0))
        planned = start + max(1, int(s.get("n_samples", 1) or 1))
        nxt = int(steps[i + 1].get("sample", planned)) if i + 1 < len(steps) else planned
        ends.append(min(planned, nxt) if i + 1 < len(steps) else min(planned, n_samples_total))
    by_index: dict[int, tuple[dict[str, Any], int]] = {}
    for s, e in zip(steps, ends, strict=True):
        by_index.setdefault(int(s.get("step_index", -1)), (s, e))

    out: list[Window] = []
    tagged = [c for c in captures if _level(_merged_tags(c, by_index)) is not None]
    if tagged:
        spans = (
            np.array([int(s.get("sample", 0)) for s in steps], dtype=np.int64),
            np.array(ends, dtype=np.int64),
        )
        for c in tagged:
            tags = _merged_tags(c, by_index)
            start = int(c.get("sample", 0))
            end = _still_end(steps, ends, spans, start, int(c.get("step_index", -1)))
            end = max(start + 1, min(end, start + win))
            out.append(
                Window(
                    start,
                    end,
                    _level(tags),
                    _rep(tags),  # type: ignore[arg-type]
                    str(c.get("label", "")),
                    tags,
                )
            )
        return out
    for s, e in zip(steps, ends, strict=True):
        tags = dict(s.get("tags") or {})
        lv = _level(tags)
        if lv is None or s.get("kind") not in (None, "hold", "settle", "capture"):
            continue
        if tags.get("phase") in ("rest", "vent", "rise"):
            continue
        start = max(int(s.get("sample", 0)), e - win)
        if e > start:
            out.append(Window(start, e, lv, _rep(tags), str(s.get("label", "")), tags))
    return out


_STILL = ("hold", "settle", "capture")


def _still_end(
    steps: Sequence[dict[str, Any]],
    ends: Sequence[int],
    spans: tuple[np.ndarray, np.ndarray],
    sample: int,
    step_index: int,
) -> int:
    """End of the still period a capture mark opens: the capture's own segment and the
    following hold segments of the same protocol step (pressures unchanged). ``spans``:
    (start, end) sample of each step, as arrays."""
    i = _step_at(spans, sample)
    if i is None:
        return sample + 1
    end = ends[i]
    for j in range(i + 1, len(steps)):
        s = steps[j]
        tags = s.get("tags") or {}
        if (
            int(s.get("step_index", -2)) != step_index
            or s.get("kind") not in _STILL
            or tags.get("phase") in ("rest", "vent", "rise")
        ):
            break
        end = ends[j]
    return end


def _merged_tags(c: dict[str, Any], by_index: dict[int, tuple[dict[str, Any], int]]) -> dict:
    tags: dict[str, Any] = {}
    step = by_index.get(int(c.get("step_index", -1)))
    if step is not None:
        tags.update(step[0].get("tags") or {})
    tags.update(c.get("tags") or {})
    return tags


def _step_at(spans: tuple[np.ndarray, np.ndarray], sample: int) -> int | None:
    """The first step whose [start, end) holds ``sample``."""
    starts, ends = spans
    hit = np.flatnonzero((starts <= sample) & (sample < ends))
    return int(hit[0]) if len(hit) else None


def trials_from_arrays(
    windows: Iterable[Window],
    pred_samples: np.ndarray,
    pred_tip: np.ndarray,
    marker_samples: np.ndarray,
    marker_tip: np.ndarray,
) -> tuple[list[Trial], list[str]]:
    """Average predictions and tip markers inside each window. Returns (trials, warnings).

    ``pred_samples`` (n,) int with ``pred_tip`` (n, 3); ``marker_samples`` (m,) with
    ``marker_tip`` (m, 3). Both sample arrays need not be sorted.
    """
    ps = np.asarray(pred_samples, dtype=np.int64)
    ms = np.asarray(marker_samples, dtype=np.int64)
    po, mo = np.argsort(ps, kind="stable"), np.argsort(ms, kind="stable")
    ps, pt = ps[po], np.asarray(pred_tip, dtype=float).reshape(-1, 3)[po]
    ms, mt = ms[mo], np.asarray(marker_tip, dtype=float).reshape(-1, 3)[mo]
    trials: list[Trial] = []
    warnings: list[str] = []
    for w in windows:
        a, b = np.searchsorted(ps, w.start), np.searchsorted(ps, w.end)
        c, d = np.searchsorted(ms, w.start), np.searchsorted(ms, w.end)
        pw = pt[a:b][np.isfinite(pt[a:b]).all(axis=1)]
        mw = mt[c:d][np.isfinite(mt[c:d]).all(axis=1)]
        if len(pw) == 0 or len(mw) == 0:
            what = "predictions" if len(pw) == 0 else "tip markers"
            warnings.append(
                f"{w.label or 'trial'} ({w.level_kpa:g} kPa, samples {w.start}-{w.end}): "
                f"no {what} in the window, skipped"
            )
            continue
        trials.append(
            Trial(
                level_kpa=w.level_kpa,
                repetition=w.repetition,
                label=w.label,
                sample_start=w.start,
                sample_end=w.end,
                predicted_mm=pw.mean(axis=0),
                measured_mm=mw.mean(axis=0),
                n_predicted=len(pw),
                n_measured=len(mw),
                tags=w.tags,
                chambers=w.chambers,
            )
        )
    return trials, warnings


# The paper's Fig. 6 as its text reports it (S motion, five repetitions): the mean stays
# below 5.8 mm up to 70 kPa (largest SD 0.59 mm at 60 kPa); 39.5 mm, SD 3.32 mm at 80 kPa.
PAPER_FIG6 = {"below_mm_to_70": 5.8, "sd_60_mm": 0.59, "mean_80_mm": 39.5, "sd_80_mm": 3.32}


def plot_groups(
    groups: list[dict[str, Any]],
    path: str | Path,
    title: str,
    *,
    paper: bool = False,
    force: bool = False,
) -> None:
    """Fig. 6-like plot: mean error per level with +-1 SD error bars, one line per commanded
    chamber set (sweep and chambers), n written at each point."""
    import matplotlib

    from armctl.outputs import save_figure

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    series: dict[str, list[dict[str, Any]]] = {}
    for g in groups:
        name = (f"{g['sweep']}: " if g["sweep"] else "") + ("+".join(g["chambers"]) or "-")
        series.setdefault(name, []).append(g)
    fig, ax = plt.subplots(figsize=(6.0, 4.2), dpi=110)
    many = len(series) > 8
    for name, gs in series.items():
        x = [g["level_kpa"] for g in gs]
        y = [g["mean_mm"] for g in gs]
        ax.errorbar(
            x,
            y,
            yerr=[g["sd_mm"] for g in gs],
            marker="o",
            ms=3 if many else 5,
            capsize=3 if many else 4,
            lw=0.8 if many else 1.5,
            label=None if many else f"{name}",
        )
        if not many:
            for xi, yi, g in zip(x, y, gs, strict=True):
                ax.annotate(
                    f"n={g['n']}",
                    (xi, yi),
                    textcoords="offset points",
                    xytext=(5, -10),
                    fontsize=7,
                    color="0.35",
                )
    if paper:
        ax.errorbar(
            [80.0],
            [PAPER_FIG6["mean_80_mm"]],
            yerr=[PAPER_FIG6["sd_80_mm"]],
            marker="s",
            color="0.4",
            ls="none",
            capsize=4,
            label="paper, 80 kPa (mean, SD)",
        )
        ax.hlines(
            PAPER_FIG6["below_mm_to_70"],
            40,
            70,
            colors="0.4",
            linestyles="--",
            label=f"paper: below {PAPER_FIG6['below_mm_to_70']} mm up to 70 kPa",
        )
    ns = sorted({g["n"] for g in groups})
    n_text = f"n = {ns[0]}" if len(ns) == 1 else f"n = {ns[0]}-{ns[-1]}"
    note = f"error bars: \u00b11 SD (sample SD) over the trials of each point, {n_text} per point"
    if many:
        note += f"; {len(series)} chamber sets"
    ax.set_xlabel("pressure level (kPa)")
    ax.set_ylabel("location error (mm)")
    ax.set_title(title, fontsize=10)
    ax.margins(x=0.08)
    ax.grid(alpha=0.3)
    if not many or paper:
        ax.legend(fontsize=7, loc="upper left")
    fig.text(0.01, 0.01, note, fontsize=7, color="0.3")
    fig.tight_layout(rect=(0, 0.04, 1, 1))
    save_figure(fig, path, force=force)
