"""The loop's clock: the spin margin that adapts to measured wake-ups, the thread tuning (timer
slack, scheduler slice) undone after the run, and the scheduling a run reports (SCHED_FIFO
taken by itself at >= 500 Hz when permitted, else a note)."""

from __future__ import annotations

import ctypes
import os
import sys
import threading

import pytest
from _run_helpers import make_schedule

from armctl.hal.registry import create_backend
from armctl.log.reader import open_log
from armctl.log.writer import LogWriter
from armctl.model import load_arm
from armctl.runner.clock import MonotonicClock, VirtualClock
from armctl.runner.engine import run_schedule

A = [20.0, 0, 0, 0, 0, 0]
linux = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="Linux prctl")


def test_the_spin_follows_small_overshoots_down_and_large_ones_up_to_its_cap():
    clock = MonotonicClock(300_000)
    clock.set_period(1_000_000)  # 1 kHz: at most half a period, and max_spin_ns
    for _ in range(20_000):  # an idle machine: wake-ups 20 us late
        clock._learn(20_000)
    assert clock.min_spin_ns <= clock.spin_ns <= 80_000, clock.spin_ns
    for _ in range(2_000):  # a loaded one: 5 ms late every time
        clock._learn(5_000_000)
    assert clock.spin_ns == clock.max_spin_ns == 250_000  # never more than the cap
    assert clock.max_spin_seen_ns == 250_000 and clock.wakes == 22_000
    slow = MonotonicClock(300_000)
    slow.set_period(200_000)  # 5 kHz: half a period is the cap
    assert slow.spin_ns == 100_000 and slow.max_spin_for(200_000) == 100_000
    fixed = MonotonicClock(300_000, adaptive=False)
    fixed.set_period(1_000_000)
    fixed.sleep_until(fixed.now_ns() + 2_000_000)
    assert fixed.spin_ns == fixed.max_spin_for(1_000_000) == 300_000 and fixed.wakes == 0


def test_sleep_until_reaches_the_deadline_and_learns_each_sleep():
    clock = MonotonicClock()
    now = clock.now_ns()
    for k in range(1, 21):
        deadline = now + k * 2_000_000
        clock.sleep_until(deadline)
        assert clock.now_ns() >= deadline
    assert 1 <= clock.wakes <= 20  # one per sleep (a deadline already near is not slept to)
    assert clock.min_spin_ns <= clock.spin_ns <= clock.max_spin_ns


def _slack_ns() -> int:
    return int(ctypes.CDLL(None).prctl(30, 0, 0, 0, 0))  # PR_GET_TIMERSLACK


@linux
def test_thread_tuning_sets_a_1_ns_timer_slack_and_restores_it():
    seen: dict[str, object] = {}

    def body() -> None:
        before = _slack_ns()
        tuning = MonotonicClock().tune_thread()
        seen["during"] = _slack_ns()
        seen["applied"] = list(tuning.applied)
        tuning.restore()
        seen["after"], seen["before"] = _slack_ns(), before

    t = threading.Thread(target=body)  # its own thread: the test process keeps its slack
    t.start()
    t.join()
    assert seen["during"] == 1 and "timer slack 1 ns" in seen["applied"]
    assert seen["after"] == seen["before"] > 1


def _run(tmp_path, rate_hz, **kw):
    path = tmp_path / f"run-{rate_hz:g}.mcap"
    sch = make_schedule([("up", A, 60)], rate_hz=rate_hz)
    res = run_schedule(sch, create_backend("fake"), arm=load_arm(None), log=LogWriter(path),
                       run_dir=tmp_path, predict=False, **kw)
    assert res.exit_code == 0, res.reason
    return res, path


def test_a_1_khz_run_takes_sched_fifo_when_permitted_else_says_why(tmp_path):
    before = os.sched_getscheduler(0)
    res, path = _run(tmp_path, 1000.0)
    sched = res.extra["scheduling"]
    assert sched["why"] == "automatic at >= 500 Hz"
    notes = res.extra.get("notes", [])
    if sched["policy"] == "SCHED_FIFO":
        assert "the loop runs at SCHED_FIFO (automatic at >= 500 Hz)" in notes
    else:  # not permitted (CI): a note, and the run went on at normal priority
        assert sched["policy"] == "normal" and sched["refused"], sched
        assert any(n.endswith("the loop runs at normal priority") for n in notes), notes
    assert os.sched_getscheduler(0) == before  # restored
    status = open_log(path).metadata()["run_status"]
    assert status["scheduling"].startswith(f"policy {sched['policy']}, why automatic")


def test_no_automatic_realtime_when_turned_off_slow_or_virtual(tmp_path):
    res, _ = _run(tmp_path, 1000.0, auto_realtime_hz=None)
    assert res.extra["scheduling"]["policy"] == "normal"
    assert res.extra["scheduling"]["why"] == "default"
    assert not any("SCHED_FIFO" in n for n in res.extra.get("notes", []))
    res, _ = _run(tmp_path, 100.0)  # below 500 Hz: normal priority, the tuning only
    assert res.extra["scheduling"]["policy"] == "normal"
    if sys.platform.startswith("linux"):
        assert "timer slack 1 ns" in res.extra["scheduling"]["tuning"]
    res, _ = _run(tmp_path, 2000.0, time_source=VirtualClock())  # no real time to keep
    assert res.extra["scheduling"] == {"policy": "normal", "why": "default"}


def test_a_refused_automatic_sched_fifo_is_one_note_and_the_run_goes_on(tmp_path, monkeypatch):
    def refuse(*_args):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", refuse)  # as for a user without CAP_SYS_NICE
    res, path = _run(tmp_path, 1000.0)
    sched = res.extra["scheduling"]
    assert sched["policy"] == "normal" and "not permitted" in sched["refused"], sched
    assert res.extra["notes"] == [
        "realtime priority refused by the OS (Operation not permitted): the loop runs at "
        "normal priority"
    ]
    assert "refused" in open_log(path).metadata()["run_status"]["scheduling"]
