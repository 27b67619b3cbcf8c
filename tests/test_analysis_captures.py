"""``analyze`` on hand-written protocols in demo.yaml's pattern (hold, then ``capture``): every
capture finds its markers, untagged captures are grouped by what was commanded, n = 1 has no
SD, and a trial still dropped comes with a warning that says how to fix the protocol."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from _analysis_helpers import ROOT, run_protocol
from _run_helpers import armctl

from armctl.analysis.analyze import analyze_log, tracker_period_samples
from armctl.analysis.location_error import Trial, group_stats, summarize_trials
from armctl.analysis.logdata import Series, load_run
from armctl.analysis.trial_windows import trial_windows

# demo.yaml's own pattern: ramp, settle-hold, a one-sample capture, no level_kpa tags; one
# chamber set at two levels (two repetitions each), two chambers at different levels, and a
# chamber set captured once
HAND_WRITTEN = """\
name: hand-written
description: hold, then capture, as demo.yaml does; no level_kpa tags
rate_hz: 100
limits: {max_pressure_kpa: 100, max_slew_kpa_s: 100}
steps:
"""
POINTS = [
    ({"s1c1": 40}, 2),
    ({"s1c1": 70}, 2),
    ({"s1c1": 50, "s2c2": 30}, 2),
    ({"s2c2": 60, "s2c3": 60}, 1),
]


def _protocol() -> str:
    text = HAND_WRITTEN
    for target, reps in POINTS:
        what = ", ".join(f"{c}: {v}" for c, v in target.items())
        for rep in range(reps):
            text += (
                f"  - {{kind: ramp, target_kpa: {{{what}}}, duration_s: 1.0}}\n"
                "  - {kind: hold, settle: {tol_kpa: 3, settle_s: 0.4, timeout_s: 1.5}}\n"
                f"  - {{kind: capture, label: '{what} #{rep + 1}'}}\n"
                "  - {kind: vent, duration_s: 0.5}\n"
            )
    return text


@pytest.fixture(scope="module")
def hand_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("hand")
    proto = d / "hand.yaml"
    proto.write_text(_protocol())
    slow = d / "tracker25.yaml"  # the built-in true arm, its tracker at 25 Hz (4 samples)
    builtin = (ROOT / "armctl" / "data" / "true_arm.yaml").read_text()
    assert "  rate_hz: 50.0\n" in builtin
    slow.write_text(builtin.replace("  rate_hz: 50.0\n", "  rate_hz: 25.0\n"))
    log = d / "hand.mcap"
    res = run_protocol(proto, log, time_scale=0.5, true_arm=slow)
    assert res.exit_code == 0, res.reason
    return log


def _missed_samples(log: Path) -> set[int]:
    """The samples the run's loop skipped: a "missed" event at sample k says "N sample(s)
    missed" for k - N .. k - 1 (armctl.runner.engine)."""
    from armctl.log.reader import open_log

    out: set[int] = set()
    for _t, _ts, m in open_log(log).iter_messages(topics=["/run/event"]):
        if m["event"] == "missed":
            n = int(m["message"].split(" sample(s) missed")[0])
            out.update(range(m["sample"] - n, m["sample"]))
    return out


def test_every_capture_finds_its_markers(hand_log: Path) -> None:
    data, _ = load_run(hand_log)
    n_captures = sum(reps for _, reps in POINTS)
    assert len(data.captures) == n_captures
    tip = data.markers["tip"]
    # the problem is real: most capture samples have no marker (25 Hz markers, 100 Hz run)
    marks = np.array([c["sample"] for c in data.captures])
    assert np.isin(marks, tip.sample).sum() < n_captures / 2
    rep = analyze_log(hand_log)
    assert rep["n_trials"] == n_captures
    assert not [w for w in rep["warnings"] if "skipped" in w or "no marker" in w]
    skipped = _missed_samples(hand_log)
    assert rep["tracker_period_samples"] >= 4
    for t, mark in zip(rep["trials"], marks, strict=True):
        a, b = t["samples"]
        assert a < mark < b <= mark + 1 + 20  # the hold before the capture, and the capture
        assert b - a == 20  # --window-s 0.2 at 100 Hz
        # a prediction for every sample the run logged in the window: the window's 20 less
        # the samples the loop missed there (its "missed" events; a loaded machine misses some)
        logged = int(np.count_nonzero((data.command.sample >= a) & (data.command.sample < b)))
        missed = len(skipped & set(range(a, b)))
        assert logged + missed == 20 and logged >= 10
        assert t["n_measured"] >= 4 and t["n_predicted"] == logged
        assert 0.5 < t["error_mm"] < 8.0  # the simulated arm's offset, below 70 kPa's rise


