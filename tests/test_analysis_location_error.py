"""Location error analysis (paper Fig. 6): a log with a known injected error returns it."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from armctl.analysis.analyze import analyze_log
from armctl.analysis.location_error import (
    Trial,
    Window,
    level_stats,
    trial_windows,
    trials_from_arrays,
)
from armctl.errors import InputError

LEVELS = [40.0, 60.0, 80.0]
INJECT = {40.0: 2.0, 60.0: 5.0, 80.0: 30.0}  # mm, along a per-trial random direction
REPS = 4


def _injected_log(path: Path, seed: int = 0) -> dict[tuple[float, int], float]:
    """A run-shaped log: per (level, rep) a rise, a capture, a hold; predicted tips on
    /prediction/state and a tip marker offset by a known vector during the still window."""
    from armctl.log.writer import LogWriter

    rng = np.random.default_rng(seed)
    w = LogWriter(path)
    for tp, sc in (
        ("/pressure/command", "armctl.PressureCommand"),
        ("/protocol/step", "armctl.ProtocolStep"),
        ("/protocol/capture", "armctl.Capture"),
        ("/prediction/state", "armctl.ArmState"),
        ("/markers/measured", "armctl.Markers"),
    ):
        w.register(tp, sc)
    w.metadata("run", {"rate_hz": "100.0", "n_channels": "6"})
    truth: dict[tuple[float, int], float] = {}
    k = 0
    si = 0
    for lv in LEVELS:
        for rep in range(1, REPS + 1):
            tags = {"level_kpa": lv, "repetition": rep, "sweep": "s"}
            d = rng.normal(size=3)
            d /= np.linalg.norm(d)
            off = d * INJECT[lv]
            truth[(lv, rep)] = INJECT[lv]
            for kind, n, phase in (
                ("ramp", 10, "rise"),
                ("capture", 1, "capture"),
                ("hold", 30, "hold"),
                ("vent", 10, "vent"),
            ):
                w.write(
                    "/protocol/step",
                    {
                        "step_index": si,
                        "kind": kind,
                        "label": f"{lv} {rep}",
                        "sample": k,
                        "n_samples": n,
                        "tags": {**tags, "phase": phase},
                    },
                    k * 10**7,
                )
                if kind == "capture":
                    w.write(
                        "/protocol/capture",
                        {
                            "sample": k,
                            "t_mono_ns": k * 10**7,
                            "step_index": si,
                            "label": f"{lv} {rep}",
                            "tags": {**tags, "phase": phase},
                        },
                        k * 10**7,
                    )
                for _ in range(n):
                    tip = np.array([0.0, -lv / 2, 190.0 - lv / 10]) + rng.normal(0, 0.05, 3)
                    still = kind in ("capture", "hold")
                    w.write(
                        "/pressure/command",
                        {"sample": k, "t_mono_ns": k * 10**7, "step_index": si, "kpa": [lv] * 6},
                        k * 10**7,
                    )
                    w.write(
                        "/prediction/state",
                        {
                            "sample": k,
                            "t_mono_ns": k * 10**7,
                            "source": "measured",
                            "tip_mm": tip.tolist(),
                            "segments": [],
                        },
                        k * 10**7,
                    )
                    w.write(
                        "/prediction/state",
                        {
                            "sample": k,
                            "t_mono_ns": k * 10**7,
                            "source": "commanded",
                            "tip_mm": (tip + 100).tolist(),
                            "segments": [],
                        },
                        k * 10**7,
                    )
                    if k % 2 == 0:  # a 50 Hz tracker
                        m = tip + (off if still else 50.0)  # moving phases are far off
                        w.write(
                            "/markers/measured",
                            {
                                "sample": k,
                                "t_mono_ns": k * 10**7,
                                "source": "test",
                                "markers": [{"name": "tip", "position_mm": m.tolist()}],
                            },
                            k * 10**7,
                        )
                    k += 1
            si += 1
    w.close({"exit_code": "0", "reason": "done"})
    return truth


def test_injected_error_is_recovered(tmp_path: Path) -> None:
    path = tmp_path / "inj.mcap"
    truth = _injected_log(path)
    rep = analyze_log(path, window_s=0.2, plot=tmp_path / "fig6.png")
    assert rep["n_trials"] == len(truth)
    by = {lv["level_kpa"]: lv for lv in rep["levels"]}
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
    _injected_log(path, seed=1)
    app = typer.Typer()
    analysis_cmds.register(app)
    app.command("noop")(lambda: None)  # keep a multi-command app
    r = CliRunner().invoke(app, ["analyze", str(path), "--json"])
    assert r.exit_code == 0, r.output
    obj = json.loads(r.output)
    assert [lv["level_kpa"] for lv in obj["levels"]] == LEVELS
    assert set(obj["levels"][0]) >= {"n", "mean_mm", "sd_mm", "max_mm", "repeatability"}


def test_analyze_without_markers_is_input_error(tmp_path: Path) -> None:
    import sys

    sys.path.insert(0, str(Path(__file__).parent))
    from _analysis_helpers import synthetic_log

    p = tmp_path / "plain.mcap"
    synthetic_log(p, n_samples=200, predictions=True)
    with pytest.raises(InputError, match="marker"):
        analyze_log(p)


def test_level_stats_sample_sd() -> None:
    z = np.zeros(3)
    trials = [
        Trial(50.0, r, "", 0, 1, z, np.array([e, 0, 0])) for r, e in enumerate([1.0, 2.0, 4.0])
    ]
    (s,) = level_stats(trials)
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
    trials, warns = trials_from_arrays(
        ws, np.arange(20), np.zeros((20, 3)), np.arange(5), np.ones((5, 3))
    )
    assert len(trials) == 1 and trials[0].error_mm == pytest.approx(np.sqrt(3))
    assert len(warns) == 1 and "no tip markers" in warns[0]
