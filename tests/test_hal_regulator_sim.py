"""The simulated regulators: response, quantisation, dead band, hysteresis, faults."""

from __future__ import annotations

import math

import numpy as np
import pytest

from armctl.hal.rig import load_rig
from armctl.sim.regulators import FaultMonitor, RegulatorBank


def _bank(**kw) -> RegulatorBank:
    kw.setdefault("noise_kpa", 0.0)
    return RegulatorBank(load_rig(), **kw)


def test_first_order_step_response_follows_tau():
    b = _bank(tau_s=0.2, dead_band_fs=0.0, hysteresis_fs=0.0)
    b.command(np.full(6, 100.0))
    b.advance(0.2)
    sp = b.setpoint_kpa[0]
    assert b.out_kpa[0] == pytest.approx(sp * (1 - math.exp(-1)), rel=1e-9)
    b.advance(3.0)
    assert b.out_kpa[0] == pytest.approx(sp, abs=1e-4)


def test_dac_quantisation_step_is_full_scale_over_codes():
    b = _bank()
    codes = b.command(np.array([0.0, 0.06, 0.07, 100.0, 240.0, 500.0]))
    step = 500.0 / 4095
    assert list(codes) == [0, 0, 1, round(100 / step), round(240 / step), 4095]
    assert b.setpoint_kpa[3] == pytest.approx(codes[3] * step)
    assert abs(b.setpoint_kpa[3] - 100.0) <= step / 2


def test_below_minimum_set_pressure_vents_to_zero():
    b = _bank(hysteresis_fs=0.0, dead_band_fs=0.0)
    b.command(np.full(6, 50.0))
    b.advance(3.0)
    b.command(np.full(6, 0.8))  # below the ITV0030's 1 kPa minimum
    b.advance(3.0)
    assert np.all(b.out_kpa < 1e-3)


def test_dead_band_ignores_small_changes():
    b = _bank(hysteresis_fs=0.0, dead_band_fs=0.002)  # 1 kPa on 500 kPa
    b.command(np.full(6, 50.0))
    b.advance(5.0)
    before = b.out_kpa.copy()
    b.command(np.full(6, 50.5))
    b.advance(5.0)
    np.testing.assert_allclose(b.out_kpa, before, atol=1e-6)
    b.command(np.full(6, 52.0))
    b.advance(5.0)
    assert np.all(b.out_kpa > before + 1.5)


def test_hysteresis_depends_on_approach_direction():
    b = _bank(hysteresis_fs=0.01, dead_band_fs=0.0)  # 5 kPa band
    b.command(np.full(6, 60.0))
    b.advance(5.0)
    from_below = b.out_kpa[0]
    b.command(np.full(6, 90.0))
    b.advance(5.0)
    b.command(np.full(6, 60.0))
    b.advance(5.0)
    from_above = b.out_kpa[0]
    assert from_above - from_below == pytest.approx(5.0, abs=0.2)


def test_monitor_adc_quantisation_and_noise_are_seeded():
    a, b = _bank(noise_kpa=1.0, seed=7), _bank(noise_kpa=1.0, seed=7)
    for bank in (a, b):
        bank.command(np.full(6, 80.0))
        bank.advance(3.0)
    ma, mb = a.measured_kpa(), b.measured_kpa()
    np.testing.assert_array_equal(ma, mb)
    lsb = 5.5 / 4095 / 4.0 * 500.0
    codes = (ma / 500.0 * 4.0 + 1.0) / 5.5 * 4095
    np.testing.assert_allclose(codes, np.rint(codes), atol=1e-6)
    assert np.std(ma - a.out_kpa) > lsb / 4  # noise is there
    c = _bank(noise_kpa=1.0, seed=8)
    c.command(np.full(6, 80.0))
    c.advance(3.0)
    assert not np.array_equal(c.measured_kpa(), ma)


def test_stuck_channel_freezes_and_is_flagged():
    b = _bank()
    mon = FaultMonitor(b)
    b.command(np.full(6, 60.0))
    b.advance(2.0)
    b.stick(2)
    b.command(np.zeros(6))
    for _ in range(150):
        b.advance(0.01)
        mon.update(b.measured_kpa())
    assert b.out_kpa[2] > 55.0 and b.out_kpa[0] < 1e-2
    assert mon.names() == ("ch3:stuck",)


def test_no_supply_output_stays_near_zero_and_is_flagged():
    b = _bank()
    mon = FaultMonitor(b)
    b.set_supply(False, channel=4)
    b.command(np.full(6, 70.0))
    for _ in range(150):
        b.advance(0.01)
        mon.update(b.measured_kpa())
    assert b.out_kpa[4] < 1e-6 and b.out_kpa[0] > 65.0
    assert mon.names() == ("ch5:no_supply",)


def test_overpressure_injection_at_time():
    b = _bank()
    mon = FaultMonitor(b)
    b.inject_overpressure(1, at_s=0.5)
    b.command(np.full(6, 20.0))
    b.advance(0.49)
    mon.update(b.measured_kpa())
    assert b.out_kpa[1] < 25.0 and mon.names() == ()
    b.advance(0.02)
    mon.update(b.measured_kpa())
    assert b.measured_kpa()[1] == pytest.approx(525.0, abs=0.5)
    assert mon.names() == ("ch2:overpressure",)
    b.vent()
    b.advance(1.0)
    assert b.out_kpa[1] == 525.0  # a failed-open regulator ignores the vent command


def test_advance_without_dt_uses_the_clock():
    t = [100.0]
    b = RegulatorBank(load_rig(), noise_kpa=0.0, clock=lambda: t[0], time_scale=2.0)
    b.start_clock()
    t[0] += 0.25
    assert b.advance() == pytest.approx(0.5)


def test_lagging_ramps_are_not_faults():
    # a long ramp at 80 kPa/s with tau 0.15 s lags 12 kPa (> the 10 kPa tolerance) for 2 s
    b = _bank()
    mon = FaultMonitor(b)
    for kpa in (*np.linspace(0, 160, 200), *np.linspace(160, 0, 200)):
        b.command(np.full(6, kpa))
        b.advance(0.01)
        mon.update(b.measured_kpa())
        assert mon.names() == (), kpa
