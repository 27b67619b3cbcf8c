"""The live view's server against a real LogWriter and a real WebSocket client (subprotocol
foxglove.sdk.v1): the same channels, schemas and message bytes as the log, at the log's
times; clients joining late, two clients, an abrupt disconnect; read-only; the port rule."""

from __future__ import annotations

import socket
import struct

import pytest
from _live_helpers import LiveClient, port_free

from armctl.errors import InputError
from armctl.live import parse_address, start_live
from armctl.live.address import DEFAULT
from armctl.log import topics as lt
from armctl.log.cdr import HEADER
from armctl.log.reader import open_log
from armctl.log.writer import LogSink, LogWriter

T0 = 1_700_000_000_000_000_000


@pytest.fixture
def live():
    srv = start_live(parse_address("127.0.0.1:0"))
    yield srv
    srv.stop()


def _open(tmp_path, live, name="run.mcap"):
    log = LogWriter(tmp_path / name)
    live.attach(log)
    layout = lt.pressure_measured(6)
    log.register_layout("/pressure/measured", layout, metadata={"channels": "a,b,c,d,e,f"})
    log.register("/protocol/step", "armctl.ProtocolStep")
    return log, layout.packer.pack


def _write(log, pack, i0, n):
    for i in range(i0, i0 + n):
        faults = [0] * 6
        data = pack(HEADER, i, 10 * i, 3, *[0.5 * i + c for c in range(6)], *faults, 0, True)
        log.write_encoded("/pressure/measured", data, T0 + i * 10_000_000)


def _logged(path, topic):
    return [(m.log_time_ns, m.data) for m in open_log(path).iter_raw(topic)]


def test_advertised_channels_and_frames_equal_the_log(tmp_path, live):
    log, pack = _open(tmp_path, live)
    c = LiveClient(live.port)
    assert c.until(lambda: len(c.channels) == 2)
    assert c.server_info["name"] == "armctl" and c.server_info["capabilities"] == []
    ch = c.channels["/pressure/measured"]
    stored = open_log(tmp_path / "run.mcap").raw_schema("/pressure/measured")
    assert (ch["schemaName"], ch["schemaEncoding"], ch["encoding"]) == (
        stored[0], stored[1], stored[3])
    assert ch["schema"].encode() == stored[2]
    assert c.channels["/protocol/step"]["schemaEncoding"] == "jsonschema"
    c.subscribe()
    c.drain(0.2)
    _write(log, pack, 0, 50)
    step = {"step_index": 0, "kind": "ramp", "label": "bend", "sample": 0, "n_samples": 5,
            "tags": {}}
    log.write("/protocol/step", step, T0)
    log.close({"exit_code": "0", "reason": "done"})
    assert c.until(lambda: any(s.get("id") == "exit" for s in c.statuses))
    c.close()
    assert c.frames["/pressure/measured"] == _logged(tmp_path / "run.mcap", "/pressure/measured")
    assert c.frames["/protocol/step"] == _logged(tmp_path / "run.mcap", "/protocol/step")
    texts = {s["id"]: (s["level"], s["message"]) for s in c.statuses}
    assert texts["step"] == (0, "step 0: bend (ramp, sample 0)")
    assert texts["exit"] == (0, "run ended: exit 0 (done)")


def test_late_client_two_clients_and_an_abrupt_disconnect(tmp_path, live):
    log, pack = _open(tmp_path, live)
    a, gone = LiveClient(live.port), LiveClient(live.port)
    for c in (a, gone):
        assert c.until(lambda c=c: len(c.channels) == 2)
        c.subscribe(["/pressure/measured"])
        c.drain(0.2)
    _write(log, pack, 0, 20)
    assert gone.until(lambda: len(gone.frames.get("/pressure/measured", [])) == 20)
    gone.abort()  # no closing handshake
    late = LiveClient(live.port)  # joins mid-run: advertised everything registered so far
    assert late.until(lambda: len(late.channels) == 2)
    late.subscribe(["/pressure/measured"])
    late.drain(0.2)
    _write(log, pack, 20, 30)
    log.close({"exit_code": "0", "reason": "done"})
    logged = _logged(tmp_path / "run.mcap", "/pressure/measured")
    assert len(logged) == 50  # the log lost nothing to the vanished client
    for c, want in ((a, logged), (late, logged[20:])):
        got = c.frames.setdefault("/pressure/measured", [])
        assert c.until(lambda got=got, want=want: len(got) >= len(want))
        assert c.frames["/pressure/measured"] == want
        c.close()


