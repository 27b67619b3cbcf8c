"""Settle-holds mean the same at every sample rate (issue 24 §2c).

The rule (docs/protocols.md, `hold`): the error (measured minus command) goes through a
first-order low-pass filter whose time constant is fixed in seconds (SETTLE_FILTER_S times the
time scale); the hold has settled once every chamber's filtered error has been within
`tol_kpa` for `settle_s` in a row. Unit tests drive the cursor with synthetic noisy signals;
the end-to-end test runs one protocol on the fake rig at 100 Hz and at 1 kHz.
"""

from __future__ import annotations

import dataclasses
import textwrap

import numpy as np
import pytest
from _run_helpers import make_schedule, read_log

from armctl.hal.registry import create_backend
from armctl.log.writer import LogWriter
from armctl.model import load_arm
from armctl.protocol.compiler import compile_protocol
from armctl.protocol.loader import load_protocol
from armctl.protocol.schedule import SETTLE_FILTER_S, Schedule
from armctl.runner.clock import VirtualClock
from armctl.runner.cursor import ScheduleCursor
from armctl.runner.engine import run_schedule

LEVEL = 50.0
SETTLE_S, TIMEOUT_S = 0.5, 5.0


def _hold(rate: float, tol: float, filtered: bool = True) -> Schedule:
    """One sample up to LEVEL on every channel, then a settle-hold (settle_s 0.5, timeout 5 s)
    at ``rate``, then vent: what the compiler builds at time scale 1."""
    settle = {
        "settle_tol_kpa": tol,
        "settle_min_samples": round(SETTLE_S * rate),
        "settle_filter_samples": SETTLE_FILTER_S * rate if filtered else 0.0,
    }
    return make_schedule(
        [("up", [LEVEL] * 6, 1), ("hold", [LEVEL] * 6, round(TIMEOUT_S * rate)), ("z", [0] * 6, 1)],
        rate_hz=rate,
        settle={"hold": settle},
    )


def _settle_time(sched: Schedule, signal, seed: int) -> float | None:
    """Walk the hold with measured = signal(t_s, rng); seconds to settle, None on a timeout."""
    rng = np.random.default_rng(seed)
    cur = ScheduleCursor(sched)
    cur.advance(np.full(6, LEVEL), cur.command())  # the "up" sample
    rate = sched.rate_hz
    k = 0
    while cur.seg_i == 1:
        cmd = cur.command()
        event = cur.advance(signal(k / rate, rng), cmd)
        k += 1
        if event is not None:
            return k / rate if event[0] == "settled" else None
    raise AssertionError("the hold ended without an event")


def _noisy(offset: float, sigma: float = 0.2, tau_s: float = 0.0, start: float = 10.0):
    """Measured pressure: LEVEL + offset (+ an initial error decaying with tau_s) + white
    noise of ``sigma`` per sample, on every channel."""

    def signal(t: float, rng: np.random.Generator) -> np.ndarray:
        transient = start * np.exp(-t / tau_s) if tau_s > 0 else 0.0
        return LEVEL + offset + transient + rng.normal(0.0, sigma, 6)

    return signal


SEEDS = range(12)


def test_the_old_per_sample_rule_breaks_at_1_khz_on_noise_alone() -> None:
    # the premise: 0.5 kPa off (within 1 kPa), 0.2 kPa noise; a 50-sample streak at 100 Hz
    # comes easily, a 500-sample one at 1 kHz almost never within the 5 s timeout
    sig = _noisy(0.5)
    at100 = [_settle_time(_hold(100, 1.0, filtered=False), sig, s) for s in SEEDS]
    at1k = [_settle_time(_hold(1000, 1.0, filtered=False), sig, s) for s in SEEDS]
    assert all(t is not None for t in at100), at100
    assert sum(t is None for t in at1k) >= len(SEEDS) - 2, at1k


def test_filtered_rule_settles_the_same_at_100_hz_and_1_khz() -> None:
    sig = _noisy(0.5)
    for rate in (100, 1000):
        times = [_settle_time(_hold(rate, 1.0), sig, s) for s in SEEDS]
        assert all(t is not None for t in times), (rate, times)
        # already within tol from the first sample: every hold settles after exactly settle_s
        assert times == pytest.approx([SETTLE_S] * len(times), rel=1e-9), (rate, times)


