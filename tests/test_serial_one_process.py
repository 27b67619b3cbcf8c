"""One rig, one process (issue 24 §2b), with real processes: `armctl emulate --pty`, a first
`armctl run` on its pty, and every other command that opens `--port` started while the first
runs (one as its own process, the rest in pytest's, also not the first run's). They exit 2
with "PORT is in use (pid N)" before creating anything; the first run ends normally with
every sample confirmed. A stale lock (dead pid) is taken over; a Basler camera (pylon's
emulation) in use by one run is refused to a second."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from pathlib import Path

import pytest
from _hardware_helpers import PY, emulator
from _run_helpers import armctl_here

from armctl.cli.info_cmd import log_info
from armctl.log.reader import open_log

# 10 Hz: a 70 ms exchange budget, so CPU contention on a shared machine leaves no sample
# unconfirmed and any unconfirmed sample would be the second process's doing (the busy-port
# test's first run: 5 Hz, as a load of 5-7 on 2 cores left one unconfirmed at 10 Hz)
PROTOCOL = """\
name: long-hold
rate_hz: {rate_hz:g}
limits: {{max_pressure_kpa: 100, max_slew_kpa_s: 100, max_step_kpa: 5}}
steps:
  - kind: ramp
    target_kpa: {{s1c1: 20, s2c2: 20}}
    duration_s: 1.0
  - kind: hold
    duration_s: {hold_s}
  - kind: ramp
    target_kpa: 0
    duration_s: 1.0
  - kind: vent
