"""Location error analysis (paper Fig. 6): a log with a known injected error returns it."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import typer
from _analysis_helpers import INJECT, LEVELS, REPS, injected_log, synthetic_log
from typer.testing import CliRunner

from armctl.analysis.analyze import analyze_log
from armctl.analysis.location_error import (
    Trial,
    Window,
    group_stats,
    trial_windows,
    trials_from_arrays,
)
from armctl.errors import InputError


def test_injected_error_is_recovered(tmp_path: Path) -> None:
    path = tmp_path / "inj.mcap"
    truth = injected_log(path)
    rep = analyze_log(path, window_s=0.2, plot=tmp_path / "fig6.png")
    assert rep["n_trials"] == len(truth)
    by = {lv["level_kpa"]: lv for lv in rep["groups"]}
    for lv in LEVELS:
        s = by[lv]
        assert s["n"] == REPS
        assert s["mean_mm"] == pytest.approx(INJECT[lv], abs=0.05)
        assert s["max_mm"] == pytest.approx(INJECT[lv], abs=0.08)
        assert s["sd_mm"] < 0.05
        # the offset direction differs per repetition: repeatability sees the spread
        assert s["repeatability"]["rms_from_mean_mm"] > 0.3 * INJECT[lv]
    assert (tmp_path / "fig6.png").stat().st_size > 1000
    for t in rep["trials"]:
        assert t["samples"][1] - t["samples"][0] == 20  # 0.2 s at 100 Hz inside the hold


def test_analyze_cli_json(tmp_path: Path) -> None:
    from armctl.cli import analysis_cmds

    path = tmp_path / "inj.mcap"
    injected_log(path, seed=1)
    app = typer.Typer()
    analysis_cmds.register(app)
    app.command("noop")(lambda: None)  # keep a multi-command app
    r = CliRunner().invoke(app, ["analyze", str(path), "--json"])
    assert r.exit_code == 0, r.output
    obj = json.loads(r.output)
    assert [lv["level_kpa"] for lv in obj["groups"]] == LEVELS
    assert set(obj["groups"][0]) >= {"n", "mean_mm", "sd_mm", "max_mm", "repeatability"}


def test_analyze_without_markers_is_input_error(tmp_path: Path) -> None:
    p = tmp_path / "plain.mcap"
    synthetic_log(p, n_samples=200, predictions=True)
    with pytest.raises(InputError, match="marker"):
        analyze_log(p)


def test_group_stats_sample_sd() -> None:
    z = np.zeros(3)
    trials = [
        Trial(50.0, r, "", 0, 1, z, np.array([e, 0, 0])) for r, e in enumerate([1.0, 2.0, 4.0])
    ]
    (s,) = group_stats(trials)
    assert s["mean_mm"] == pytest.approx(7 / 3)
    assert s["sd_mm"] == pytest.approx(np.std([1, 2, 4], ddof=1))
    assert s["max_mm"] == 4.0 and s["min_mm"] == 1.0 and s["n"] == 3


def test_windows_without_captures_use_settled_holds() -> None:
    steps = [
        {"step_index": 0, "kind": "ramp", "sample": 0, "n_samples": 50, "tags": {"level_kpa": 40}},
        {
            "step_index": 0,
            "kind": "hold",
            "sample": 50,
            "n_samples": 100,
            "tags": {"level_kpa": 40, "repetition": 2},
        },
        {
            "step_index": 0,
            "kind": "hold",
            "sample": 150,
            "n_samples": 100,
            "tags": {"level_kpa": 40, "phase": "rest"},
        },
    ]
    (w,) = trial_windows(steps, [], 100.0, 250, window_s=0.3)
    assert (w.start, w.end, w.level_kpa, w.repetition) == (120, 150, 40.0, 2)


def test_trial_without_markers_is_reported() -> None:
    ws = [Window(0, 10, 40.0, 1, "a", {}), Window(10, 20, 40.0, 2, "b", {})]
    trials, warns, dropped = trials_from_arrays(
        ws, np.arange(20), np.zeros((20, 3)), np.arange(5), np.ones((5, 3))
    )
    assert len(trials) == 1 and trials[0].error_mm == pytest.approx(np.sqrt(3))
    assert len(warns) == 1 and "no tip markers" in warns[0]
    assert dropped == [ws[1]]


def test_the_tracker_period_quantile_is_numpys_without_numpy_ma() -> None:
    """tracker_period_samples' 99 % spacing: np.quantile's linear rule, rounded up, by one
    partition (np.quantile would import numpy.ma at start-up)."""
    from armctl.analysis.trial_windows import _ceil_quantile

    rng = np.random.default_rng(4)
    for n in (1, 2, 3, 7, 99, 100, 101, 1000, 4321):
        for _ in range(50):
            d = rng.integers(0, 6, n) * rng.integers(1, 3)
            assert _ceil_quantile(d, 0.99) == int(np.ceil(np.quantile(d, 0.99))), (n, d)