def test_a_decaying_error_settles_at_the_same_time_in_seconds_at_both_rates() -> None:
    # 10 kPa decaying with tau 0.15 s (the regulator's): within 1 kPa after ~0.35 s (+ the
    # filter's lag), then 0.5 s in a row
    sig = _noisy(0.3, tau_s=0.15)
    t100 = [_settle_time(_hold(100, 1.0), sig, s) for s in SEEDS]
    t1k = [_settle_time(_hold(1000, 1.0), sig, s) for s in SEEDS]
    assert None not in t100 and None not in t1k, (t100, t1k)
    assert 0.85 < np.mean(t1k) < 1.05, t1k
    assert np.mean(t100) == pytest.approx(np.mean(t1k), abs=0.03), (t100, t1k)


@pytest.mark.parametrize("rate", [100, 1000])
def test_a_real_error_beyond_tol_never_settles(rate: int) -> None:
    # the filter averages noise, not a real offset: 1.3 kPa off with tol 1 times out
    sig = _noisy(1.3)
    assert all(_settle_time(_hold(rate, 1.0), sig, s) is None for s in range(4))


def test_one_channel_out_of_tolerance_holds_the_settle() -> None:
    def signal(t: float, rng: np.random.Generator) -> np.ndarray:
        m = LEVEL + rng.normal(0.0, 0.2, 6)
        m[4] += 3.0 if t < 1.0 else 0.0  # channel 5 off by 3 kPa for the first second
        return m

    t = _settle_time(_hold(1000, 1.0), signal, 0)
    assert t is not None and 1.0 + SETTLE_S < t < 1.0 + SETTLE_S + 0.2, t


def test_unconfirmed_and_skipped_samples_keep_the_filter_and_the_streak() -> None:
    sched = _hold(1000, 1.0)
    cur = ScheduleCursor(sched)
    cur.advance(np.full(6, LEVEL), cur.command())
    for _ in range(10):
        cur.advance(np.full(6, LEVEL + 0.2), cur.command())
    assert cur.settle_count == 10
    before = cur.settle_err.copy()
    cur.advance(np.full(6, np.nan), cur.command(), confirmed=False)
    assert cur.settle_count == 10
    np.testing.assert_allclose(cur.settle_err, before, rtol=1e-12)
    cur.skip(12, 3)  # three missed samples inside the hold
    assert cur.seg_i == 1 and cur.settle_count == 10
    np.testing.assert_allclose(cur.settle_err, before, rtol=1e-12)
    # a channel without a monitor (NaN) breaks the streak and never settles
    cur.advance(np.r_[np.full(5, LEVEL), np.nan], cur.command())
    assert cur.settle_count == 0
    # a skip past the hold's end starts the next segment without its state
    cur.skip(20, sched.segments[1].n_samples - cur.j)
    assert cur.seg_i == 2 and cur.settle_count == 0 and cur.settle_err is None


def test_missed_samples_do_not_stop_a_hold_from_settling() -> None:
    # every third sample missed (a loaded host at 1 kHz): the hold still settles
    sched = _hold(1000, 1.0)
    rng = np.random.default_rng(0)
    cur = ScheduleCursor(sched)
    cur.advance(np.full(6, LEVEL), cur.command())
    k, event = 1, None
    while cur.seg_i == 1 and event is None:
        if k % 3 == 0:
            cur.skip(k, 1)
        else:
            event = cur.advance(LEVEL + 0.5 + rng.normal(0.0, 0.2, 6), cur.command())
        k += 1
    assert event is not None and event[0] == "settled", event
    assert k < 1 + 1.5 * SETTLE_S * 1000 + 5  # 500 measured samples in a row, 250 missed


