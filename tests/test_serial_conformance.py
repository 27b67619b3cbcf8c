"""Wire protocol v1, byte by byte over a real pty, against both boards (``board_target``):
the Python emulator and the firmware in simavr. Every command, every error code, the CRC NAK,
resynchronisation after garbage, the banner at reset and the watchdog trip."""

from __future__ import annotations

import random
import time

import pytest
from _hardware_helpers import Link, target_emulator

from armctl.wire import protocol as P
from armctl.wire.codec import FrameDecoder, encode_frame


@pytest.fixture
def link(board_target):
    with target_emulator(board_target, "--noise-kpa", "0") as emu:
        lk = Link(emu.url)
        try:
            yield lk
        finally:
            lk.close()


def sp(*kpa: float) -> bytes:
    return P.pack_setpoints([round(k * 10) for k in kpa])


def err(cmd: int, code: int, detail: int = P.DETAIL_NONE) -> bytes:
    return bytes([cmd, code, detail])


def test_banner_at_reset_then_every_command(link):
    (banner,) = link.frames(1, timeout=3.0)
    assert (banner.seq, banner.cmd) == (0, P.READY)
    ident = P.Identity.unpack(banner.payload)
    assert (ident.major, ident.minor, ident.n_channels, ident.watchdog_ms) == (1, 0, 6, 500)
    assert ident.full_scale_dkpa == (5000,) * 6 and ident.board_id
    r = link.ask(1, P.IDENTIFY)
    assert r.cmd == P.IDENTIFY | P.REPLY_BIT and r.payload == banner.payload

    st = P.Status.unpack(link.ask(2, P.STATUS, b"\x00").payload, 6)
    assert st.board_flags == P.BF_RESET | P.BF_VENTED and st.watchdog_ms == 500
    assert (st.crc_errors, st.last_error, st.channel_flags) == (0, 0, (0,) * 6)
    st = P.Status.unpack(link.ask(3, P.STATUS, b"\x01").payload, 6)
    assert st.board_flags & P.BF_RESET  # reported as it was, then cleared
    assert link.ask(4, P.HEARTBEAT).payload == bytes([P.BF_VENTED])

    r = link.ask(5, P.SET_ALL, sp(40, 0, 20, 0, 0, 12.3))
    assert (r.cmd, r.payload) == (P.SET_ALL | P.REPLY_BIT, b"\x00")
    rd = P.ReadAll.unpack(link.ask(6, P.READ).payload, 6)
    assert rd.setpoint_dkpa == (400, 0, 200, 0, 0, 123) and rd.board_flags == 0
    r = link.ask(7, P.SET_READ, sp(0, 0, 0, 80, 0, 0))
    assert r.cmd == P.SET_READ | P.REPLY_BIT and len(r.payload) == 19
    assert P.ReadAll.unpack(link.ask(8, P.READ).payload, 6).setpoint_dkpa[3] == 800
    assert link.ask(9, P.VENT_ALL).payload == bytes([P.BF_VENTED])
    assert P.ReadAll.unpack(link.ask(10, P.READ).payload, 6).setpoint_dkpa == (0,) * 6

    assert link.ask(11, P.CONFIG, (300).to_bytes(2, "little")).payload == b"\x2c\x01"
    assert P.Identity.unpack(link.ask(12, P.IDENTIFY).payload).watchdog_ms == 300
    st = P.Status.unpack(link.ask(13, P.STATUS, b"\x00").payload, 6)
    assert st.watchdog_ms == 300 and st.uptime_ms > 0 and st.board_flags == P.BF_VENTED


def test_every_error_code(link):
    link.frames(1, timeout=3.0)  # the banner
    link.ask(1, P.SET_ALL, sp(10, 10, 10, 10, 10, 10))
    assert link.ask(2, 0x42).payload == err(0x42, P.ERR_UNKNOWN_COMMAND)
    assert link.ask(3, P.SET_READ, sp(1, 2, 3)).payload == err(P.SET_READ, P.ERR_BAD_LENGTH, 12)
    assert link.ask(4, P.STATUS).payload == err(P.STATUS, P.ERR_BAD_LENGTH, 1)
    bad = link.ask(5, P.CONFIG, (19).to_bytes(2, "little"))
    assert (bad.cmd, bad.payload) == (P.ERROR, err(P.CONFIG, P.ERR_BAD_VALUE, 0))
    assert link.ask(6, P.CONFIG, (60001).to_bytes(2, "little")).payload[1] == P.ERR_BAD_VALUE
    # above full scale: the whole command is refused, never clamped, nothing changes
    r = link.ask(7, P.SET_ALL, sp(20, 20, 500.1, 20, 20, 20))
    assert (r.cmd, r.payload) == (P.ERROR, err(P.SET_ALL, P.ERR_OUT_OF_RANGE, 2))
    r = link.ask(8, P.SET_READ, sp(20, 20, 20, 20, 20, 600))
    assert r.payload == err(P.SET_READ, P.ERR_OUT_OF_RANGE, 5)
    assert P.ReadAll.unpack(link.ask(9, P.READ).payload, 6).setpoint_dkpa == (100,) * 6
    st = P.Status.unpack(link.ask(10, P.STATUS, b"\x00").payload, 6)
    assert st.last_error == P.ERR_OUT_OF_RANGE and st.crc_errors == 0
    assert link.ask(11, P.SET_ALL, sp(500, 0, 0, 0, 0, 0)).cmd == P.SET_ALL | P.REPLY_BIT


