"""A vented chamber reads 0 kPa on the fake rig, and only real clips are counted."""

from __future__ import annotations

import json

import numpy as np
from _run_helpers import PROTOCOLS, armctl

from armctl.hal.rig import load_rig
from armctl.log import topics as lt
from armctl.model import load_arm
from armctl.predict import Predictor
from armctl.sim.regulators import RegulatorBank


def test_a_vented_monitor_never_reads_below_zero() -> None:
    bank = RegulatorBank(load_rig(None), seed=3, noise_kpa=1.0)
    bank.command(np.full(6, 40.0))
    bank.advance(2.0)
    bank.vent()
    bank.advance(3.0)
    reads = np.array([bank.measured_kpa() for _ in range(2000)])
    assert reads.min() == 0.0  # noise around 0 kPa is clipped at the monitor
    assert (reads > 0.0).mean() > 0.2  # the noise is still there above 0
    # the ADC codes themselves go below the 0 kPa code: the clip is what keeps the reading at 0
    codes = np.array([bank.monitor_adc() for _ in range(2000)])
    zero_code = 1.0 * (4095 / 5.5)  # the monitor's 1 V at 0 kPa, default rig's 12-bit ADC
    assert (codes < zero_code).mean() > 0.2
    kpa = bank.adc_to_kpa(codes)
    assert kpa.min() == 0.0 and (kpa[codes > zero_code] > 0).all()


def test_readings_just_below_zero_are_not_clips_but_real_ones_are() -> None:
    arm = load_arm(None)
    _, hi = arm.pressure_range_kpa()
    pred = Predictor(arm)
    p = np.zeros((4, 6))
    p[0, 0] = -0.76  # a vented chamber's noise on a real board
    p[1, 1] = -1.9
    p[2, 2] = -6.0  # not noise: a clip
    p[3, 3] = float(hi[3]) + 3.0  # above the calibrated range
    km = pred.kinematics(p)
    assert km.noted.tolist() == [False, False, True, True]
    s = np.arange(4)
    items, _ = pred.encode(s, s, 10**18 + s, np.zeros((4, 6)), p, np.zeros(4, dtype=bool))
    assert pred.clipped == 2
    st = pred.state_layout.unpack(b"".join(d for t, d, _, _ in items if t == lt.TOPIC_STATE))
    measured = st[st["source"] == lt.SOURCE["measured"]]
    clipped = (measured["flags"] & lt.STATE_FLAGS["clipped"]) != 0
    assert clipped.tolist() == [False, False, True, True]
    said = [json.loads(d)["message"] for t, d, _, _ in items if t == "/prediction/event"]
    assert len(said) == 2 and "s1c3 -6.00 kPa" in said[0] and "s2c1" in said[1]


def test_a_demo_run_reports_no_clipped_predictions(tmp_path) -> None:
    out = tmp_path / "demo.mcap"
    r = armctl("run", str(PROTOCOLS / "demo.yaml"), "--out", str(out), "-q", "--json")
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout)
    # a sample the loop missed on a loaded machine is counted in "missed", not "samples"
    assert rep["samples"] + rep["missed"] > 800 and rep["samples"] > 400
    assert rep["vented"] is True
    assert rep["predictions_clipped"] == 0