def test_client_publish_and_service_calls_do_nothing(tmp_path, live):
    log, pack = _open(tmp_path, live)
    c = LiveClient(live.port)
    assert c.until(lambda: len(c.channels) == 2)
    c.send_json({"op": "advertise", "channels": [
        {"id": 9, "topic": "/pressure/command", "encoding": "json", "schemaName": "x"}]})
    c.send_binary(b"\x01" + struct.pack("<I", 9) + b'{"kpa":[90,90,90,90,90,90]}')
    c.send_binary(b"\x02" + struct.pack("<III", 1, 1, 4) + b"json" + b"{}")  # service call
    c.send_json({"op": "setParameters", "parameters": [{"name": "max_kpa", "value": 500}]})
    assert c.until(lambda: len(c.statuses) >= 2, timeout=5)
    assert any("clientPublish" in s["message"] for s in c.statuses), c.statuses
    assert all(s["level"] == 2 for s in c.statuses)  # refused, as errors
    _write(log, pack, 0, 3)
    log.close({"exit_code": "0", "reason": "done"})
    c.close()
    reread = open_log(tmp_path / "run.mcap")
    assert set(reread.topics()) == {"/pressure/measured", "/protocol/step"}
    assert reread.topics()["/pressure/measured"].count == 3  # only what the run wrote


def test_port_in_use_is_input_error(live):
    with pytest.raises(InputError) as e:
        start_live(parse_address(f"127.0.0.1:{live.port}"))
    assert e.value.field == "--live" and f"port {live.port} is in use" in str(e.value)
    live.stop()
    assert port_free(live.port)  # stop() frees the port


def test_addresses():
    assert (parse_address(None).host, parse_address(None).port) == ("127.0.0.1", 8765)
    assert parse_address(DEFAULT).loopback and parse_address("9000").port == 9000
    assert parse_address("[::1]:9000").url() == "ws://[::1]:9000"
    assert parse_address("localhost:1").exposed_warning() is None
    warn = parse_address("0.0.0.0:8765").exposed_warning()
    assert warn and "anyone on that network can watch" in warn and "\n" not in warn
    for bad in ("host.example:80", "1.2.3.4:x", "1:2:3", "70000"):
        with pytest.raises(InputError):
            parse_address(bad)


def test_start_lines_say_url_and_layout(live):
    lines = live.start_lines()
    assert lines[0].startswith(f"live: ws://127.0.0.1:{live.port} ")
    assert "docs/foxglove/armctl-layout.json" in lines[1] and len(lines) == 2


def test_a_failing_sink_is_dropped_and_the_log_goes_on(tmp_path):
    class Broken:
        def on_channel(self, *a):
            pass

        def on_message(self, topic, data, t):
            raise OSError("viewer gone")

        def on_close(self, status):
            pass

    assert isinstance(Broken(), LogSink)
    log = LogWriter(tmp_path / "x.mcap")
    log.add_sink(Broken())
    log.register("/protocol/step", "armctl.ProtocolStep")
    for i in range(3):
        log.write("/protocol/step", {"step_index": i}, T0 + i)
    log.close()
    assert "viewer gone" in (log.sink_failure or "")
    assert len(_logged(tmp_path / "x.mcap", "/protocol/step")) == 3


def test_port_is_free_after_stop():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    srv = start_live(parse_address(f"127.0.0.1:{port}"))
    assert srv.port == port and not port_free(port)
    srv.stop()
    assert port_free(port)


def test_status_lines_of_warnings_and_the_exit():
    from armctl.live.status import exit_status, status_of

    warn = b'{"event":"settle_timeout","level":"warning","message":"not settled in 1 s"}'
    assert status_of("/run/event", warn) == (
        "settle_timeout: not settled in 1 s", "warning", "event:settle_timeout")
    assert status_of("/run/event", b'{"event":"start","level":"info","message":"x"}') is None
    assert status_of("/pressure/measured", b"\x00\x01\x00\x00") is None
    cam = b'{"level":3,"message":"previews dropped","name":"armctl.cameras"}'
    assert status_of("/log", cam) == (
        "armctl.cameras: previews dropped", "warning", "log:armctl.cameras")
    runner = b'{"level":4,"message":"interlock","name":"armctl.runner"}'
    assert status_of("/log", runner) is None  # the same as its /run/event message
    assert exit_status({"exit_code": "130", "reason": "SIGINT"}) == (
        "run ended: exit 130 (SIGINT)", "error", "exit")
