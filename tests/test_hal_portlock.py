"""armctl.hal.portlock: UUCP lock files, flocked while held; stale locks taken over.

Other processes are real processes (a Python child holding a claim, `sleep`, a zombie)."""

from __future__ import annotations

import gc
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from armctl.errors import InputError
from armctl.hal import portlock
from armctl.hal.portlock import (
    PortInUse,
    claim,
    claim_port,
    flock_holder,
    holder,
    lock_dir,
    port_lock_name,
)

HOLD = """
import sys
from armctl.hal.portlock import PortInUse, claim
try:
    c = claim(sys.argv[1], "the port")
except PortInUse as e:
    print("busy", e.pid, flush=True)
    sys.exit(2)
print("held", flush=True)
sys.stdin.read()  # until the test closes our stdin
"""


@pytest.fixture(autouse=True)
def locks(tmp_path, monkeypatch) -> Path:
    d = tmp_path / "locks"
    d.mkdir()
    monkeypatch.setenv(portlock.LOCK_DIR_ENV, str(d))
    return d


def holder_process(name: str) -> subprocess.Popen:
    p = subprocess.Popen(
        [sys.executable, "-c", HOLD, name],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
        env=os.environ.copy(),
    )
    assert p.stdout.readline().strip() == "held"
    return p


def dead_pid() -> int:
    p = subprocess.Popen(["true"])
    p.wait()
    return p.pid


def test_a_claim_is_a_uucp_lock_file_with_our_pid_removed_on_release(locks):
    c = claim("ttyACM0", "/dev/ttyACM0")
    path = locks / "LCK..ttyACM0"
    assert c.path == path and c.held
    assert path.read_bytes() == f"{os.getpid():10d}\n".encode()  # HDB UUCP: 10 digits, newline
    assert holder("ttyACM0") == os.getpid()
    c.release()
    assert not path.exists() and not c.held
    c.release()  # idempotent
    assert holder("ttyACM0") is None
    assert sorted(os.listdir(locks)) == []  # no temporary file left behind


def test_a_second_claim_in_the_same_process_is_refused_until_released():
    c = claim("ttyUSB0", "/dev/ttyUSB0")
    with pytest.raises(PortInUse) as e:
        claim("ttyUSB0", "/dev/ttyUSB0")
    assert e.value.pid == os.getpid()
    assert str(e.value) == f"--port: /dev/ttyUSB0 is in use (pid {os.getpid()})"
    assert e.value.exit_code == 2
    c.release()
    claim("ttyUSB0", "/dev/ttyUSB0").release()


def test_another_process_holding_the_lock_is_refused_then_kill_9_frees_it(locks):
    p = holder_process("ttyS7")
    try:
        with pytest.raises(PortInUse, match=rf"the port is in use \(pid {p.pid}\)") as e:
            claim("ttyS7", "the port")
        assert e.value.pid == p.pid and holder("ttyS7") == p.pid
        p.kill()  # no clean-up: the lock file stays, the kernel drops the flock
        p.wait()
        assert (locks / "LCK..ttyS7").read_bytes() == f"{p.pid:10d}\n".encode()
        c = claim("ttyS7", "the port")  # stale: taken over
        assert (locks / "LCK..ttyS7").read_bytes() == f"{os.getpid():10d}\n".encode()
        c.release()
    finally:
        p.kill()
        p.wait()
        p.stdout.close()
        p.stdin.close()


def test_a_claim_released_by_the_other_process_can_be_taken(locks):
    p = holder_process("ttyS8")
    p.stdin.close()  # the child exits normally: its claim is released at exit
    assert p.wait(timeout=30) == 0
    p.stdout.close()
    assert not (locks / "LCK..ttyS8").exists()
    claim("ttyS8", "x").release()


def test_a_stale_lock_of_a_dead_pid_is_taken_over_in_place(locks):
    path = locks / "LCK..ttyACM1"
    pid = dead_pid()
    path.write_bytes(f"{pid:10d}\n".encode())
    ino = path.stat().st_ino
    assert holder("ttyACM1") is None
    c = claim("ttyACM1", "/dev/ttyACM1")
    assert path.stat().st_ino == ino  # rewritten under its flock, not replaced
    assert path.read_bytes() == f"{os.getpid():10d}\n".encode()
    c.release()
    assert not path.exists()


@pytest.mark.parametrize("content", [b"", b"garbage\n", b"\x00\x01\x02\x03", b"-5\n"])
def test_an_unreadable_or_empty_lock_file_is_stale(locks, content):
    (locks / "LCK..ttyX").write_bytes(content)
    claim("ttyX", "x").release()


def test_a_lock_of_another_running_program_is_respected(locks):
    """minicom-style: a live pid in the file, no flock: in use, the file untouched."""
    sleeper = subprocess.Popen(["sleep", "30"])
    try:
        text = f"{sleeper.pid:10d}\n".encode()
        (locks / "LCK..ttyACM2").write_bytes(text)
        with pytest.raises(PortInUse) as e:
            claim("ttyACM2", "/dev/ttyACM2")
        assert e.value.pid == sleeper.pid
        assert (locks / "LCK..ttyACM2").read_bytes() == text
    finally:
        sleeper.kill()
        sleeper.wait()
    claim("ttyACM2", "/dev/ttyACM2").release()  # its program is gone: stale


