"""``armctl analyze LOG``: location error per pressure level (paper Fig. 6) from a run log.

Predicted tip: ``/prediction/state`` with source ``measured`` (the model's prediction from the
measured pressures, what the paper's MATLAB simulation did with measured lengths). Measured
tip: the ``tip`` marker of ``/markers/measured`` (the fake tracker or an imported CSV). Trials
and windows: :mod:`armctl.analysis.location_error`.
"""

from __future__ import annotations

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
    force: bool = False,
) -> dict[str, Any]:
    from armctl.analysis.location_error import (
        plot_levels,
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
    data, _ = load_run(path, want_measured=False)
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
    mk = data.markers[marker]
    trials, warnings = trials_from_arrays(
        windows, data.predicted_tip.sample, data.predicted_tip.values, mk.sample, mk.values
    )
    out = summarize_trials(trials)
    out.update(
        {
            "ok": True,
            "log": str(path),
            "marker": marker,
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
        if not out["levels"]:
            raise InputError(
                "nothing to plot: no trial had both predictions and markers", field="--plot"
            )
        plot_levels(
            out["levels"], plot, title=f"Location error ({Path(path).name})", force=force
        )
        out["plot"] = str(plot)
    return out