"""


def protocol(folder: Path, hold_s: float, rate_hz: float = 10) -> Path:
    p = folder / f"hold-{hold_s:g}-{rate_hz:g}hz.yaml"
    p.write_text(PROTOCOL.format(hold_s=hold_s, rate_hz=rate_hz), encoding="utf-8")
    return p


def env_with_locks(locks: Path, **extra: str) -> dict[str, str]:
    return {**os.environ, "ARMCTL_LOCK_DIR": str(locks), **extra}


def armctl(args: list[str], env: dict[str, str], cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [PY, "-m", "armctl", *args], capture_output=True, text=True, timeout=120, env=env, cwd=cwd
    )


def wait_for(path: Path, proc: subprocess.Popen, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while not path.exists():
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, f"{path} never appeared"
        time.sleep(0.05)


def unconfirmed_in_log(out: Path) -> tuple[int, int]:
    log = open_log(out)
    assert not log.truncated
    ms = [m for _t, _ts, m in log.iter_messages(topics=["/pressure/measured"])]
    return len(ms), sum(1 for m in ms if m.get("confirmed") is False)


@pytest.mark.slow
def test_a_second_process_on_a_busy_port_is_refused_and_the_first_run_is_undisturbed(tmp_path):
    locks = tmp_path / "locks"
    locks.mkdir()
    env = env_with_locks(locks)
    first_out = tmp_path / "first.mcap"
    work = tmp_path / "second"  # the other commands' working directory: stays empty
    work.mkdir()
    short = str(protocol(tmp_path, 1.0))
    recorded = tmp_path / "recorded.mcap"  # for replay: recorded on the fake rig in real time
    from armctl.runner.execute import execute_protocol  # (in this process: no start-up)

    assert execute_protocol(short, out=recorded, install_signals=False).exit_code == 0
    with emulator("--pty") as emu:
        port = emu.url
        by_id = tmp_path / "usb-Arduino_Mega_2560"  # another name of the same port
        by_id.symlink_to(port)
        # a 20 s hold at 5 Hz (110 samples) outlives the refused commands (one as its own
        # process, the rest in this process): they took 9 s from the first's log at a load
        # of 7 on 2 cores
        long = str(protocol(tmp_path, 20.0, rate_hz=5))
        first = subprocess.Popen(
            [PY, "-m", "armctl", "run", long, "--backend", "itv0030",
             "--port", port, "--out", str(first_out), "--json", "-q"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=tmp_path,
        )  # fmt: skip
        try:
            wait_for(first_out, first)  # its log exists: the port was claimed before it
            lock = locks / f"LCK..{port.removeprefix('/dev/').replace('/', '_')}"
            assert lock.read_bytes() == f"{first.pid:10d}\n".encode()
            busy = f"{port} is in use (pid {first.pid})"
            commands = [
                ["run", short, "--backend", "itv0030", "--port", port, "--out", "b.mcap"],
                ["run", short, "--backend", "itv0030", "--port", port],  # default runs/ name
                ["run", short, "--backend", "itv0030", "--port", port, "--dry-run"],
                ["goto", "20", "0", "170", "--backend", "itv0030", "--port", port,
                 "--out", "g.mcap"],
                ["replay", str(recorded), "--backend", "itv0030", "--port", port,
                 "--out", "r.mcap"],
                ["board", "info", "--port", port],
                ["board", "test", "--port", port],
                ["board", "flash", "--port", port, "--hex", str(short)],
            ]  # fmt: skip
            for args in commands:  # in this process; the one below as its own
                p = armctl_here(*args, cwd=work, env={"ARMCTL_LOCK_DIR": str(locks)})
                assert p.returncode == 2, (args, p.stdout, p.stderr)
                assert p.stderr.strip().splitlines() == [f"armctl: error: --port: {busy}"], args
                assert first.poll() is None, "the first run ended before the test could check"
            p = armctl(
                ["run", short, "--backend", "itv0030", "--port", str(by_id), "--out", "s.mcap",
                 "--json"], env, work,
            )  # fmt: skip
            assert p.returncode == 2
            assert json.loads(p.stdout) == {
                "ok": False, "error": f"--port: {by_id} is in use (pid {first.pid})",
                "exit_code": 2,
            }  # fmt: skip
            assert sorted(os.listdir(work)) == []  # no log, no runs/ folder, nothing
            assert first.poll() is None
            stdout, stderr = first.communicate(timeout=120)
        finally:
            if first.poll() is None:
                first.send_signal(signal.SIGINT)
                first.wait(timeout=30)
    assert first.returncode == 0, stderr
    res = json.loads(stdout.strip().splitlines()[-1])
    assert res["exit_code"] == 0 and res["reason"] == "done" and res["vented"] is True
    samples, unconfirmed = unconfirmed_in_log(first_out)
    assert samples == res["samples"] > 100
    assert unconfirmed == 0 and res["unconfirmed"] == 0
    assert log_info(first_out)["unconfirmed"] == 0  # what `armctl info` shows
    assert not lock.exists()  # released at the end of the run


@pytest.mark.slow
def test_a_stale_lock_is_taken_over_and_a_live_programs_lock_is_respected(tmp_path):
    locks = tmp_path / "locks"
    locks.mkdir()
    env = env_with_locks(locks)
    short = str(protocol(tmp_path, 0.5))
    with emulator("--pty") as emu:
        port = emu.url
        lock = locks / f"LCK..{port.removeprefix('/dev/').replace('/', '_')}"
        sleeper = subprocess.Popen(["sleep", "60"])  # a program with a UUCP lock on the port
        try:
            lock.write_bytes(f"{sleeper.pid:10d}\n".encode())
            p = armctl(["run", short, "--backend", "itv0030", "--port", port, "--out", "a.mcap"],
                       env, tmp_path)  # fmt: skip
            assert p.returncode == 2
            want = f"armctl: error: --port: {port} is in use (pid {sleeper.pid})"
            assert p.stderr.strip() == want
            assert not (tmp_path / "a.mcap").exists()
        finally:
            sleeper.kill()
            sleeper.wait()
        # the program is gone, its lock file stays: stale, taken over by the run
        assert lock.read_bytes() == f"{sleeper.pid:10d}\n".encode()
        p = armctl(["run", short, "--backend", "itv0030", "--port", port, "--out", "a.mcap",
                    "--json", "-q"], env, tmp_path)  # fmt: skip
        assert p.returncode == 0, p.stderr
        assert json.loads(p.stdout)["exit_code"] == 0
    assert open_log(tmp_path / "a.mcap").metadata()["run_status"]["exit_code"] == "0"
    assert not lock.exists()


@pytest.mark.slow
def test_a_basler_camera_in_use_by_another_run_is_refused(tmp_path):
    locks = tmp_path / "locks"
    locks.mkdir()
    env = env_with_locks(locks, PYLON_CAMEMU="2")
    first_out = tmp_path / "first.mcap"
    cams = ["--cameras", "basler", "--camera-opt", "width=320", "--camera-opt", "height=240"]
    first = subprocess.Popen(
        [PY, "-m", "armctl", "run", str(protocol(tmp_path, 6.0)), *cams,
         "--out", str(first_out), "--json", "-q"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=tmp_path,
    )  # fmt: skip
    try:
        wait_for(first_out, first)
        lock = locks / "LCK..camera-basler-0815-0000"
        assert lock.read_bytes() == f"{first.pid:10d}\n".encode()
        p = armctl(["run", str(protocol(tmp_path, 0.5)), *cams, "--out", "b.mcap"], env, tmp_path)
        assert p.returncode == 2, p.stderr
        assert p.stderr.strip() == (
            f"armctl: error: --cameras: camera left (0815-0000) is in use (pid {first.pid})"
        )
        assert not (tmp_path / "b.mcap").exists()
        assert first.poll() is None
        # fake cameras are simulated, nothing to share: a second run with them is fine
        p = armctl(["run", str(protocol(tmp_path, 0.2)), "--cameras", "fake", "--out", "f.mcap",
                    "--time-scale", "0.25", "-q"], env, tmp_path)  # fmt: skip
        assert p.returncode == 0, p.stderr
        stdout, stderr = first.communicate(timeout=120)
    finally:
        if first.poll() is None:
            first.send_signal(signal.SIGINT)
            first.wait(timeout=30)
    assert first.returncode == 0, stderr
    assert json.loads(stdout.strip().splitlines()[-1])["exit_code"] == 0
    assert sorted(p.name for p in locks.iterdir()) == []  # both cameras released
