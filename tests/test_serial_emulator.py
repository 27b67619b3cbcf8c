"""The itv0030 driver against the board emulator in a separate process, over a real pty
(the code path of real hardware) and over TCP, for each injected fault. Tests taking the
``board_target`` fixture run against both boards: the Python emulator and the firmware in
simavr (``armctl emulate --firmware``), which runs in real time and injects no line faults."""

from __future__ import annotations

import json
import signal
import subprocess
import time

import numpy as np
import pytest
from _hardware_helpers import PY, emulator, emulator_cmd, target_emulator

from armctl.errors import BackendError
from armctl.hal.registry import create_backend
from armctl.wire import protocol as P

CMD = np.array([40.0, 0.0, 20.0, 60.0, 0.0, 30.0])


def run_for(backend, cmd, seconds: float, period: float = 0.01):
    end = time.monotonic() + seconds
    readings = []
    while time.monotonic() < end:
        readings.append(backend.exchange(cmd))
        time.sleep(period)
    return readings


def opened(url: str, **opts):
    b = create_backend("itv0030", port=url, options={k: str(v) for k, v in opts.items()})
    b.open()
    return b


def test_pty_session_tracks_commands_and_vents(board_target):
    args = ("--time-scale", "5", "--json")
    with target_emulator(board_target, *args, firmware_args=("--json",)) as emu:
        info = json.loads(emu.first_line)
        assert info["mode"] == "pty" and info["url"].startswith("/dev/")
        b = opened(info["url"])
        try:
            d = b.describe()
            assert d["protocol"] == "1.0" and d["n_channels"] == 6 and d["board_id"]
            r = run_for(b, CMD, 0.5 if board_target == "emulator" else 1.0)[-1]
            np.testing.assert_allclose(r.measured_kpa, CMD, atol=3.0)
            assert r.retries == 0 and r.faults == ()
            assert b.vent() is True
            rd = b.read()
            assert rd.setpoint_dkpa == (0,) * 6 and rd.board_flags & P.BF_VENTED
        finally:
            b.close()
        rc = emu.stop(signal.SIGTERM)
        assert rc == 0
        assert "stopped" in emu.proc.stderr.read()


def test_corrupted_bytes_are_retried_and_counted():
    with emulator("--pty", "--corrupt-rate", "0.01", "--seed", "4") as emu:
        b = opened(emu.url, retries=15)
        try:
            rs = [b.exchange(CMD) for _ in range(150)]
        finally:
            b.close()
    assert sum(r.retries for r in rs) >= 10
    assert b.stats["crc"] + b.stats["nak"] + b.stats["timeouts"] >= 10


def test_dropped_replies_are_retried():
    with emulator("--pty", "--drop-rate", "0.2", "--seed", "2") as emu:
        b = opened(emu.url, retries=10, timeout_ms=15)
        try:
            rs = [b.exchange(CMD) for _ in range(60)]
        finally:
            b.close()
    assert sum(r.retries for r in rs) >= 4 and b.stats["timeouts"] >= 4


def test_latency_beyond_the_timeout_fails_within_the_retry_budget():
    with emulator("--pty", "--latency-ms", "40") as emu:
        b = opened(emu.url, timeout_ms=150, heartbeat="false")
        t0 = time.monotonic()
        b.exchange(CMD)
        assert time.monotonic() - t0 >= 0.04
        b.timeout_s, b.retries = 0.01, 2  # now the board is slower than the timeout
        t0 = time.monotonic()
        with pytest.raises(BackendError, match="after 3 attempts"):
            b.exchange(CMD)
        assert time.monotonic() - t0 < 0.5
        b.close()


def test_stuck_channel_and_lost_supply_are_seen_in_the_faults():
    args = ("--stick", "s1c3@4", "--no-supply", "4", "--time-scale", "10")
    with emulator("--pty", *args) as emu:
        b = opened(emu.url)
        try:
            r = run_for(b, CMD, 0.8)[-1]  # 8 s simulated: s1c3 frozen at 20 kPa from 4 s
            assert r.faults == ("ch4:no_supply",)
            rs = run_for(b, np.zeros(6), 0.5)
        finally:
            b.close()
    assert "ch3:stuck" in rs[-1].faults
    assert rs[-1].measured_kpa[2] > 15.0 and abs(rs[-1].measured_kpa[0]) < 1.0


def test_board_that_dies_is_a_backend_error_after_the_retries():
    with emulator("--pty", "--die-after", "1.5") as emu:
        b = opened(emu.url, timeout_ms=20, retries=3)
        with pytest.raises(BackendError, match="no valid reply to SET_READ after 4 attempts"):
            run_for(b, CMD, 5.0)
        assert b.vent() is False
        b.close()


def test_vanished_port_is_noticed_within_one_sample_period():
    with emulator("--pty", "--exit-after", "1.0") as emu:
        b = opened(emu.url, timeout_ms=50)
        rs = run_for(b, CMD, 0.2)
        assert emu.proc.wait(timeout=10) == 3  # the emulator's abrupt exit code
        t0 = time.monotonic()
        with pytest.raises(BackendError, match="vanished"):
            b.exchange(CMD)
        # noticed by the very exchange that met it, without waiting out a timeout or a retry
        # (typically well under 1 ms; the bound leaves room for a loaded CI machine)
        assert b.stats["timeouts"] == 0 and b.stats["retries"] == 0
        assert time.monotonic() - t0 < 0.05
        assert len(rs) > 5 and b.vent() is False
        with pytest.raises(BackendError, match="vanished"):
            b.exchange(CMD)  # and it stays failed
        b.close()


