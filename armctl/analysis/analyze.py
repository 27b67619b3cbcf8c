"""``armctl analyze LOG``: location error per pressure level (paper Fig. 6) from a run log.

Predicted tip: ``/prediction/state`` with source ``measured`` (the model's prediction from the
measured pressures, what the paper's MATLAB simulation did with measured lengths). Measured
tip: the ``tip`` marker of ``/markers/measured`` (the fake tracker or an imported CSV). Trials
and windows: :mod:`armctl.analysis.location_error`.
"""

from __future__ import annotations

import re
import time
from pathlib import Path
from typing import Any

import numpy as np

from armctl.errors import InputError

TIP_MARKER = "tip"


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
    ``paper`` adds the paper's reported Fig. 6 values to the plot."""
    from armctl.analysis.location_error import (
        assign_chambers,
        plot_groups,
        summarize_trials,
        trial_windows,
        trials_from_arrays,
    )
    from armctl.analysis.logdata import load_run
    from armctl.outputs import PLOT_SUFFIXES, check_output

    if plot is not None:
        check_output(plot, "--plot", force=force, suffix=PLOT_SUFFIXES)
    if not (np.isfinite(window_s) and window_s > 0):
        raise InputError(f"must be > 0 s, got {window_s!r}", field="--window-s")
    t0 = time.perf_counter()
    end = re.fullmatch(r"s(\d+)_end", marker)
    if marker != TIP_MARKER and end is None:
        raise InputError(
            f"{marker!r} has no prediction to compare with: use 'tip' or 's<k>_end' "
            "(the end of segment k)",
            field="--marker",
        )
    data, _ = load_run(path, want_measured=False, want_segment_ends=end is not None)
    if data.predicted_tip is None or len(data.predicted_tip) == 0:
        raise InputError(
            "the log has no tip predictions (/prediction/state): run with "
            "predictions on, or make them with 'armctl replay --predict-only'",
            file=str(path),
        )
    if marker not in data.markers:
        have = ", ".join(sorted(data.markers)) or "none"
        raise InputError(
            f"the log has no {marker!r} marker on /markers/measured (markers: {have}); run "
            "with --tracker fake or add a tracker export with 'armctl import-markers'",
            file=str(path),
        )
    n_total = int(data.command.sample[-1]) + 1 if len(data.command) else 0
    windows = trial_windows(data.steps, data.captures, data.rate_hz, n_total, window_s)
    if not windows:
        raise InputError(
            "no pressure levels to analyse: the protocol's steps carry no "
            "level_kpa tags (use a sweep step)",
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
    mk = data.markers[marker]
    trials, warnings = trials_from_arrays(windows, pred.sample, pred.values, mk.sample, mk.values)
    out = summarize_trials(trials)
    protocol = data.metadata.get("run", {}).get("protocol") or Path(path).stem
    out.update(
        {
            "ok": True,
            "log": str(path),
            "protocol": protocol,
            "marker": marker,
            "predicted": "tip" if end is None else f"segment {end.group(1)} end",
            "window_s": window_s,
            "rate_hz": data.rate_hz,
            "samples": int(len(data.command)),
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
            paper=paper,
            force=force,
        )
        out["plot"] = str(plot)
    return out
