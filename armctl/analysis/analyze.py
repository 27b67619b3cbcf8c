"""``armctl analyze LOG``: location error per commanded group (paper Fig. 6) from a run log.

Predicted tip: ``/prediction/state`` with source ``measured`` (the model's prediction from the
measured pressures, what the paper's MATLAB simulation did with measured lengths). Measured
tip: the ``tip`` marker of ``/markers/measured`` (the fake tracker or an imported CSV). Trials
and windows: :mod:`armctl.analysis.trial_windows`; statistics:
:mod:`armctl.analysis.location_error`; the plot: :mod:`armctl.analysis.fig6_plot`.
"""

from __future__ import annotations

import re
import time
from pathlib import Path
from typing import Any

from armctl.analysis.fig6_plot import paper_comparable, plot_groups
from armctl.analysis.location_error import summarize_trials, trials_from_arrays
from armctl.analysis.logdata import load_run
from armctl.analysis.trial_windows import (
    assign_chambers,
    check_window_s,
    run_windows,
    tracker_period_samples,
)
from armctl.errors import InputError
from armctl.outputs import PLOT_SUFFIXES, check_output

__all__ = ["TIP_MARKER", "analyze_log", "tracker_period_samples"]

TIP_MARKER = "tip"


def _marker_error(marker: str, have: list[str], n_segments: int | None, path: str) -> InputError:
    """The error for a marker the log does not have, naming the valid ones."""
    valid = [TIP_MARKER] + ([f"s{k}_end" for k in range(1, n_segments)] if n_segments else [])
    listed = ", ".join(valid) if n_segments else ", ".join(sorted(have)) or "none"
    end = re.fullmatch(r"s(\d+)_end", marker)
    if n_segments and end is not None and int(end.group(1)) == n_segments:
        return InputError(
            f"{marker!r}: on this {n_segments}-segment arm the end of the last segment is the "
            f"'tip' marker (use --marker tip); valid markers: {listed}",
            field="--marker",
        )
    if n_segments and end is not None and int(end.group(1)) > n_segments:
        return InputError(
            f"{marker!r}: the arm has {n_segments} segment(s); valid markers: {listed}",
            field="--marker",
        )
    return InputError(
        f"the log has no {marker!r} marker on /markers/measured (markers: "
        f"{', '.join(sorted(have)) or 'none'}); run with --tracker fake or add a tracker "
        "export with 'armctl import-markers'",
        file=path,
    )


def _fix_hint(n: int, period: int, rate_hz: float) -> str:
    ms = 1000.0 * period / rate_hz
    return (
        f"{n} trial(s) had no marker sample in their window: a capture needs a still period "
        f"of at least one tracker period ({period} sample(s), {ms:g} ms) around it; in the "
        "protocol put a hold before the capture (`- kind: hold` with `duration_s` or `settle`) "
        "or give the capture a `duration_s`; in a sweep, use `settle` or `hold_s`"
    )


def analyze_log(
    path: str | Path,
    *,
    window_s: float = 0.2,
    marker: str = TIP_MARKER,
    plot: str | Path | None = None,
    paper: bool = False,
    force: bool = False,
) -> dict[str, Any]:
    """Location error per commanded group. ``marker`` is compared with the matching
    prediction: ``tip`` with the predicted tip, ``s<k>_end`` with segment k's predicted end.
    ``paper`` adds the paper's reported Fig. 6 values to the plot when they apply."""
    if plot is not None:
        check_output(plot, "--plot", force=force, suffix=PLOT_SUFFIXES)
    check_window_s(window_s)
    t0 = time.perf_counter()
    end = re.fullmatch(r"s(\d+)_end", marker)
    if marker != TIP_MARKER and end is None:
        raise InputError(
            f"{marker!r} has no prediction to compare with: use 'tip' or 's<k>_end' "
            "(the end of segment k, below the last)",
            field="--marker",
        )
    data, log = load_run(path, want_measured=False, want_segment_ends=end is not None)
    if data.predicted_tip is None or len(data.predicted_tip) == 0:
        raise InputError(
            "the log has no tip predictions (/prediction/state): run with "
            "predictions on, or make them with 'armctl replay --predict-only'",
            file=str(path),
        )
    n_seg = len(data.predicted_ends) or None
    if marker not in data.markers:
        raise _marker_error(marker, list(data.markers), n_seg, str(path))
    mk = data.markers[marker]
    windows, period = run_windows(data, log, mk, window_s)
    if not windows:
        raise InputError(
            "nothing to analyse: the log has no capture marks and no hold steps with a "
            "level_kpa tag (add `- kind: capture` steps where the arm is still, or use a "
            "sweep step)",
            file=str(path),
        )
    pred = data.predicted_tip if end is None else data.predicted_ends.get(marker)
    if pred is None:
        raise InputError(
            f"the log's predictions have no segment {end.group(1) if end else ''} "
            f"to compare {marker!r} with",
            file=str(path),
        )
    names = (data.metadata.get("run", {}).get("channels") or "").split(",")
    if len(names) != data.n_channels:
        names = [f"ch{i + 1}" for i in range(data.n_channels)]
    assign_chambers(windows, data.command.sample, data.command.values, names)
    trials, warnings, no_markers = trials_from_arrays(
        windows, pred.sample, pred.values, mk.sample, mk.values, marker=marker
    )
    if no_markers:
        warnings.append(_fix_hint(len(no_markers), period, data.rate_hz))
    out = summarize_trials(trials)
    protocol = data.metadata.get("run", {}).get("protocol") or Path(path).stem
    overlay: dict[str, Any] | None = None
    if paper:
        ok, why = paper_comparable(out["groups"])
        overlay = {"drawn": bool(ok and plot is not None), "comparable": ok, "reason": why}
        if why:
            warnings.append(why)
        elif plot is None:
            overlay["reason"] = "--paper changes only the plot: add --plot FILE.png"
            warnings.append(overlay["reason"])
    out.update(
        {
            "ok": True,
            "log": str(path),
            "protocol": protocol,
            "marker": marker,
            "predicted": "tip" if end is None else f"segment {end.group(1)} end",
            "window_s": window_s,
            "rate_hz": data.rate_hz,
            "tracker_period_samples": period,
            "samples": int(len(data.command)),
            "paper_overlay": overlay,
            "warnings": warnings + list(data.notes),
            "truncated": data.truncated,
            "elapsed_s": round(time.perf_counter() - t0, 4),
        }
    )
    if data.truncated:
        out["warnings"].append(f"the log is truncated ({data.error}); analysed what was read")
    if plot is not None:
        if not out["groups"]:
            raise InputError(
                "nothing to plot: no trial had both predictions and markers", field="--plot"
            )
        what = "tip" if end is None else f"segment {end.group(1)} end"
        plot_groups(
            out["groups"],
            str(plot),
            title=f"Location error of the {what}: protocol {protocol} ({Path(path).name})",
            paper=bool(overlay and overlay["drawn"]),
            force=force,
        )
        out["plot"] = str(plot)
    return out
