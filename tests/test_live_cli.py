"""``--live`` end to end: the real CLI on the fake rig, watched by real WebSocket clients
(foxglove.sdk.v1) in the test process: the bytes the log gets, clients that join mid-run or
vanish, a non-loopback bind's warning, SIGINT (safe state, exit 130, the port free again), a
port in use (exit 2, no log), and ``replay --live --no-backend``."""

from __future__ import annotations

import json
import re
import signal
import socket
import subprocess
import threading
import time

import pytest
from _live_helpers import LiveClient, port_free
from _run_helpers import PROTOCOLS, PY, ROOT, armctl, assert_safe_end

from armctl.log.reader import open_log

START = re.compile(r"^live: ws://(\S+):(\d+) ")


class Proc:
    """An armctl process whose stderr is read line by line in the background."""

    def __init__(self, *args: str) -> None:
        self.p = subprocess.Popen(
            [PY, "-m", "armctl", *args], cwd=ROOT, stdout=subprocess.PIPE,
            stderr=subprocess.PIPE, text=True,
        )
        self.err: list[str] = []
        self._t = threading.Thread(target=self._read, daemon=True)
        self._t.start()

    def _read(self) -> None:
        assert self.p.stderr is not None
        for line in self.p.stderr:
            self.err.append(line.rstrip("\n"))

    def port(self, timeout: float = 30) -> int:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for line in self.err:
                m = START.match(line)
                if m:
                    return int(m.group(2))
            assert self.p.poll() is None, f"ended early: {self.err}"
            time.sleep(0.02)
        raise AssertionError(f"no start line: {self.err}")

    def wait(self, timeout: float = 60) -> tuple[int, str]:
        out, _ = self.p.communicate(timeout=timeout)
        self._t.join(5)
        return self.p.returncode, out


def _logged(path, topic):
    return [(m.log_time_ns, m.data) for m in open_log(path).iter_raw(topic)]


def _subscribe_when_advertised(c: LiveClient) -> None:
    """Subscribe to every channel, now and as the run registers more."""
    c.auto_subscribe = True
    assert c.until(lambda: {"/pressure/measured", "/protocol/step"} <= set(c.channels))
    c.subscribe()


@pytest.fixture(scope="module")
def live_run(tmp_path_factory):
    """One demo run with fake cameras on 0.0.0.0 (a non-loopback bind) watched by a client
    subscribed to everything and a second one that vanishes mid-run without closing."""
    out = tmp_path_factory.mktemp("live") / "run.mcap"
    proc = Proc("run", str(PROTOCOLS / "demo.yaml"), "--time-scale", "0.25", "--out", str(out),
                "--cameras", "fake", "--live-at", "0.0.0.0:0", "--json")
    port = proc.port()
    a, gone = LiveClient(port), LiveClient(port)
    _subscribe_when_advertised(a)
    _subscribe_when_advertised(gone)
    assert gone.until(lambda: len(gone.frames.get("/pressure/measured", [])) >= 10)
    gone.abort()
    assert a.until(lambda: any(s.get("id") == "exit" for s in a.statuses), timeout=30)
    rc, stdout = proc.wait()
    a.close()
    return {"out": out, "rc": rc, "stdout": stdout, "err": proc.err, "port": port, "a": a}


def test_live_run_sends_the_logs_bytes_and_warns_on_a_network_bind(live_run):
    assert live_run["rc"] == 0, live_run["err"]
    res = json.loads(live_run["stdout"])  # --json's stdout stays clean
    assert res["exit_code"] == 0
    assert res["live"]["url"] == f"ws://0.0.0.0:{live_run['port']}"  # where it was served
    assert res["live"]["app_url"] and any(res["live"]["app_url"] in line
                                          for line in live_run["err"])  # as the start line
    assert_safe_end(live_run["out"], 0)  # the vanished client cost the log nothing
    err = live_run["err"]
    assert err[0].startswith("warning: --live 0.0.0.0: ") and "anyone on that network" in err[0]
    assert any("docs/foxglove/armctl-layout.json" in line for line in err)
    a = live_run["a"]
    assert a.server_info["capabilities"] == []
    got = a.frames["/pressure/measured"]
    logged = _logged(live_run["out"], "/pressure/measured")
    assert len(got) >= len(logged) // 2, (len(got), len(logged))  # joined once it started
    for topic, frames in a.frames.items():  # each topic: the log's messages from joining on
        want = _logged(live_run["out"], topic)
        assert frames == want[len(want) - len(frames):], topic
    previews = [t for t in a.frames if t.startswith("/camera/") and t.endswith("/preview")]
    assert previews, sorted(a.frames)  # the previews (at their rate), as the log got them
    assert all(json.loads(p)["format"] in ("png", "jpeg") for t in previews
               for _, p in a.frames[t])
    steps = [s for s in a.statuses if s.get("id") == "step"]
    assert steps and all(s["message"].startswith("step ") for s in steps)
    assert a.statuses[-1] == {"op": "status", "level": 0, "message": "run ended: exit 0 (done)",
                              "id": "exit"}
    assert port_free(live_run["port"], "0.0.0.0")


