"""The registry and the fake backend, as the runner uses them."""

from __future__ import annotations

import time

import numpy as np
import pytest

from armctl.errors import BackendError, CommandRejected, InputError
from armctl.hal.base import PressureBackend, Reading
from armctl.hal.registry import (
    available_backends,
    create_backend,
    options_help,
    parse_backend_opts,
)
from armctl.hal.rig import load_rig


def _run(backend, cmd, seconds: float) -> Reading:
    end = time.monotonic() + seconds
    r = backend.exchange(cmd)
    while time.monotonic() < end:
        time.sleep(0.002)
        r = backend.exchange(cmd)
    return r


def test_registry_lists_and_creates_backends():
    assert {"fake", "itv0030"} <= set(available_backends())
    b = create_backend("fake")
    assert isinstance(b, PressureBackend)
    assert b.name == "fake" and b.n_channels == 6
    assert "fault_overpressure" in options_help("fake")


@pytest.mark.parametrize(
    ("kwargs", "needle"),
    [
        ({"name": "nope"}, "unknown backend 'nope' (available: fake, itv0030"),
        ({"options": {"bogus": "1"}}, "unknown option 'bogus' for backend fake"),
        ({"options": {"seed": "abc"}}, "seed='abc': expected an integer"),
        ({"options": {"noise_kpa": "-1"}}, "noise_kpa='-1': must be >= 0"),
        ({"options": {"tau_s": "0"}}, "tau_s='0': must be > 0"),
        ({"options": {"fault_overpressure": "2"}}, "expected CH@T"),
        ({"options": {"fault_overpressure": "7@1"}}, "channel '7' is not 1..6"),
        ({"options": {"fault_stuck": "s3c1"}}, "channel 's3c1' is not 1..6"),
        ({"options": {"vent_fails": "maybe"}}, "expected true/false"),
        ({"port": "/dev/ttyUSB0"}, "takes no --port"),
        ({"name": "itv0030"}, "--port"),
        ({"rig": load_rig(None, n_channels=3)}, "3 channels but the arm has 6"),
    ],
)
def test_bad_backend_choices_are_input_errors(kwargs, needle):
    with pytest.raises(InputError) as ei:
        create_backend(**kwargs)
    assert needle in str(ei.value)


def test_parse_backend_opts():
    assert parse_backend_opts(["seed=3", " noise_kpa = 0.5", "fault_stuck=1@2"]) == {
        "seed": "3",
        "noise_kpa": "0.5",
        "fault_stuck": "1@2",
    }
    with pytest.raises(InputError, match="not KEY=VALUE"):
        parse_backend_opts(["seed"])


def test_fake_tracks_commands_and_readings_have_the_contract_shape():
    b = create_backend("fake", options={"time_scale": "10", "noise_kpa": "0.1"})
    b.open()
    cmd = np.array([40.0, 0.0, 0.0, 80.0, 0.0, 60.0])
    r = _run(b, cmd, 0.4)  # 4 simulated seconds
    assert r.measured_kpa.shape == (6,) and r.retries == 0
    np.testing.assert_allclose(r.measured_kpa, cmd, atol=3.5)
    assert r.faults == ()
    assert abs(r.t_ns - time.monotonic_ns()) < 1e9
    assert b.vent() is True
    r = _run(b, np.zeros(6), 0.3)
    assert np.all(np.abs(r.measured_kpa) < 1.0)
    b.close()
    assert b.vent() is False  # closed: nothing confirmed, no exception


def test_fake_same_seed_same_noise():
    def run(seed):
        b = create_backend("fake", options={"seed": str(seed), "noise_kpa": "2"})
        b.open()
        return b.exchange(np.zeros(6)).measured_kpa

    np.testing.assert_array_equal(run(5), run(5))
    assert not np.array_equal(run(5), run(6))


def test_fake_rejects_out_of_range_commands_never_clamps():
    b = create_backend("fake")
    b.open()
    for bad in (np.array([0, 0, 501.0, 0, 0, 0]), np.array([-1.0, 0, 0, 0, 0, 0])):
        with pytest.raises(CommandRejected, match="rejected, never clamped"):
            b.exchange(bad)
    with pytest.raises(CommandRejected):
        b.exchange(np.array([np.nan, 0, 0, 0, 0, 0]))
    with pytest.raises(BackendError, match="expected 6 commands"):
        b.exchange(np.zeros(5))
    assert b.bank.setpoint_kpa.max() == 0.0


def test_fake_overpressure_injection_crosses_the_limit_at_time():
    b = create_backend("fake", options={"fault_overpressure": "s1c2@0.5:150", "time_scale": "5"})
    b.open()
    cmd = np.full(6, 30.0)
    r = b.exchange(cmd)
    assert r.measured_kpa[1] < 100.0
    r = _run(b, cmd, 0.12)  # 0.6 simulated s
    assert r.measured_kpa[1] == pytest.approx(150.0, abs=1.0)
    assert r.measured_kpa[0] < 100.0
    assert b.describe()["faults"] == {"fault_overpressure": ["s1c2@0.5"]}


def test_fake_stuck_channel_is_reported_in_faults():
    # frozen at 0 while commanded looks like a lost supply on the monitor; frozen at
    # pressure while commanded to vent is a stuck valve
    b = create_backend("fake", options={"fault_stuck": "3@1.0", "time_scale": "10"})
    b.open()
    _run(b, np.full(6, 50.0), 0.15)
    r = _run(b, np.zeros(6), 0.25)
    assert r.faults == ("ch3:stuck",)
    assert r.measured_kpa[2] > 45.0 and abs(r.measured_kpa[0]) < 1.0


def test_fake_no_supply_is_reported_in_faults():
    b = create_backend("fake", options={"fault_no_supply": "6@0", "time_scale": "10"})
    b.open()
    r = _run(b, np.full(6, 50.0), 0.3)
    assert r.faults == ("ch6:no_supply",)


def test_fake_fail_after_and_vent_fails():
    b = create_backend("fake", options={"fail_after": "3"})
    b.open()
    for _ in range(3):
        b.exchange(np.zeros(6))
    with pytest.raises(BackendError, match="after 3 exchanges"):
        b.exchange(np.zeros(6))
    assert b.vent() is True
    v = create_backend("fake", options={"vent_fails": "true"})
    v.open()
    v.exchange(np.full(6, 20.0))
    assert v.vent() is False
    assert v.bank.setpoint_kpa.min() > 19.0  # nothing was vented


def test_fake_describe_is_json_able():
    import json

    d = create_backend("fake", options={"seed": "2"}).describe()
    assert json.loads(json.dumps(d))["options"]["seed"] == 2
    assert d["backend"] == "fake" and d["n_channels"] == 6
