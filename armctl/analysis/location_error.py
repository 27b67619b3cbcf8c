"""Location error as in the paper's Fig. 6, and repeatability across repetitions.

A *trial* is one measurement point of a protocol (a capture mark, see
:mod:`armctl.analysis.trial_windows`): what was commanded (a sweep's ``level_kpa`` tag, else
the chambers above 0 kPa at the capture and their levels; in a hysteresis sweep, whether the
level was reached going up or coming down) and a repetition, with the predicted
tip (the model's prediction from the MEASURED pressures) and the measured tip marker, each
averaged over the trial's window. Following the paper's definition, the trial's location error
is the Euclidean distance between the theoretical point and the average of the experimental
points.

Per group of trials that commanded the same thing (see :data:`GROUPING`) we report n (trials),
mean, SD (sample SD, ddof=1), max and min of the error, and the repeatability: per-axis SD of
the measured tip across repetitions and its RMS and largest distance from the group's mean
measured point. With one trial the SD and the repeatability are undefined: ``None`` (JSON
``null``), never 0.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from armctl.analysis.trial_windows import Window, assign_chambers, trial_windows

__all__ = [
    "GROUPING",
    "Trial",
    "Window",
    "assign_chambers",
    "group_key",
    "group_name",
    "group_stats",
    "summarize_trials",
    "trial_windows",
    "trials_from_arrays",
]

GroupKey = tuple[str, tuple[str, ...], float, tuple[float, ...], str]
# a hysteresis sweep's direction tag (sweep ``return: down``): up before down at a level
_DIRECTION_ORDER = {"": 0, "up": 1, "down": 2}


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
    levels_kpa: tuple[float, ...] = ()  # commanded level of each chamber at the capture
    level_tagged: bool = True  # level_kpa is the step's tag (else: from the commands)

    @property
    def error_mm(self) -> float:
        return float(np.linalg.norm(self.predicted_mm - self.measured_mm))

    def as_dict(self) -> dict[str, Any]:
        return {
            "group": group_name(group_key(self)),
            "level_kpa": self.level_kpa,
            "direction": self.direction,
            "repetition": self.repetition,
            "label": self.label,
            "samples": [self.sample_start, self.sample_end],
            "predicted_mm": [float(v) for v in self.predicted_mm],
            "measured_mm": [float(v) for v in self.measured_mm],
            "error_mm": self.error_mm,
            "n_predicted": self.n_predicted,
            "n_measured": self.n_measured,
            "chambers": list(self.chambers),
            "levels_kpa": [_finite_or_none(v) for v in self.levels_kpa],
        }

    @property
    def direction(self) -> str | None:
        """The sweep's ``direction`` tag (``up`` / ``down``, sweep ``return: down`` or
        ``hold``), None without one."""
        d = self.tags.get("direction")
        return str(d) if d else None


def _finite_or_none(v: float) -> float | None:
    return float(v) if np.isfinite(v) else None


def _sd(x: np.ndarray) -> float | None:
    """Sample SD (ddof=1); None (undefined) for fewer than two values."""
    return float(np.std(x, ddof=1)) if len(x) > 1 else None


GROUPING = (
    "trials are grouped by what was commanded: in a sweep, the sweep (its name), the chambers "
    "pressurised together and the level; outside a sweep, the chambers above 0 kPa at the "
    "capture and their commanded levels (a level_kpa tag, where given, is the level); a "
    "level reached going up and going down (a sweep's direction tag) are separate groups"
)


def group_key(t: Trial) -> GroupKey:
    """What a trial commanded: (sweep name or '', chambers pressurised, level, the chambers'
    levels when they differ and no tag names the level, else (), the direction tag
    ``up`` / ``down`` or '')."""
    levels: tuple[float, ...] = ()
    if not t.level_tagged and len(set(t.levels_kpa)) > 1:
        levels = tuple(t.levels_kpa)
    sweep = str(t.tags.get("sweep") or "")
    return (sweep, tuple(t.chambers), t.level_kpa, levels, t.direction or "")


def group_name(key: GroupKey) -> str:
    sweep, chambers, level, levels, direction = key
    way = f" {direction}" if direction else ""
    if levels:
        what = " + ".join(f"{c} {v:g}" for c, v in zip(chambers, levels, strict=True))
        return f"{sweep + ': ' if sweep else ''}{what} kPa{way}"
    what = "+".join(chambers) or "no chamber"
    return f"{sweep + ': ' if sweep else ''}{what} {level:g} kPa{way}"


def group_stats(trials: Sequence[Trial]) -> list[dict[str, Any]]:
    """Fig. 6 statistics per group of trials that commanded the same thing (see GROUPING).

    Groups come in protocol order of their (sweep, chambers), then by level (at a level:
    up, then down)."""
    first: dict[tuple[str, tuple[str, ...]], int] = {}
    groups: dict[GroupKey, list[Trial]] = {}
    for t in trials:
        k = group_key(t)
        first.setdefault(k[:2], len(first))
        groups.setdefault(k, []).append(t)
    out: list[dict[str, Any]] = []
    for key in sorted(
        groups, key=lambda k: (first[k[:2]], k[2], k[3], _DIRECTION_ORDER.get(k[4], 3), k[4])
    ):
        group = groups[key]
        err = np.array([t.error_mm for t in group])
        meas = np.array([t.measured_mm for t in group])
        pred = np.array([t.predicted_mm for t in group])
        centre = meas.mean(axis=0)
        spread = np.linalg.norm(meas - centre, axis=1)
        one = len(group) < 2
        out.append(
            {
                "group": group_name(key),
                "sweep": key[0] or None,
                "chambers": list(key[1]),
                "level_kpa": key[2],
                "direction": key[4] or None,
                "levels_kpa": [_finite_or_none(v) for v in group[0].levels_kpa],
                "n": len(group),
                "mean_mm": float(err.mean()),
                "sd_mm": _sd(err),
                "max_mm": float(err.max()),
                "min_mm": float(err.min()),
                "mean_predicted_mm": pred.mean(axis=0).tolist(),
                "mean_measured_mm": centre.tolist(),
                "repeatability": {
                    "measured_sd_mm": [_sd(meas[:, k]) for k in range(3)],
                    "rms_from_mean_mm": None if one else float(np.sqrt(np.mean(spread**2))),
                    "max_from_mean_mm": None if one else float(spread.max()),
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
            "sd_mm": _sd(err),
            "max_mm": float(err.max()) if len(err) else None,
        },
        "trials": [t.as_dict() for t in trials],
    }


def trials_from_arrays(
    windows: Iterable[Window],
    pred_samples: np.ndarray,
    pred_tip: np.ndarray,
    marker_samples: np.ndarray,
    marker_tip: np.ndarray,
    marker: str = "tip",
) -> tuple[list[Trial], list[str], list[Window]]:
    """Average predictions and markers inside each window. Returns (trials, warnings, the
    windows skipped for want of markers).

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
    no_markers: list[Window] = []
    for w in windows:
        level = 0.0 if w.level_kpa is None else float(w.level_kpa)
        a, b = np.searchsorted(ps, w.start), np.searchsorted(ps, w.end)
        c, d = np.searchsorted(ms, w.start), np.searchsorted(ms, w.end)
        pw = pt[a:b][np.isfinite(pt[a:b]).all(axis=1)]
        mw = mt[c:d][np.isfinite(mt[c:d]).all(axis=1)]
        if len(pw) == 0 or len(mw) == 0:
            what = "predictions" if len(pw) == 0 else f"{marker} markers"
            if len(pw):
                no_markers.append(w)
            warnings.append(
                f"{w.label or 'trial'} ({level:g} kPa, samples {w.start}-{w.end}): "
                f"no {what} in the window, skipped"
            )
            continue
        trials.append(
            Trial(
                level_kpa=level,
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
                levels_kpa=w.levels_kpa,
                level_tagged=w.level_tagged,
            )
        )
    return trials, warnings, no_markers
