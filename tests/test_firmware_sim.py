"""The board firmware in simavr (``armctl emulate --firmware``), judged by what its DACs do:
the harness logs every MCP4922 write (--dac-log). Power-up state, a whole protocol run, the
host watchdog after kill -9 of armctl, the AVR hardware watchdog, the over-pressure trip."""

from __future__ import annotations

import contextlib
import json
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from _hardware_helpers import PY, ROOT, Link, emulator

from armctl.board import firmware as fw
from armctl.hal.rig import load_rig
from armctl.log.reader import open_log
from armctl.wire import protocol as P
from armctl.wire.codec import encode_frame

DEMO = str(ROOT / "protocols" / "demo.yaml")
LSB_V = 5.0 / 4096  # MCP4922, VREF 5 V
FS_DKPA = 5000


def dac_log(path: Path) -> list[dict]:
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.endswith("}")]


def wait_for(pred, timeout: float, step: float = 0.02):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        got = pred()
        if got:
            return got
        time.sleep(step)
    raise AssertionError("condition not met in time")


def final_volts(entries: list[dict]) -> dict[int, float]:
    out: dict[int, float] = {}
    for e in entries:
        out[e["channel"]] = e["volts"]
    return out


def test_power_up_writes_zero_to_every_dac_first(tmp_path):
    log = tmp_path / "dac.jsonl"
    with emulator("--firmware", "--dac-log", str(log)) as emu:
        lk = Link(emu.url)
        (banner,) = lk.frames(1, timeout=3.0)
        lk.close()
    first = dac_log(log)[:6]
    assert banner.cmd == P.READY
    assert [e["channel"] for e in first] == [0, 1, 2, 3, 4, 5]
    assert all(e["volts"] == 0.0 and e["t_s"] < 0.005 for e in first)  # before anything else


def test_an_existing_dac_log_is_refused(tmp_path):
    log = tmp_path / "dac.jsonl"
    log.write_text("keep\n")
    p = subprocess.run(
        [PY, "-m", "armctl", "emulate", "--firmware", "--dac-log", str(log)],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert p.returncode == 2 and p.stdout == "" and log.read_text() == "keep\n"
    assert "--dac-log: already exists" in p.stderr and len(p.stderr.splitlines()) == 1


def run_demo(port: str, out: Path, *opts: str) -> subprocess.Popen:
    cmd = [PY, "-m", "armctl", "run", DEMO, "--backend", "itv0030", "--port", port]
    cmd += ["--out", str(out), "--json", "-q", *opts]
    return subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=out.parent
    )


def dedupe(seq):
    out = []
    for v in seq:
        if not out or out[-1] != v:
            out.append(v)
    return out


@pytest.mark.slow
def test_demo_run_end_to_end_on_the_firmware(tmp_path):
    log, out = tmp_path / "dac.jsonl", tmp_path / "demo.mcap"
    with emulator("--firmware", "--dac-log", str(log)) as emu:
        p = run_demo(emu.url, out)
        stdout, stderr = p.communicate(timeout=120)
    assert p.returncode == 0, stderr + stdout
    res = json.loads(stdout.strip().splitlines()[-1])
    assert res["exit_code"] == 0 and res["vented"] is True
    mlog = open_log(out)
    cmds = [np.array(m["kpa"]) for _t, _ts, m in mlog.iter_messages(["/pressure/command"])]
    samples = [m for _t, _ts, m in mlog.iter_messages(["/pressure/measured"])]
    # a reply later than the driver's time budget (0.7 of the 10 ms period) is an unconfirmed
    # sample: rare on an idle machine, more when the simulator competes for a loaded CPU
    confirmed = [m["confirmed"] for m in samples]
    assert len(samples) > 500 and sum(confirmed) >= 0.75 * len(samples)
    meas = [np.array(m["kpa"], dtype=float) for m in samples]  # unconfirmed: NaN
    assert np.nanmax(np.array(meas)) > 30.0  # the regulators moved
    # measured follows command wherever the command has been steady for 0.4 s (> 2.5 tau)
    assert len(cmds) >= len(meas)
    steady = [
        (c, m)
        for k, (c, m) in enumerate(zip(cmds, meas, strict=False))
        if k >= 40
        and confirmed[k]
        and c.max() > 10
        and all((cmds[j] == c).all() for j in range(k - 40, k))
    ]
    assert len(steady) >= 10
    assert max(float(np.abs(m - c).max()) for c, m in steady) < 4.0
    # the DACs show every commanded value, setpoint / full scale x 5 V within one LSB
    entries = dac_log(log)
    for ch in range(6):
        volts = dedupe([e["volts"] for e in entries if e["channel"] == ch])
        wanted = dedupe([0] + [round(float(c[ch]) * 10) for c in cmds])  # from power-up
        assert len(volts) == len(wanted) > (1 if ch in (0, 4, 5) else 0)
        err = np.abs(np.array(volts) - np.array(wanted) / FS_DKPA * 5.0)
        assert err.max() <= LSB_V, (ch, err.max())
    assert final_volts(entries) == dict.fromkeys(range(6), 0.0)  # all 0 V at the end


