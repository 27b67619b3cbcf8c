"""``armctl compare-arms LOG --arm A --arm B``: which arm file predicts this log better.

Two or more arms predict the same run log: each arm's prediction of every sample from the
MEASURED pressures (the run's own prediction rules: :class:`armctl.predict.Predictor`,
clipped to the arm's calibrated range), against the same marker (``tip`` or ``s<k>_end``),
averaged over the same trial windows that ``armctl analyze`` uses
(:mod:`armctl.analysis.trial_windows`), grouped as ``analyze`` groups them
(:mod:`armctl.analysis.location_error`). Per group and per arm: n, mean, p95 and max of the
trials' location errors, and which arm is better (lower mean; a tie within 1 um is no
winner). Overall: the same over every trial, and how many groups each arm wins.

This is how a lab decides which arm file to keep: run a log the arms were not fitted on
(an S-motion or random-pose run), compare, keep the one that wins.
"""

from __future__ import annotations

import re
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from armctl.analysis.analyze import TIP_MARKER, _marker_error
from armctl.analysis.location_error import group_key, group_name, group_stats, trials_from_arrays
from armctl.analysis.logdata import load_run
from armctl.analysis.trial_windows import assign_chambers, check_window_s, run_windows
from armctl.errors import InputError
from armctl.model import load_arm
from armctl.predict import Predictor

__all__ = ["BUILTIN", "TIE_MM", "compare_arms"]

BUILTIN = "built-in"
TIE_MM = 1e-3  # means closer than this are a tie (1 um: far below any marker)


def _load_arms(arms: Sequence[str | Path], n_channels: int) -> list[tuple[str, Any]]:
    if len(arms) < 2:
        raise InputError(
            f"give at least two arms to compare (got {len(arms)}): --arm A.yaml --arm B.yaml "
            f"('{BUILTIN}' is the built-in arm)",
            field="--arm",
        )
    out: list[tuple[str, Any]] = []
    seen: dict[str, str] = {}
    for a in arms:
        label = str(a)
        key = BUILTIN if label == BUILTIN else str(Path(label).resolve())
        if key in seen:
            raise InputError(f"{label!r} is given twice (as {seen[key]!r})", field="--arm")
        seen[key] = label
        arm = load_arm(None if label == BUILTIN else Path(label))
        if int(arm.n_chambers) != n_channels:
            raise InputError(
                f"{label}: the arm has {arm.n_chambers} chambers but the log has {n_channels} "
                "pressure channels",
                field="--arm",
            )
        out.append((label, arm))
    return out


def _stats(err: np.ndarray) -> dict[str, Any]:
    if len(err) == 0:
        return {"n": 0, "mean_mm": None, "p95_mm": None, "max_mm": None}
    return {
        "n": int(len(err)),
        "mean_mm": float(err.mean()),
        "p95_mm": float(np.percentile(err, 95)),
        "max_mm": float(err.max()),
    }


def _better(labels: list[str], stats: list[dict[str, Any]]) -> str | None:
    """The label with the lowest mean, None for a tie (or no data)."""
    means = sorted((s["mean_mm"], k) for k, s in enumerate(stats) if s["mean_mm"] is not None)
    if len(means) < 2:
        return None
    if means[1][0] - means[0][0] < TIE_MM:
        return None
    return labels[means[0][1]]


def _predicted(arm: Any, values: np.ndarray, segment_end: int | None) -> np.ndarray:
    """(n, 3) predicted tip (or segment end) from measured pressures; NaN where none."""
    if len(values) == 0:
        return np.zeros((0, 3))
    kin = Predictor(arm).kinematics(values)
    if segment_end is None:
        pos = np.array(kin.tip, dtype=float)
    else:
        pos = np.array(kin.frames[:, segment_end - 1, :3, 3], dtype=float)
    pos[~np.asarray(kin.ok, dtype=bool)] = np.nan
    return pos


