"""The device -> host clock mapping (online linear least squares)."""

from __future__ import annotations

import numpy as np

from armctl.cameras.clock import ClockFit


def _device(host_ns, offset_ticks, tick_hz, drift_ppm):
    return np.round(offset_ticks + host_ns * tick_hz / 1e9 * (1 + drift_ppm * 1e-6)).astype(
        np.int64
    )


def test_latch_fit_recovers_drift_and_offset():
    rng = np.random.default_rng(1)
    tick_hz, drift = 125e6, 80.0  # a GigE camera's 125 MHz clock running 80 ppm fast
    host = np.int64(5_000_000_000_000) + np.arange(0, 60_000_000_000, 250_000_000, dtype=np.int64)
    dev = _device(host - host[0], 10**12, tick_hz, drift)
    fit = ClockFit(tick_hz, source="latch")
    for d, h in zip(dev, host + rng.normal(0, 20_000, host.size).astype(np.int64), strict=True):
        fit.update(int(d), int(h))
    assert abs(fit.drift_ppm - drift) < 1.0
    # an exposure half way between two latches maps back to the host within 10 us
    h_true = int(host[100] + 123_456_789)
    d = int(_device(np.array([h_true - host[0]]), 10**12, tick_hz, drift)[0])
    assert abs(fit.to_host_ns(d) - h_true) < 10_000
    assert 5_000 < fit.residual_rms_ns < 50_000


def test_nominal_rate_until_span_is_long_enough():
    fit = ClockFit(1e9)
    fit.update(1000, 7_000)
    fit.update(1010, 7_030)  # 10 ns apart: too short to estimate a rate
    assert fit.slope_ns_per_tick == 1.0
    assert fit.to_host_ns(2000) - fit.to_host_ns(1000) == 1000


def test_frame_fit_shifts_to_lower_envelope():
    rng = np.random.default_rng(2)
    host_exp = np.arange(0, 10_000_000_000, 33_000_000, dtype=np.int64)
    dev = host_exp + 42  # device ticks in ns, offset 42
    delay = 2_000_000 + rng.exponential(1_000_000, host_exp.size).astype(np.int64)
    fit = ClockFit(1e9, source="frame")
    for d, h in zip(dev, host_exp + delay, strict=True):
        fit.update(int(d), int(h))
    mapped = np.array([fit.to_host_ns(int(d)) for d in dev])
    err = mapped - host_exp
    # never earlier than the fastest transport delay seen, and close to it
    assert err.min() >= delay.min() - 200_000
    assert np.median(err) < np.median(delay)