def test_watchdog_vents_when_the_host_goes_quiet(board_target):
    with target_emulator(board_target, "--watchdog-ms", "250", "--time-scale", "4") as emu:
        # the firmware's default is compiled in: the host sets 250 ms by CONFIG
        b = opened(emu.url, **({"watchdog_ms": 250} if board_target == "firmware" else {}))
        try:
            assert b.describe()["watchdog_ms"] == 250
            r = run_for(b, CMD, 0.4)[-1]
            assert r.measured_kpa[3] > 50.0
            time.sleep(0.6)  # the host hangs with the arm pressurised
            rd = b.read()
            assert rd.board_flags & P.BF_WATCHDOG
            assert rd.setpoint_dkpa == (0,) * 6
            time.sleep(0.3)
            assert max(rd.monitor_dkpa) < 600  # venting
            assert max(b.read().monitor_dkpa) < 20
            with pytest.raises(BackendError, match="watchdog tripped"):
                b.exchange(CMD)
        finally:
            b.close()


def test_idle_vented_link_is_kept_alive_by_heartbeats(board_target):
    with target_emulator(board_target, "--watchdog-ms", "200") as emu:
        b = opened(emu.url, **({"watchdog_ms": 200} if board_target == "firmware" else {}))
        try:
            b.exchange(np.zeros(6))
            time.sleep(0.8)
            r = b.exchange(CMD)  # would be refused if the watchdog had tripped
            assert r.retries == 0 and b.stats["heartbeats"] >= 3
        finally:
            b.close()


def test_tcp_mode_with_a_resetting_board_and_its_banner():
    with emulator("--tcp", "127.0.0.1:0", "--boot-ms", "300") as emu:
        assert emu.url.startswith("socket://127.0.0.1:")
        for _ in range(2):  # every connection resets the board (Arduino style)
            b = create_backend("itv0030", port=emu.url)
            t0 = time.monotonic()
            b.open()
            assert time.monotonic() - t0 >= 0.25  # waited for the board to come up
            st = b.status()
            assert not st.board_flags & P.BF_RESET and st.uptime_ms >= 250
            assert b.exchange(CMD).measured_kpa.shape == (6,)
            b.close()


def test_spy_url_logs_the_traffic(tmp_path, board_target):
    log = tmp_path / "spy.txt"
    with target_emulator(board_target) as emu:
        b = opened(f"spy://{emu.url}?file={log}")
        b.exchange(CMD)
        b.close()
    text = log.read_text()
    tx = [ln for ln in text.splitlines() if " TX " in ln or "write" in ln]
    rx = [ln for ln in text.splitlines() if " RX " in ln or "read" in ln]
    assert tx and rx and "A5 5A" in text.upper(), text[:500]


def test_loop_url_opens_but_no_board_answers():
    b = create_backend("itv0030", port="loop://", options={"banner_timeout_s": "0.3"})
    with pytest.raises(BackendError, match="no board answered on loop://"):
        b.open()


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--corrupt-rate", "2"], "--corrupt-rate: 2.0 is not a fraction"),
        # a sweep of hostile numbers: these ran (nan noise fed NaN to the ADC)
        (["--noise-kpa", "nan"], "--noise-kpa: must be a number from 0 to 9000"),
        (["--noise-kpa", "-1"], "--noise-kpa: must be a number from 0 to 9000"),
        (["--latency-ms", "inf"], "--latency-ms: must be a number from 0 to 1e+06"),
        (["--boot-ms", "1e300"], "--boot-ms: must be a number from 0 to 1e+06"),
        (["--time-scale", "inf"], "--time-scale: must be above 0 and at most 1000"),
        (["--stick", "9"], "--stick: channel '9' is not 1..6"),
        (["--pty", "--tcp", "nohost"], "choose one of --pty and --tcp"),
        (["--firmware", "--corrupt-rate", "0.1"], "--corrupt-rate: not available with --firmware"),
        (["--dac-log", "dac.jsonl"], "--firmware: an ELF and --dac-log need --firmware"),
        (["--firmware", "/no/such.elf"], "ELF: /no/such.elf does not exist"),
        (["--firmware", "--baud", "9600"], "--baud: no firmware build runs at 9600 baud"),
    ],
)
def test_emulator_bad_options_exit_2_with_one_line(args, needle):
    p = subprocess.run(emulator_cmd(*args), capture_output=True, text=True, timeout=30)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], p.stderr
    assert p.stdout == ""


def test_emulator_bad_option_with_json():
    args = ("--tcp", "nohost", "--json")
    p = subprocess.run(emulator_cmd(*args), capture_output=True, text=True, timeout=30)
    out = json.loads(p.stdout)
    assert p.returncode == 2 and out["ok"] is False
    assert "--tcp: 'nohost' is not HOST:PORT" in out["error"]


@pytest.mark.parametrize("standalone", [False, True])
@pytest.mark.parametrize("firmware", [False, True])
def test_emulator_exits_cleanly_on_sigint(standalone, firmware):
    args = ("--firmware",) if firmware else ("--pty",)
    with emulator(*args, standalone=standalone) as emu:
        assert emu.url.startswith("/dev/")
        assert emu.stop(signal.SIGINT) == 0


def test_ports_json_shape():
    p = subprocess.run(
        [PY, "-m", "armctl", "ports", "--json"], capture_output=True, text=True, timeout=30
    )
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout)
    assert out["ok"] is True and out["count"] == len(out["ports"])
    assert all({"device", "description", "hwid"} <= set(x) for x in out["ports"])
