"""Exact-exchange tests of the itv0030 driver: every byte written and read, all pairs used."""

from __future__ import annotations

import math

import numpy as np
import pytest
from _hardware_helpers import ExpectedSerial

from armctl.errors import BackendError, CommandRejected, InputError
from armctl.hal.itv0030 import Itv0030Backend
from armctl.hal.rig import load_rig
from armctl.wire import protocol as P
from armctl.wire.codec import encode_frame

FS = (5000,) * 6
IDENT = P.Identity(1, 0, 6, 0x31304D41, 500, FS)


def f(seq: int, cmd: int, payload: bytes = b"") -> bytes:
    return encode_frame(seq, cmd, payload)


def reply(seq: int, cmd: int, payload: bytes = b"") -> bytes:
    return encode_frame(seq, cmd | P.REPLY_BIT, payload)


def status_payload(flags: int = P.BF_RESET | P.BF_VENTED) -> bytes:
    return P.Status(flags, 1234, 500, 0, 0, (0,) * 6).pack()


def handshake(first_seq: int = 1, ident: P.Identity = IDENT) -> list:
    s = first_seq
    return [
        (f(s, P.IDENTIFY), reply(s, P.IDENTIFY, ident.pack())),
        (f(s + 1, P.STATUS, b"\x01"), reply(s + 1, P.STATUS, status_payload())),
        (f(s + 2, P.VENT_ALL), reply(s + 2, P.VENT_ALL, bytes([P.BF_VENTED]))),
    ]


def readings(seq: int, mon=(398, 1, 0, 795, -2, 121), cf=(0,) * 6, flags=0) -> bytes:
    return reply(seq, P.SET_READ, P.Readings(flags, mon, cf).pack())


def make(pairs, rig=None, **opts) -> tuple[Itv0030Backend, ExpectedSerial]:
    ser = ExpectedSerial(pairs)
    opts.setdefault("heartbeat", False)
    b = Itv0030Backend(rig or load_rig(), port="loop://exact", serial_factory=ser, **opts)
    return b, ser


CMD = np.array([40.0, 0.0, 0.0, 80.0, 0.0, 12.3])


def test_open_and_one_exchange_byte_for_byte():
    # the worked example of docs/wire-protocol.md, literally
    set_read = bytes.fromhex("a5 5a 0c 07 03 90 01 00 00 00 00 20 03 00 00 7b 00 56 07")
    answer = bytes.fromhex(
        "a5 5a 13 07 83 00 8e 01 00 01 00 00 00 00 00 1b 03 00 fe ff 00 79 00 00 a7 93"
    )
    assert f(1, P.IDENTIFY) == bytes.fromhex("a5 5a 00 01 01 8c ef")
    pairs = handshake()
    b, ser = make(pairs)
    b.open()
    assert ser.kwargs["baudrate"] == 115200 and ser.kwargs["port"] == "loop://exact"
    assert b.describe()["protocol"] == "1.0" and b.describe()["board_id"] == "0x31304d41"
    b._seq = 6  # continue the example's numbering: the next request is SEQ 7
    ser.pairs.append((set_read, answer))
    r = b.exchange(CMD)
    np.testing.assert_allclose(r.measured_kpa, [39.8, 0.1, 0.0, 79.5, -0.2, 12.1])
    assert r.faults == () and r.retries == 0
    b.close()
    assert ser.closed
    ser.assert_all_used()


def test_banner_first_then_identify_again():
    # an Arduino-style board: the port opens, it resets and announces itself
    banner = encode_frame(0, P.READY, IDENT.pack())
    pairs = [(f(1, P.IDENTIFY), banner), *handshake(2)]
    b, ser = make(pairs)
    b.open()
    ser.assert_all_used()


def test_corrupted_reply_is_retried_with_a_new_sequence_number():
    good = readings(4)
    bad = bytearray(readings(4))
    bad[8] ^= 0x40  # a payload bit flipped: CRC fails
    pairs = [*handshake(), (f(4, P.SET_READ, _sp(CMD)), bytes(bad))]
    pairs.append((f(5, P.SET_READ, _sp(CMD)), readings(5)))
    b, ser = make(pairs)
    b.open()
    r = b.exchange(CMD)
    assert r.retries == 1 and b.stats["crc"] == 1
    assert good != bytes(bad)
    ser.assert_all_used()


def test_stale_reply_is_discarded():
    stale = readings(3, mon=(0,) * 6)  # a late answer to an earlier request
    pairs = [*handshake(), (f(4, P.SET_READ, _sp(CMD)), stale + readings(4))]
    b, ser = make(pairs)
    b.open()
    r = b.exchange(CMD)
    assert r.retries == 0 and b.stats["stale"] == 1
    assert r.measured_kpa[0] == pytest.approx(39.8)
    ser.assert_all_used()


def test_nak_means_retransmit_at_once():
    nak = encode_frame(4, P.ERROR, P.pack_error(P.SET_READ, P.ERR_CRC, 0))
    pairs = [
        *handshake(),
        (f(4, P.SET_READ, _sp(CMD)), nak),
        (f(5, P.SET_READ, _sp(CMD)), readings(5)),
    ]
    b, ser = make(pairs)
    b.open()
    assert b.exchange(CMD).retries == 1 and b.stats["nak"] == 1
    ser.assert_all_used()


def test_missing_replies_give_up_after_the_retry_budget():
    pairs = [*handshake()] + [(f(s, P.SET_READ, _sp(CMD)), None) for s in (4, 5, 6)]
    b, ser = make(pairs, retries=2, timeout_ms=5)
    b.open()
    with pytest.raises(BackendError, match="no valid reply to SET_READ after 3 attempts"):
        b.exchange(CMD)
    assert b.stats["timeouts"] == 3
    ser.assert_all_used()