def test_the_compiler_fixes_the_filter_in_seconds(tmp_path) -> None:
    p = tmp_path / "p.yaml"
    p.write_text(
        textwrap.dedent(
            """
            name: t
            rate_hz: 100
            limits: {max_slew_kpa_s: 200}
            steps:
              - kind: ramp
                target_kpa: {s1c1: 20}
                duration_s: 0.5
              - kind: hold
                settle: {tol_kpa: 1.5, settle_s: 0.25, timeout_s: 3}
            """
        )
    )
    arm = load_arm(None)
    for rate, ts in ((100, 1.0), (1000, 1.0), (1000, 0.1), (200, 0.5)):
        seg = compile_protocol(load_protocol(p), arm, rate_hz=rate, time_scale=ts).schedule
        hold = seg.segments[1]
        assert hold.settle_filter_samples == pytest.approx(SETTLE_FILTER_S * rate * ts, rel=1e-12)
        assert hold.settle_min_samples == round(0.25 * rate * ts)
        assert seg.segments[0].settle_filter_samples == 0.0


# -- end to end: one protocol on the fake rig at 100 Hz and 1 kHz -------------------------
# s-motion's pattern (rise 2 s, settle 0.5 s within tol, capture, hold, vent, rest) at 40-80 kPa,
# two repetitions. tol 2.5 kPa: above the fake regulators' static error (hysteresis 0.25 % F.S.
# plus at most the 0.2 % F.S. dead band: 2.25 kPa at 500 kPa F.S.), so every hold can settle
# at both rates; the per-sample rule still timed out on noise at 1 kHz.
PROTOCOL = """
name: settle-rates
rate_hz: 100
limits: {max_pressure_kpa: 100, max_slew_kpa_s: 50}
steps:
  - kind: vent
  - kind: sweep
    name: s
    chambers:
      - [s1c1, s2c2, s2c3]
    levels_kpa: [40, 50, 60, 70, 80]
    repetitions: 2
    order: [level, repetition, group]
    rise_s: 2.0
    settle: {tol_kpa: 2.5, settle_s: 0.5, timeout_s: 5.0}
    hold_s: 1.0
    vent_s: 2.0
    rest_s: 1.0
"""
TIME_SCALE = 0.1


def _run_fake(tmp_path, schedule: Schedule, name: str):
    """The schedule on the fake rig (sped up by 1/TIME_SCALE) with a virtual clock that
    drives both the loop and the simulated regulators: deterministic, no wall time."""
    clock = VirtualClock(start_ns=10**12)
    back = create_backend("fake", options={"time_scale": str(1 / TIME_SCALE)})
    back.bank.clock = lambda: clock.now_ns() * 1e-9
    path = tmp_path / f"{name}.mcap"
    res = run_schedule(
        schedule,
        back,
        arm=load_arm(None),
        log=LogWriter(path),
        run_dir=tmp_path,
        time_source=clock,
        predict=False,
        install_signals=False,
    )
    return res, path


def _compiled(tmp_path, rate: int) -> Schedule:
    p = tmp_path / "settle-rates.yaml"
    p.write_text(PROTOCOL)
    return compile_protocol(
        load_protocol(p), load_arm(None), rate_hz=rate, time_scale=TIME_SCALE
    ).schedule


@pytest.mark.parametrize("rate", [100, 1000])
def test_the_same_protocol_settles_every_hold_at_100_hz_and_1_khz(tmp_path, rate) -> None:
    sched = _compiled(tmp_path, rate)
    holds = sum(s.settle_tol_kpa is not None for s in sched.segments)
    assert holds == 10
    res, path = _run_fake(tmp_path, sched, f"r{rate}")
    assert res.exit_code == 0, res.reason
    assert res.settle_timeouts == 0
    _, topics = read_log(path)
    events = [o["event"] for _, o in topics["/run/event"]]
    assert events.count("settled") == holds and "settle_timeout" not in events


def test_the_same_protocol_at_1_khz_timed_out_under_the_per_sample_rule(tmp_path) -> None:
    # the reproduction: the schedule as compiled before (no filter) at 1 kHz
    sched = _compiled(tmp_path, 1000)
    old = dataclasses.replace(
        sched,
        segments=tuple(dataclasses.replace(s, settle_filter_samples=0.0) for s in sched.segments),
    )
    res, _ = _run_fake(tmp_path, old, "old")
    assert res.exit_code == 0, res.reason
    assert res.settle_timeouts >= 1