def test_a_zombie_holds_no_port(locks):
    z = subprocess.Popen(["true"])  # not waited for: a zombie until reaped
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        stat = Path(f"/proc/{z.pid}/stat").read_text()
        if stat[stat.rindex(")") + 2] == "Z":
            break
        time.sleep(0.01)
    else:
        pytest.fail("the child did not become a zombie")
    try:
        os.kill(z.pid, 0)  # the pid still exists...
        assert not portlock.pid_alive(z.pid)  # ...but it is not a running process
        (locks / "LCK..ttyZ").write_bytes(f"{z.pid:10d}\n".encode())
        claim("ttyZ", "z").release()
    finally:
        z.wait()


def test_racing_claimants_of_one_stale_lock_get_exactly_one_winner(locks):
    (locks / "LCK..race").write_bytes(f"{dead_pid():10d}\n".encode())
    kids = [
        subprocess.Popen(
            [sys.executable, "-c", HOLD, "race"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
        )
        for _ in range(6)
    ]
    try:
        answers = [k.stdout.readline().split() for k in kids]
        winners = [k for k, a in zip(kids, answers, strict=True) if a == ["held"]]
        assert len(winners) == 1, answers
        busy = [a for a in answers if a[0] == "busy"]
        assert len(busy) == 5
        assert all(a[1] in (str(winners[0].pid), "None") for a in busy), answers
        assert (locks / "LCK..race").read_bytes() == f"{winners[0].pid:10d}\n".encode()
    finally:
        for k in kids:
            k.stdin.close()
            k.wait(timeout=30)
            k.stdout.close()
    assert not (locks / "LCK..race").exists()


def test_a_claim_is_released_when_garbage_collected(locks):
    c = claim("ttyGC", "gc")
    del c
    gc.collect()
    assert not (locks / "LCK..ttyGC").exists()
    claim("ttyGC", "gc").release()


def test_lock_names_of_ports(tmp_path):
    assert port_lock_name("/dev/ttyACM0") == "ttyACM0"
    assert port_lock_name("/dev/pts/3") == "pts_3"
    link = tmp_path / "usb-Arduino_Mega"  # like /dev/serial/by-id/...: the device's lock
    link.symlink_to("/dev/ttyACM0")
    assert port_lock_name(str(link)) == "ttyACM0"
    assert port_lock_name("spy:///dev/ttyUSB1?file=trace.txt") == "ttyUSB1"
    assert port_lock_name("socket://LocalHost:5000") == "net_localhost_5000"
    assert port_lock_name("rfc2217://10.0.0.2:4001") == "net_10.0.0.2_4001"
    assert port_lock_name("loop://") is None  # private to the process
    assert port_lock_name("/tmp/x y") == "tmp_x_y"
    assert claim_port("loop://") is None


def test_the_lock_dir(monkeypatch, tmp_path):
    monkeypatch.setenv(portlock.LOCK_DIR_ENV, str(tmp_path))
    assert lock_dir() == tmp_path
    monkeypatch.delenv(portlock.LOCK_DIR_ENV)
    writable = [d for d in portlock.LOCK_DIRS if os.access(d, os.W_OK)]
    if writable:  # the system's lock dir when we may write there...
        assert lock_dir() == Path(writable[0])
    monkeypatch.setattr(portlock, "LOCK_DIRS", (str(tmp_path / "absent"),))
    import tempfile

    assert lock_dir() == Path(tempfile.gettempdir())  # ...else the temp dir


def test_an_unwritable_lock_dir_is_an_input_error(monkeypatch, tmp_path):
    monkeypatch.setenv(portlock.LOCK_DIR_ENV, str(tmp_path / "no-such-dir"))
    with pytest.raises(InputError, match="cannot claim /dev/ttyACM0: cannot write the lock file"):
        claim_port("/dev/ttyACM0")


def test_flock_holder_names_the_process_holding_a_flock(tmp_path):
    f = tmp_path / "dev"
    f.write_text("")
    code = (
        "import fcntl, os, sys; fd = os.open(sys.argv[1], os.O_RDWR); "
        "fcntl.flock(fd, fcntl.LOCK_EX); print('ok', flush=True); sys.stdin.read()"
    )
    p = subprocess.Popen(
        [sys.executable, "-c", code, str(f)], stdin=subprocess.PIPE, stdout=subprocess.PIPE
    )
    try:
        assert p.stdout.readline().strip() == b"ok"
        assert flock_holder(str(f)) == p.pid
    finally:
        p.stdin.close()
        p.wait(timeout=30)
        p.stdout.close()
    assert flock_holder(str(f)) is None
    assert flock_holder(None) is None