def test_untagged_captures_are_grouped_by_what_was_commanded(hand_log: Path) -> None:
    rep = analyze_log(hand_log)
    by = {g["group"]: g for g in rep["groups"]}
    assert list(by) == [
        "s1c1 40 kPa",
        "s1c1 70 kPa",
        "s1c1 50 + s2c2 30 kPa",
        "s2c2+s2c3 60 kPa",
    ]
    assert [g["n"] for g in by.values()] == [2, 2, 2, 1]
    mixed = by["s1c1 50 + s2c2 30 kPa"]
    assert mixed["chambers"] == ["s1c1", "s2c2"] and mixed["levels_kpa"] == [50.0, 30.0]
    assert mixed["level_kpa"] == 50.0  # the highest commanded level places it on the plot
    assert by["s2c2+s2c3 60 kPa"]["levels_kpa"] == [60.0, 60.0]
    assert all(g["sweep"] is None for g in rep["groups"])
    for g in rep["groups"]:
        errs = [t["error_mm"] for t in rep["trials"] if t["group"] == g["group"]]
        assert g["mean_mm"] == pytest.approx(np.mean(errs), rel=1e-9)


def test_one_trial_has_no_sd_null_in_json_dash_in_the_table(hand_log: Path) -> None:
    r = armctl("analyze", str(hand_log), "--json")
    assert r.returncode == 0, r.stderr
    obj = json.loads(r.stdout)
    one = next(g for g in obj["groups"] if g["n"] == 1)
    assert one["sd_mm"] is None
    assert one["repeatability"] == {
        "measured_sd_mm": [None, None, None],
        "rms_from_mean_mm": None,
        "max_from_mean_mm": None,
    }
    two = next(g for g in obj["groups"] if g["n"] == 2)
    assert two["sd_mm"] > 0 and two["repeatability"]["rms_from_mean_mm"] > 0
    r = armctl("analyze", str(hand_log))
    assert r.returncode == 0, r.stderr
    row = next(line for line in r.stdout.splitlines() if "s2c2+s2c3" in line)
    cells = [c.strip() for c in row.replace("\u2502", "|").split("|")]
    # sweep, chambers, level, n, mean, SD, max, repeatability
    assert cells[2:4] == ["60", "1"] and cells[5] == "-" and cells[7] == "-", cells
    assert float(cells[4]) == pytest.approx(one["mean_mm"], abs=0.006)


def test_group_stats_n1_and_overall_n1() -> None:
    t = Trial(40.0, 1, "a", 0, 1, np.zeros(3), np.array([3.0, 4.0, 0.0]))
    (g,) = group_stats([t])
    assert g["n"] == 1 and g["mean_mm"] == pytest.approx(5.0, rel=1e-9) and g["sd_mm"] is None
    assert summarize_trials([t])["overall"]["sd_mm"] is None
    assert summarize_trials([])["overall"] == {"mean_mm": None, "sd_mm": None, "max_mm": None}


# --- windows, deterministically ---------------------------------------------------------------


def _step(i: int, kind: str, sample: int, n: int, **tags: object) -> dict:
    return {"step_index": i, "kind": kind, "sample": sample, "n_samples": n, "tags": dict(tags)}


def test_a_short_capture_takes_the_still_period_before_it() -> None:
    steps = [
        _step(0, "ramp", 0, 50),
        _step(1, "settle", 50, 40),
        _step(2, "capture", 90, 1),
        _step(3, "ramp", 91, 50),
    ]
    caps = [{"sample": 90, "step_index": 2, "label": "c", "tags": {}}]
    (w,) = trial_windows(steps, caps, 100.0, 141, 0.2, min_samples=2)
    assert (w.start, w.end, w.mark, w.level_kpa) == (71, 91, 90, None)
    # a one-sample window only where the tracker samples every sample
    (w1,) = trial_windows(steps, caps, 100.0, 141, 0.2, min_samples=1)
    assert (w1.start, w1.end) == (90, 91)
    # a capture after a ramp has no still period before it: the window stays short
    (w2,) = trial_windows(steps[:1] + steps[2:], caps, 100.0, 141, 0.2, min_samples=2)
    assert (w2.start, w2.end) == (90, 91)


