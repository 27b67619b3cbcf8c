"""``armctl board info|test|flash`` against the firmware in simavr (and, for a failing
channel, against the emulator with a stuck regulator)."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest
from _hardware_helpers import PY, emulator
from _run_helpers import armctl_here

from armctl.board import firmware as fw


def board(*args: str, timeout: float = 120) -> tuple[subprocess.CompletedProcess, dict]:
    p = subprocess.run(
        [PY, "-m", "armctl", "board", *args, "--json"],
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    return p, json.loads(p.stdout.strip().splitlines()[-1])


def logged(path: Path) -> tuple[int, dict[str, str]]:
    """(the /pressure/command messages, run_status) of a board test's log, read with mcap's
    own reader."""
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        reader = make_reader(f)
        n = sum(ch.topic == "/pressure/command" for _s, ch, _m in reader.iter_messages())
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    return n, meta["run_status"]


def test_info_identifies_the_firmware():
    with emulator("--firmware") as emu:
        p, res = board("info", "--port", emu.url)
    assert p.returncode == 0, p.stderr
    assert res["ok"] is True and res["protocol"] == "1.0" and res["n_channels"] == 6
    assert (res["board_id"], res["board_name"]) == ("0x31464d41", "AMF1")
    assert res["full_scale_kpa"] == [500.0] * 6 and res["full_scale_matches_rig"] is True
    assert res["watchdog_ms"] == 500 and res["board_flags"] == ["vented"]
    assert [c["name"] for c in res["channels"]][:2] == ["s1c1", "s1c2"]
    assert all(abs(c["monitor_kpa"]) < 1.5 and c["flags"] == [] for c in res["channels"])


@pytest.mark.slow
def test_test_steps_every_channel_and_passes_on_the_firmware(tmp_path):
    """The library's board test (the CLI's `board test` is run as a process below, on the
    emulator) at 20 Hz, not the CLI's 50 Hz: a loop woken 20 ms late on a loaded 2-core
    machine skips a sample, and a channel with a skipped sample counts as stopped."""
    from armctl.board.bringup import board_test
    from armctl.hal.rig import load_rig

    with emulator("--firmware") as emu:
        res = board_test(emu.url, load_rig(None), max_kpa=40.0, hold_s=0.5, period_s=0.05,
                         out=tmp_path / "bringup.mcap", install_signals=False)  # fmt: skip
        _, after = board("info", "--port", emu.url)
    assert res["exit_code"] == 0, res["reason"]
    assert res["ok"] is True and res["tol_kpa"] == 10.0 and len(res["channels"]) == 6
    for c in res["channels"]:
        assert c["ok"] and c["problem"] == ""
        assert abs(c["reached_kpa"] - 40.0) < 4.0 and abs(c["offset_kpa"]) < 4.0
        assert 0.2 < c["response_s"] < 0.5  # tau 0.15 s: t90 about 0.35 s (in 50 ms steps)
        assert c["others_max_kpa"] < 2.0 and abs(c["vented_kpa"]) < 5.0
    assert all(c["setpoint_kpa"] == 0.0 for c in after["channels"])  # vented at the end
    n, status = logged(tmp_path / "bringup.mcap")  # a run: 0.5 s hold + 0.5 s vent at 20 Hz
    assert res["untested"] == [] and n == 6 * (10 + 10) + 1 and status["exit_code"] == "0"


def test_test_fails_a_channel_whose_regulator_does_not_follow(tmp_path):
    with emulator("--pty", "--stick", "s1c2", "--time-scale", "4") as emu:
        p, res = board("test", "--port", emu.url, "--hold-s", "0.3",
                       "--out", str(tmp_path / "bringup.mcap"))
    assert p.returncode == 1 and res["ok"] is False
    bad = [c["channel"] for c in res["channels"] if not c["ok"]]
    # the board flags the stuck regulator: the test stops there, as any run does (vented)
    assert bad == [2] and res["channels"][0]["ok"] and res["untested"] == [3, 4, 5, 6]
    problem = res["channels"][1]["problem"]
    assert "ch2:no_supply" in problem or "monitor reached" in problem, problem
    assert res["exit_code"] == 1 and res["out"] == str(tmp_path / "bringup.mcap")
    n, status = logged(tmp_path / "bringup.mcap")
    assert status["exit_code"] == "1" and status["vented"] == "true" and 30 < n < 6 * 30


def test_flash_dry_run_prints_the_exact_avrdude_command(tmp_path):
    hex_file = tmp_path / "fw.hex"
    hex_file.write_text(":00000001FF\n")
    p, res = board("flash", "--port", "/dev/ttyACM0", "--hex", str(hex_file), "--dry-run")
    assert p.returncode == 0 and res["dry_run"] is True
    want = f"avrdude -p m2560 -c wiring -P /dev/ttyACM0 -b 115200 -D -U flash:w:{hex_file}:i"
    assert " ".join(res["command"]) == want
    cmd = [PY, "-m", "armctl", "board", "flash", "--port", "/dev/ttyACM0", "--dry-run"]
    plain = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert plain.returncode == 0  # the default HEX is the built firmware
    assert plain.stdout.strip() == want.replace(str(hex_file), str(fw.HEX))


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["test", "--port", "/dev/null", "--max-kpa", "600"], "--max-kpa: 600 kPa is not in"),
        (["flash", "--port", "/dev/x", "--hex", "/nonexistent.hex"], "--hex: /nonexistent.hex"),
        (["info", "--port", "/dev/armctl-none"], "serial port /dev/armctl-none does not exist"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(args, needle):
    p = armctl_here("board", *args, "--json")  # in this process (the refusal is the CLI's)
    res = json.loads(p.stdout.strip().splitlines()[-1])
    assert p.returncode == 2 and res["ok"] is False
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], p.stderr