def test_board_error_reply_is_not_retried():
    err = encode_frame(4, P.ERROR, P.pack_error(P.SET_READ, P.ERR_WATCHDOG))
    pairs = [*handshake(), (f(4, P.SET_READ, _sp(CMD)), err)]
    b, ser = make(pairs)
    b.open()
    with pytest.raises(BackendError, match="board rejected SET_READ: watchdog tripped"):
        b.exchange(CMD)
    ser.assert_all_used()


def test_out_of_range_is_rejected_before_anything_is_sent():
    b, ser = make(handshake())
    b.open()
    with pytest.raises(CommandRejected, match="never clamped"):
        b.exchange(np.array([0, 0, 0, 0, 0, 500.1]))
    with pytest.raises(CommandRejected):
        b.exchange(np.array([0, 0, -0.1, 0, 0, 0]))
    ser.assert_all_used()  # nothing was written


def test_channel_faults_and_missing_monitor(tmp_path):
    rig_file = tmp_path / "rig.yaml"
    rig_file.write_text(
        "defaults: {part: ITV0030-2BL}\nchannels:\n"
        + "  - {}\n" * 5
        + "  - {monitor: {present: false}}\n"
    )
    cf = (0, P.CF_STUCK, 0, P.CF_OVERPRESSURE | P.CF_NO_SUPPLY, 0, P.CF_NO_MONITOR)
    pairs = [*handshake(), (f(4, P.SET_READ, _sp(CMD)), readings(4, cf=cf, flags=P.BF_FAULT))]
    b, ser = make(pairs, rig=load_rig(rig_file))
    b.open()
    r = b.exchange(CMD)
    assert r.faults == ("ch2:stuck", "ch4:overpressure", "ch4:no_supply")
    assert math.isnan(r.measured_kpa[5]) and not math.isnan(r.measured_kpa[4])
    ser.assert_all_used()


def test_banner_during_a_run_is_a_board_reset():
    banner = encode_frame(0, P.READY, IDENT.pack())
    pairs = [*handshake(), (f(4, P.SET_READ, _sp(CMD)), banner)]
    b, ser = make(pairs)
    b.open()
    with pytest.raises(BackendError, match="reset during the run"):
        b.exchange(CMD)
    assert b.vent() is False  # the link is marked dead; vent reports, never raises
    ser.assert_all_used()


def test_protocol_version_and_channel_count_are_checked():
    v2 = P.Identity(2, 0, 6, 1, 500, FS)
    b, ser = make([(f(1, P.IDENTIFY), reply(1, P.IDENTIFY, v2.pack()))])
    with pytest.raises(BackendError, match="speaks wire protocol v2.0; armctl speaks v1.x"):
        b.open()
    assert ser.closed
    eight = P.Identity(1, 3, 8, 1, 500, (5000,) * 8)
    b, ser = make([(f(1, P.IDENTIFY), reply(1, P.IDENTIFY, eight.pack()))])
    with pytest.raises(InputError, match="has 8 channels, the rig file 6"):
        b.open()
    fs = P.Identity(1, 0, 6, 1, 500, (5000,) * 5 + (9000,))
    b, ser = make([(f(1, P.IDENTIFY), reply(1, P.IDENTIFY, fs.pack()))])
    with pytest.raises(InputError, match="channel 6: the board's regulator full scale is 900"):
        b.open()


def test_no_board_answers_within_the_banner_timeout():
    pairs = [(f(1, P.IDENTIFY), None)]  # one IDENTIFY per 0.25 s until the timeout
    b, ser = make(pairs, banner_timeout_s=0.1)
    with pytest.raises(BackendError, match="no board answered on loop://exact within 0.1 s"):
        b.open()
    ser.assert_all_used()


def test_watchdog_option_configures_the_board():
    pairs = handshake()
    pairs.insert(2, (f(3, P.CONFIG, (250).to_bytes(2, "little")), reply(3, P.CONFIG, b"\xfa\x00")))
    pairs[3] = (f(4, P.VENT_ALL), reply(4, P.VENT_ALL, bytes([P.BF_VENTED])))
    b, ser = make(pairs, watchdog_ms=250)
    b.open()
    assert b.describe()["watchdog_ms"] == 250
    ser.assert_all_used()


def test_vanished_port_is_a_backend_error_and_vent_never_raises():
    b, ser = make(handshake())
    b.open()
    ser.fail_read = OSError(5, "Input/output error")
    ser.pairs.append((f(4, P.SET_READ, _sp(CMD)), None))
    with pytest.raises(BackendError, match="vanished"):
        b.exchange(CMD)
    ser.fail_write = OSError(5, "Input/output error")
    assert b.vent() is False
    with pytest.raises(BackendError, match="vanished"):
        b.exchange(CMD)
    b.close()
    b.close()  # twice is fine


def test_vent_confirmed():
    pairs = [*handshake(), (f(4, P.VENT_ALL), reply(4, P.VENT_ALL, bytes([P.BF_VENTED])))]
    b, ser = make(pairs)
    b.open()
    assert b.vent() is True
    ser.assert_all_used()


def test_missing_port_is_input_error():
    with pytest.raises(InputError, match="needs --port"):
        Itv0030Backend(load_rig())
    with pytest.raises(InputError, match="does not exist"):
        Itv0030Backend(load_rig(), port="/dev/does-not-exist-armctl")


def _sp(cmd: np.ndarray) -> bytes:
    return P.pack_setpoints([round(v * 10) for v in cmd])