def test_a_sweep_capture_with_a_hold_keeps_its_window_after_the_mark() -> None:
    tags = {"sweep": "s", "level_kpa": 40, "repetition": 1}
    steps = [
        _step(0, "ramp", 0, 20, phase="rise", **tags),
        _step(0, "settle", 20, 30, phase="settle", **tags),
        _step(0, "capture", 50, 1, phase="capture", **tags),
        _step(0, "hold", 51, 3, phase="hold", **tags),
        _step(0, "vent", 54, 10, phase="vent", **tags),
    ]
    caps = [{"sample": 50, "step_index": 0, "label": "c", "tags": tags}]
    (w,) = trial_windows(steps, caps, 100.0, 64, 0.2, min_samples=2)
    assert (w.start, w.end, w.level_kpa, w.repetition) == (50, 54, 40.0, 1)
    # the hold is shorter than a tracker period: the settle's end joins the window
    (w,) = trial_windows(steps, caps, 100.0, 64, 0.2, min_samples=5)
    assert (w.start, w.end) == (34, 54)


def test_tracker_period_from_metadata_and_from_marker_spacing() -> None:
    def series(samples: list[int]) -> Series:
        s = np.array(samples, dtype=np.int64)
        return Series(s, s * 10_000_000, np.zeros((len(s), 3)))

    assert tracker_period_samples(series(list(range(0, 200, 2))), 100.0, "50") == 2
    assert tracker_period_samples(series(list(range(0, 200, 2))), 1000.0, "50") == 20
    assert tracker_period_samples(series(list(range(0, 400, 4))), 100.0, None) == 4
    jitter = np.cumsum([1, 2, 3] * 40)  # a tracker on its own clock: 1-3 samples apart
    assert tracker_period_samples(series(jitter.tolist()), 100.0, "50") == 3


def test_a_trial_still_dropped_says_how_to_fix_the_protocol(tmp_path: Path) -> None:
    """Captures right after ramps (no still period before them), markers on even samples only,
    captures on odd ones: the trials are dropped, with the fix named."""
    from armctl.log.writer import LogWriter

    path = tmp_path / "short.mcap"
    w = LogWriter(path)
    for tp, sc in (
        ("/pressure/command", "armctl.PressureCommand"),
        ("/protocol/step", "armctl.ProtocolStep"),
        ("/protocol/capture", "armctl.Capture"),
        ("/prediction/state", "armctl.ArmState"),
        ("/markers/measured", "armctl.Markers"),
    ):
        w.register(tp, sc, metadata={"rate_hz": "50"} if tp == "/markers/measured" else None)
    w.metadata("run", {"rate_hz": "100.0", "n_channels": "6", "protocol": "short"})
    k = si = 0
    for lv in (40.0, 60.0):
        for kind, n in (("ramp", 11), ("capture", 1), ("vent", 10)):
            w.write(
                "/protocol/step",
                {
                    "step_index": si,
                    "kind": kind,
                    "label": f"{kind} {lv:g}",
                    "sample": k,
                    "n_samples": n,
                    "tags": {},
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
                        "label": f"at {lv:g}",
                        "tags": {},
                    },
                    k * 10**7,
                )
            for _ in range(n):
                kpa = [lv if kind != "vent" else 0.0] + [0.0] * 5
                t = k * 10**7
                w.write(
                    "/pressure/command",
                    {"sample": k, "t_mono_ns": t, "step_index": si, "kpa": kpa},
                    t,
                )
                w.write(
                    "/prediction/state",
                    {
                        "sample": k,
                        "t_mono_ns": t,
                        "source": "measured",
                        "tip_mm": [0.0, 0.0, 190.0],
                        "segments": [],
                    },
                    t,
                )
                if k % 2 == 0:
                    w.write(
                        "/markers/measured",
                        {
                            "sample": k,
                            "t_mono_ns": t,
                            "source": "test",
                            "markers": [{"name": "tip", "position_mm": [0, 0, 191.0]}],
                        },
                        t,
                    )
                k += 1
            si += 1
    w.close({"exit_code": "0", "reason": "done"})
    rep = analyze_log(path)
    assert rep["n_trials"] == 0 and rep["tracker_period_samples"] == 2
    dropped = [x for x in rep["warnings"] if "no tip markers in the window" in x]
    assert len(dropped) == 2
    (hint,) = [x for x in rep["warnings"] if x.startswith("2 trial(s) had no marker")]
    assert "20 ms" in hint and "hold before the capture" in hint and "duration_s" in hint
