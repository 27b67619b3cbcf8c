"""Replay keeps the recorded timing: a 10-minute 100 Hz log at rate 10, no drift."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from _analysis_helpers import synthetic_log

from armctl.analysis.logdata import load_run
from armctl.errors import InputError
from armctl.log.reader import open_log
from armctl.replay.drive import replay_log
from armctl.runner.clock import VirtualClock

JITTER_NS = 200_000  # the recording's own sample-time jitter (0..0.2 ms)


@pytest.fixture(scope="module")
def ten_minutes(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, np.ndarray]:
    p = tmp_path_factory.mktemp("replay") / "ten_min.mcap"
    cmd = synthetic_log(
        p, n_samples=60_000, rate_hz=100.0, jitter_ns=JITTER_NS, shape="steps", measured=False
    )
    return p, cmd


def test_ten_minute_log_at_rate_10_has_no_drift(ten_minutes, tmp_path: Path) -> None:  # noqa: ANN001
    src, cmd = ten_minutes
    out = tmp_path / "replayed.mcap"
    rep = replay_log(
        src,
        rate=10.0,
        out=out,
        tracker="none",
        predict=False,
        time_source=VirtualClock(),
        install_signals=False,
    )
    assert rep["exit_code"] == 0 and rep["samples"] == 60_000 and rep["missed"] == 0
    new, _ = load_run(out, want_measured=False)
    # every command replayed as recorded, in order
    np.testing.assert_allclose(new.command.values, cmd, atol=1e-9)
    # achieved sample times against the recorded ones (scaled by 1/10): the only difference
    # is the recording's own jitter / 10; nothing accumulates over 60 000 samples
    rec, _ = load_run(src, want_measured=False)
    a = (new.command.t_mono_ns - new.command.t_mono_ns[0]).astype(float)
    b = (rec.command.t_mono_ns - rec.command.t_mono_ns[0]).astype(float) / 10.0
    err = a - b
    assert np.max(np.abs(err)) <= JITTER_NS / 10 + 1
    assert abs(err[-1]) <= JITTER_NS / 10 + 1  # no drift at the end of ten minutes
    t = rep["timing"]
    assert t["vs_schedule_ns"]["max"] == 0.0 and t["drift_vs_schedule_ns"] == 0.0
    centred = err - np.median(err)
    assert t["vs_recorded_ns"]["max"] == pytest.approx(np.max(np.abs(centred)), abs=1.0)
    assert abs(t["drift_vs_recorded_ns"]) <= JITTER_NS / 10
    meta = open_log(out).metadata()
    assert meta["replay"]["source_sha256"] == rep["source_sha256"]
    assert len(rep["source_sha256"]) == 64
    assert meta["run"]["replay_of"] == str(src.resolve())
    assert meta["run_status"]["exit_code"] == "0"


def test_real_clock_replay_keeps_time(tmp_path: Path) -> None:
    src = tmp_path / "short.mcap"
    synthetic_log(src, n_samples=2000, rate_hz=100.0, shape="steps", measured=False)
    out = tmp_path / "replayed.mcap"
    rep = replay_log(src, rate=10.0, out=out, tracker="none", install_signals=False)
    assert rep["exit_code"] == 0
    new, _ = load_run(out, want_measured=False)
    s, t = new.command.sample, new.command.t_mono_ns
    # absolute deadlines: sample k starts at t0 + k ms, lateness never accumulates
    span = (t[-1] - t[0]) / 1e6
    assert span == pytest.approx((s[-1] - s[0]) * 1.0, abs=5.0)
    assert rep["samples"] + rep["missed"] == 2000
    assert rep["timing"]["vs_schedule_ns"]["p50"] < 1_000_000


def test_window_and_loop_replay(ten_minutes, tmp_path: Path) -> None:  # noqa: ANN001
    src, cmd = ten_minutes
    out = tmp_path / "window.mcap"
    rep = replay_log(
        src,
        rate=5.0,
        start_s=100.0,
        end_s=110.0,
        loop=3,
        out=out,
        tracker="none",
        predict=False,
        time_source=VirtualClock(),
        install_signals=False,
    )
    assert rep["exit_code"] == 0 and rep["window_samples"] == [10_000, 10_999]
    new, _ = load_run(out, want_measured=False)
    assert len(new.command) == 3000  # no slew limit recorded: no ramp-in samples
    for i in range(3):
        np.testing.assert_allclose(
            new.command.values[1000 * i : 1000 * (i + 1)], cmd[10_000:11_000], atol=1e-9
        )


@pytest.mark.parametrize("rate", [0.0, 0.05, 11.0, float("nan")])
def test_rate_out_of_range_is_input_error(ten_minutes, rate: float) -> None:  # noqa: ANN001
    with pytest.raises(InputError) as e:
        replay_log(ten_minutes[0], rate=rate, dry_run=True)
    assert e.value.field == "--rate"


def test_dry_run_touches_nothing(ten_minutes, tmp_path: Path) -> None:  # noqa: ANN001
    rep = replay_log(ten_minutes[0], rate=10.0, dry_run=True, out=tmp_path / "x.mcap")
    assert rep["dry_run"] and rep["n_samples"] == 60_000
    assert rep["duration_s"] == pytest.approx(60.0)
    assert not (tmp_path / "x.mcap").exists()
