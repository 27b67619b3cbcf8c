"""The serial exchange's time budget (itv0030 in a run loop), byte for byte: a missing reply is
an unconfirmed sample, the next sample sends the latest setpoint, and only link_timeout_ms of
silence is a BackendError. (End-to-end over a pty: tests/test_serial_run.py.)"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from _hardware_helpers import ExpectedSerial
from test_serial_driver_exact import CMD, _sp, f, handshake, make, readings

from armctl.errors import BackendError, InputError
from armctl.hal.itv0030 import BUDGET_FRACTION, Itv0030Backend
from armctl.hal.rig import load_rig
from armctl.wire import protocol as P

PERIOD = 0.01  # 100 Hz
CMD2 = np.array([45.0, 0.0, 0.0, 80.0, 0.0, 12.3])


def opened(pairs, **opts) -> tuple[Itv0030Backend, ExpectedSerial]:
    b, ser = make(pairs, **opts)
    b.open()
    b.set_sample_period(PERIOD)
    return b, ser


def test_a_missing_reply_is_an_unconfirmed_sample_and_the_next_sends_the_latest():
    pairs = [
        *handshake(),
        (f(4, P.SET_READ, _sp(CMD)), None),  # one attempt: no second fits the budget
        (f(5, P.SET_READ, _sp(CMD2)), readings(5)),  # the next sample: the new setpoint
    ]
    b, ser = opened(pairs)
    t0 = time.monotonic()
    r = b.exchange(CMD)
    took = time.monotonic() - t0
    assert r.confirmed is False and all(math.isnan(v) for v in r.measured_kpa)
    assert took <= 2 * PERIOD  # the budget is 0.7 of a period (figures: benchmarks/)
    assert took >= BUDGET_FRACTION * PERIOD * 0.5  # it did wait for the reply
    r2 = b.exchange(CMD2)
    assert r2.confirmed is True and r2.measured_kpa[0] == pytest.approx(39.8)
    assert b.stats["unconfirmed"] == 1 and b.stats["exchanges"] == 1
    ser.assert_all_used()


def test_silence_for_link_timeout_is_a_backend_error():
    pairs = [*handshake()] + [(f(s, P.SET_READ, _sp(CMD)), None) for s in range(4, 30)]
    b, ser = opened(pairs, link_timeout_ms=30)
    t0 = time.monotonic()
    n = 0
    with pytest.raises(BackendError, match=r"link to the board .* is down: no valid reply for"):
        while True:
            assert not b.exchange(CMD).confirmed
            n += 1
    assert time.monotonic() - t0 >= 0.030
    assert 1 <= n <= 8  # 30 ms of 7 ms budgets (fewer when the machine stalls us)
    assert b.vent is not None and b._dead is None  # the safe state may still try to vent


def test_a_late_valid_reply_keeps_the_link_alive():
    # every reply arrives one sample late: each sample is unconfirmed, but the board is alive
    pairs = [*handshake(), (f(4, P.SET_READ, _sp(CMD)), None)]
    pairs += [(f(s, P.SET_READ, _sp(CMD)), readings(s - 1)) for s in range(5, 25)]
    b, _ = opened(pairs, link_timeout_ms=20)
    for _ in range(21):  # 21 x 7 ms >> 20 ms, yet no BackendError
        r = b.exchange(CMD)
        assert not r.confirmed
        time.sleep(0.003)
    assert b.stats["stale"] == 20


def test_link_timeout_must_be_below_the_watchdog_and_the_link_fast_enough():
    b, _ = make(handshake(), link_timeout_ms=600)
    b.open()
    with pytest.raises(InputError, match="must be below the board watchdog"):
        b.set_sample_period(PERIOD)
    b, _ = make(handshake())
    b.open()
    with pytest.raises(InputError, match="lower --rate or raise the baud rate"):
        b.set_sample_period(0.001)  # 1 kHz cannot fit a 3.7 ms exchange at 115200 baud
    b, _ = make(handshake())
    b.open()
    b.set_sample_period(PERIOD)
    d = b.describe()
    assert d["link_timeout_ms"] == 350.0  # default: 0.7 of the board's 500 ms watchdog
    assert d["exchange_budget_ms"] < PERIOD * 1000


def test_rig_file_sets_the_link_timeout(tmp_path):
    rig = tmp_path / "rig.yaml"
    rig.write_text("channels: [{}, {}, {}, {}, {}, {}]\nboard: {link_timeout_ms: 80}\n")
    b, _ = make(handshake(), rig=load_rig(rig))
    b.open()
    b.set_sample_period(PERIOD)
    assert b.link_timeout_s == pytest.approx(0.080)