def test_crc_failures_are_nakked_and_frames_behind_garbage_found(link):
    link.frames(1, timeout=3.0)
    frame = bytearray(encode_frame(5, P.SET_ALL, sp(1, 1, 1, 1, 1, 1)))
    frame[7] ^= 0x10
    link.send(bytes(frame))
    (nak,) = link.frames(1)
    assert (nak.seq, nak.cmd, nak.payload) == (5, P.ERROR, err(P.SET_ALL, P.ERR_CRC, 0))
    # a bogus header whose frame ends inside a real one: NAK it, then find the real frame
    link.send(b"\x00\x13\xa5\x5a\x02\x11\x22" + encode_frame(9, P.HEARTBEAT))
    nak, hb = link.frames(2)
    assert (nak.seq, nak.payload) == (0x11, err(0x22, P.ERR_CRC, 0))
    assert (hb.seq, hb.cmd) == (9, P.HEARTBEAT | P.REPLY_BIT)
    st = P.Status.unpack(link.ask(10, P.STATUS, b"\x00").payload, 6)
    assert st.crc_errors == 2 and st.last_error == 0  # a NAK is not an error reply
    assert P.ReadAll.unpack(link.ask(11, P.READ).payload, 6).setpoint_dkpa == (0,) * 6


def test_random_bytes_get_only_naks_and_move_nothing(link, board_target):
    link.frames(1, timeout=3.0)
    rng = random.Random(3)
    data = bytes(rng.randrange(256) for _ in range(1500))
    data += b"".join(b"\xa5\x5a" + bytes(rng.randrange(256) for _ in range(9)) for _ in range(30))
    data += b"\x00" * 110  # the zeros complete a candidate still waiting for its bytes
    ref, expected = FrameDecoder(), []  # the codec decides which candidates get a NAK
    for i in range(0, len(data), 64):
        assert ref.feed(data[i : i + 64]) == []
        expected += ref.crc_failures
        ref.crc_failures.clear()
    link.send(data)
    time.sleep(len(data) * 10 / 115200)  # the firmware gets them at the line rate
    naks = link.drain()
    assert all(f.cmd == P.ERROR and f.payload[1] == P.ERR_CRC for f in naks)
    got = [(f.seq, f.payload[0]) for f in naks]
    assert len(expected) >= 10
    if board_target == "firmware":
        assert got == expected  # every failed candidate, in order
    else:  # the emulator NAKs at most the last 8 failures of each chunk it reads
        it = iter(expected)
        assert len(got) >= 8 and all(x in it for x in got)
    rd = P.ReadAll.unpack(link.ask(1, P.READ).payload, 6)
    assert rd.setpoint_dkpa == (0,) * 6 and rd.board_flags & P.BF_VENTED


def test_watchdog_trip_vents_refuses_setpoints_until_cleared(link):
    link.frames(1, timeout=3.0)
    assert link.ask(1, P.CONFIG, (100).to_bytes(2, "little")).payload == b"\x64\x00"
    link.ask(2, P.SET_ALL, sp(60, 60, 60, 0, 0, 0))
    time.sleep(0.3)  # the host goes quiet for 3x the timeout
    r = link.ask(3, P.SET_READ, sp(60, 0, 0, 0, 0, 0))
    assert r.payload == err(P.SET_READ, P.ERR_WATCHDOG)
    rd = P.ReadAll.unpack(link.ask(4, P.READ).payload, 6)
    assert rd.setpoint_dkpa == (0,) * 6
    assert rd.board_flags & P.BF_WATCHDOG and rd.board_flags & P.BF_VENTED
    assert link.ask(5, P.VENT_ALL).cmd == P.VENT_ALL | P.REPLY_BIT  # always accepted
    st = P.Status.unpack(link.ask(6, P.STATUS, b"\x01").payload, 6)
    assert st.board_flags & P.BF_WATCHDOG and st.last_error == P.ERR_WATCHDOG
    r = link.ask(7, P.SET_ALL, sp(10, 0, 0, 0, 0, 0))
    assert (r.cmd, r.payload) == (P.SET_ALL | P.REPLY_BIT, b"\x00")