@pytest.mark.slow
def test_kill_9_of_armctl_mid_run_vents_within_the_watchdog_timeout(tmp_path):
    log, out = tmp_path / "dac.jsonl", tmp_path / "killed.mcap"
    with emulator("--firmware", "--dac-log", str(log)) as emu:
        p = run_demo(emu.url, out)
        # the first ramp is running when channel 1's DAC has moved for a while
        wait_for(lambda: len([e for e in dac_log(log) if e["volts"] > 0]) > 20, 60.0)
        p.send_signal(signal.SIGKILL)
        p.communicate(timeout=30)
        time.sleep(1.0)  # more than the 500 ms board watchdog
        entries = dac_log(log)
    assert p.returncode == -signal.SIGKILL
    nonzero = [e for e in entries if e["volts"] > 0]
    last_cmd_t = nonzero[-1]["t_s"]  # the last setpoint the host sent (ramping: every sample)
    vent = [e for e in entries if e["t_s"] > last_cmd_t]
    assert final_volts(entries) == dict.fromkeys(range(6), 0.0)
    assert vent and all(e["volts"] == 0.0 for e in vent)
    delay = vent[0]["t_s"] - last_cmd_t
    assert 0.45 <= delay <= 0.5 + 0.02, delay  # the watchdog (500 ms), not anything sooner


def test_hung_firmware_is_reset_by_the_avr_watchdog_and_vents(tmp_path):
    log = tmp_path / "dac.jsonl"
    with emulator("--firmware", str(fw.ELF_HANG), "--dac-log", str(log)) as emu:
        lk = Link(emu.url)
        lk.frames(1, timeout=3.0)
        r = lk.ask(1, P.SET_ALL, P.pack_setpoints([1000, 0, 0, 0, 0, 0]))
        assert r.cmd == P.SET_ALL | P.REPLY_BIT
        wait_for(lambda: any(e["volts"] > 0.9 for e in dac_log(log)), 2.0)
        t0 = time.monotonic()
        lk.send(encode_frame(2, P.HEARTBEAT))  # the hang test build hangs on HEARTBEAT
        (banner,) = lk.frames(1, timeout=2.0)  # no reply: hung; then it comes up again
        assert banner.cmd == P.READY and banner.seq == 0
        assert time.monotonic() - t0 < 1.5  # (the DAC log below has the precise timing)
        st = P.Status.unpack(lk.ask(3, P.STATUS, b"\x00").payload, 6)
        assert st.board_flags & P.BF_RESET and st.uptime_ms < 200
        lk.close()
        emu.stop()
        stats = json.loads(emu.proc.stderr.read().strip().splitlines()[-1])
    assert stats["resets"] == 1
    entries = dac_log(log)
    up = next(i for i, e in enumerate(entries) if e["volts"] > 0.9)
    after = entries[up + 1 :]
    assert [e["channel"] for e in after[:6]] == [0, 1, 2, 3, 4, 5]  # the power-up rule
    assert all(e["volts"] == 0.0 for e in after)
    # vented by the reset: at least the 250 ms AVR watchdog after the last command
    assert 0.25 <= after[0]["t_s"] - entries[up]["t_s"] < 1.0


def test_health_checks_flag_a_stuck_channel_and_a_lost_supply():
    from armctl.hal.registry import create_backend

    cmd = np.array([40.0, 0.0, 20.0, 60.0, 0.0, 30.0])
    with emulator("--firmware", "--stick", "s1c3@3", "--no-supply", "4") as emu:
        b = create_backend("itv0030", port=emu.url)
        b.open()
        try:
            u0 = b.status().uptime_ms
            assert u0 < 2200, "too slow to start: s1c3 would freeze before it settles"
            # s1c3 freezes at 3 s (simulated) while tracking its 20 kPa
            while b.status().uptime_ms < max(3600, u0 + 1500):
                r = b.exchange(cmd)
                time.sleep(0.01)
            assert r.faults == ("ch4:no_supply",)  # commanded 60 kPa for > 1 s, reads ~0
            t0 = time.monotonic()
            while time.monotonic() - t0 < 1.4:
                r = b.exchange(np.zeros(6))
                time.sleep(0.01)
        finally:
            b.close()
    assert r.faults == ("ch3:stuck",)  # commanded 0, still reads ~20 kPa, not moving
    assert r.measured_kpa[2] > 15.0 and abs(r.measured_kpa[0]) < 2.0


@contextlib.contextmanager
def harness(*extra: str, overpressure=(), log: Path | None = None):
    fw.build()
    cmd = fw.harness_command(fw.ELF, load_rig(), dac_log=log, overpressure=overpressure)
    proc = subprocess.Popen([*cmd, *extra], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        yield proc.stdout.readline().decode().strip()
    finally:
        proc.terminate()
        assert proc.wait(timeout=5) == 0
        proc.stdout.close()
        proc.stderr.close()


def test_over_pressure_trip_vents_every_channel(tmp_path):
    log = tmp_path / "dac.jsonl"
    with harness(overpressure=[(2, 0.6)], log=log) as url:  # ch3 fails open at 0.6 s
        lk = Link(url)
        lk.frames(1, timeout=3.0)
        lk.ask(1, P.STATUS, b"\x01")
        sp = P.pack_setpoints([300, 300, 300, 300, 0, 0])
        for k in range(60):  # 0.9 s of control at ~66 Hz
            r = lk.ask(2 + k, P.SET_READ, sp)
            time.sleep(0.015)
        rd = P.ReadAll.unpack(lk.ask(70, P.READ).payload, 6)
        lk.close()
    assert r.cmd == P.SET_READ | P.REPLY_BIT
    assert rd.channel_flags[2] & P.CF_OVERPRESSURE and rd.board_flags & P.BF_FAULT
    assert rd.setpoint_dkpa == (0,) * 6 and rd.monitor_dkpa[2] > FS_DKPA  # vented, still high
    assert final_volts(dac_log(log)) == dict.fromkeys(range(6), 0.0)