def compare_arms(
    path: str | Path,
    arms: Sequence[str | Path],
    *,
    window_s: float = 0.2,
    marker: str = "tip",
) -> dict[str, Any]:
    """Every arm's location error on one log, per capture group (see the module doc)."""
    t0 = time.perf_counter()
    check_window_s(window_s)
    end = re.fullmatch(r"s(\d+)_end", marker)
    if marker != TIP_MARKER and end is None:
        raise InputError(
            f"{marker!r}: use 'tip' or 's<k>_end' (the end of segment k, below the last)",
            field="--marker",
        )
    if len(arms) < 2:
        _load_arms(arms, 0)  # the error, before the log is read
    data, log = load_run(path, want_state=False, want_measured=True)
    loaded = _load_arms(arms, data.n_channels)
    n_seg = int(loaded[0][1].n_segments)
    if marker not in data.markers or (end is not None and not 1 <= int(end.group(1)) < n_seg):
        raise _marker_error(marker, list(data.markers), n_seg, str(path))
    mk = data.markers[marker]
    windows, period = run_windows(data, log, mk, window_s)
    if not windows:
        raise InputError(
            "nothing to compare: the log has no capture marks and no hold steps with a "
            "level_kpa tag",
            file=str(path),
        )
    names = (data.metadata.get("run", {}).get("channels") or "").split(",")
    if len(names) != data.n_channels:
        names = [f"ch{i + 1}" for i in range(data.n_channels)]
    assign_chambers(windows, data.command.sample, data.command.values, names)
    # only the measured samples inside a window are predicted
    ms = np.asarray(data.measured.sample, dtype=np.int64)
    inside = np.zeros(len(ms), dtype=bool)
    order = np.argsort(ms, kind="stable")
    sorted_ms = ms[order]
    for w in windows:
        a, b = np.searchsorted(sorted_ms, w.start), np.searchsorted(sorted_ms, w.end)
        inside[order[a:b]] = True
    samples = ms[inside]
    values = np.asarray(data.measured.values, dtype=float)[inside]
    labels = [label for label, _ in loaded]
    per_arm: list[list[Any]] = []
    warnings: list[str] = []
    for label, arm in loaded:
        pred = _predicted(arm, values, None if end is None else int(end.group(1)))
        trials, warn, _ = trials_from_arrays(
            windows, samples, pred, mk.sample, mk.values, marker=marker
        )
        per_arm.append(trials)
        if label == labels[0]:
            warnings += warn
    # the groups in analyze's order (the first arm's trials; every arm has the same windows)
    first = per_arm[0] or [t for ts in per_arm for t in ts]
    order_groups = [g["group"] for g in group_stats(first)]
    by_group: list[dict[str, np.ndarray]] = []
    meta: dict[str, dict[str, Any]] = {}
    for trials in per_arm:
        errs: dict[str, list[float]] = {}
        for t in trials:
            key = group_key(t)
            name = group_name(key)
            errs.setdefault(name, []).append(t.error_mm)
            meta.setdefault(
                name,
                {
                    "group": name,
                    "sweep": key[0] or None,
                    "chambers": list(key[1]),
                    "level_kpa": key[2],
                    "direction": key[4] or None,
                },
            )
        by_group.append({k: np.array(v) for k, v in errs.items()})
    extra = [g for g in meta if g not in order_groups]
    groups: list[dict[str, Any]] = []
    wins = dict.fromkeys(labels, 0)
    for name in order_groups + extra:
        stats = [_stats(bg.get(name, np.zeros(0))) for bg in by_group]
        best = _better(labels, stats)
        if best is not None:
            wins[best] += 1
        groups.append(
            {
                **meta[name],
                "arms": [{"label": label, **s} for label, s in zip(labels, stats, strict=True)],
                "better": best,
            }
        )
    overall = [_stats(np.array([t.error_mm for t in trials])) for trials in per_arm]
    best_overall = _better(labels, overall)
    protocol = data.metadata.get("run", {}).get("protocol") or Path(path).stem
    if data.truncated:
        warnings.append(f"the log is truncated ({data.error}); compared what was read")
    return {
        "version": 1,
        "ok": True,
        "log": str(path),
        "protocol": protocol,
        "marker": marker,
        "predicted": "tip" if end is None else f"segment {end.group(1)} end",
        "window_s": window_s,
        "arms": [
            {
                "label": label,
                "name": str(arm.spec.name),
                "source": str(arm.source),
                "overall": o,
                "groups_better": wins[label],
            }
            for (label, arm), o in zip(loaded, overall, strict=True)
        ],
        "better": best_overall,
        "n_groups": len(groups),
        "groups": groups,
        "warnings": warnings + list(data.notes),
        "truncated": data.truncated,
        "elapsed_s": round(time.perf_counter() - t0, 4),
    }