def test_replay_no_backend_plays_the_whole_log_to_a_viewer(live_run):
    src = live_run["out"]
    proc = Proc("replay", str(src), "--live-at", "127.0.0.1:0", "--no-backend", "--rate", "10",
                "--json")
    c = LiveClient(proc.port())
    assert c.until(lambda: len(c.channels) == len(open_log(src).topics()))
    c.subscribe()  # the playback waits for this
    assert c.until(lambda: any(s.get("id") == "exit" for s in c.statuses), timeout=30)
    rc, stdout = proc.wait()
    c.close()
    assert rc == 0, proc.err
    rep = json.loads(stdout)
    assert rep["mode"] == "live-playback" and rep["messages"] == open_log(src).message_count
    assert rep["live"]["url"] == rep["url"]
    row = next(ln for ln in (ROOT / "docs" / "json.md").read_text().splitlines()
               if ln.startswith("| `replay --live --no-backend` |"))
    keys = re.sub(r"\([^)]*\)", "", row.split("|")[2]).strip().strip("`").split(",")
    assert set(rep) == {k.strip() for k in keys}  # the shape docs/json.md gives
    for topic in open_log(src).topics():
        assert c.frames.get(topic, []) == _logged(src, topic), topic
    assert c.statuses[-1]["message"] == "run ended: exit 0 (recorded: done)"
    assert "waiting for a viewer" in " ".join(proc.err)


def test_sigint_during_a_live_run_is_safe_and_frees_the_port(tmp_path):
    out = tmp_path / "int.mcap"
    proc = Proc("run", str(PROTOCOLS / "demo.yaml"), "--out", str(out),
                "--live-at", "127.0.0.1:0")
    port = proc.port()
    c = LiveClient(port)
    _subscribe_when_advertised(c)
    assert c.until(lambda: len(c.frames.get("/pressure/measured", [])) >= 20)
    proc.p.send_signal(signal.SIGINT)
    rc, _ = proc.wait()
    assert rc == 130, proc.err
    assert_safe_end(out, 130)
    c.drain(0.2)
    assert c.statuses[-1]["message"].startswith("run ended: exit 130"), c.statuses[-1]
    assert c.closed  # the server went away with the run
    assert port_free(port)
    assert not any("Traceback" in line for line in proc.err), proc.err


def test_port_in_use_is_exit_2_before_anything(tmp_path):
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    s.listen()
    port = s.getsockname()[1]
    try:
        out = tmp_path / "runs" / "x.mcap"
        r = armctl("run", str(PROTOCOLS / "demo.yaml"), "--out", str(out),
                   "--live-at", f"127.0.0.1:{port}")
    finally:
        s.close()
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "--live-at: " in lines[0] and f"port {port} is in use" in lines[0]
    assert not out.exists() and not out.parent.exists()  # no log: nothing ran


def test_live_flags_that_cannot_apply_are_refused(tmp_path, live_run):
    r = armctl("replay", str(live_run["out"]), "--no-backend")
    assert r.returncode == 2 and "--no-backend: needs --live" in r.stderr
    r = armctl("replay", str(live_run["out"]), "--no-backend", "--live", "--out",
               str(tmp_path / "y.mcap"))
    assert r.returncode == 2 and "--out does not apply to --no-backend" in r.stderr
    assert not (tmp_path / "y.mcap").exists()


def test_goto_live_serves_its_control_topics(tmp_path):
    out = tmp_path / "goto.mcap"
    proc = Proc("goto", "10", "0", "150", "--time-scale", "0.25", "--out", str(out),
                "--live-at", "127.0.0.1:0", "--json")
    c = LiveClient(proc.port())
    _subscribe_when_advertised(c)
    assert c.until(lambda: any(s.get("id") == "exit" for s in c.statuses), timeout=60)
    rc, stdout = proc.wait()
    c.close()
    assert rc == 0 and json.loads(stdout)["ok"], proc.err
    assert json.loads(stdout)["live"]["url"].startswith("ws://127.0.0.1:")
    errors = c.frames.get("/control/error", [])
    assert errors and errors == _logged(out, "/control/error")[-len(errors):]
    assert c.statuses[-1]["message"] == "run ended: exit 0 (done)"


def test_replay_live_on_the_fake_rig_serves_the_new_log(tmp_path, live_run):
    out = tmp_path / "replayed.mcap"
    proc = Proc("replay", str(live_run["out"]), "--rate", "1", "--out", str(out),
                "--live-at", "127.0.0.1:0", "--json")
    c = LiveClient(proc.port())
    _subscribe_when_advertised(c)
    assert c.until(lambda: any(s.get("id") == "exit" for s in c.statuses), timeout=60)
    rc, stdout = proc.wait()
    c.close()
    assert rc == 0, proc.err
    assert json.loads(stdout)["live"]["url"].startswith("ws://127.0.0.1:")
    got = c.frames["/pressure/command"]
    assert got and got == _logged(out, "/pressure/command")[-len(got):]  # the new log's bytes


def test_without_foxglove_sdk_live_is_exit_2_with_the_install_hint(tmp_path):
    out = tmp_path / "x.mcap"
    code = ("import sys; sys.modules['foxglove'] = None; from armctl.cli.main import main; "
            "sys.argv = ['armctl', *sys.argv[1:]]; main()")
    r = subprocess.run([PY, "-c", code, "run", str(PROTOCOLS / "demo.yaml"), "--out", str(out),
                        "--live"], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip() == ("armctl: error: --live: needs the foxglove-sdk package: "
                                "pip install 'armctl[live]'")
    assert not out.exists()
