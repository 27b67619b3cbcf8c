"""The board's protocol logic (the emulator's core), driven frame by frame on a fake clock."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from armctl.errors import InputError
from armctl.hal.rig import load_rig
from armctl.sim.board import Board
from armctl.wire import protocol as P
from armctl.wire.codec import FrameDecoder, encode_frame


class Clock:
    def __init__(self) -> None:
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t


@pytest.fixture
def board():
    clk = Clock()
    b = Board(load_rig(), clock=clk, noise_kpa=0.0)
    b.clk = clk
    return b


def ask(board: Board, seq: int, cmd: int, payload: bytes = b""):
    out = board.receive(encode_frame(seq, cmd, payload), board.clk.t)
    (frame,) = FrameDecoder().feed(b"".join(out))
    assert frame.seq == seq
    return frame


def sp(*kpa: float) -> bytes:
    return P.pack_setpoints([round(k * 10) for k in kpa])


def test_banner_and_identify(board):
    (banner,) = FrameDecoder().feed(board.banner())
    assert (banner.cmd, banner.seq) == (P.READY, 0)
    ident = P.Identity.unpack(ask(board, 9, P.IDENTIFY).payload)
    assert (ident.major, ident.minor, ident.n_channels) == (1, 0, 6)
    assert ident.full_scale_dkpa == (5000,) * 6 and ident.watchdog_ms == 500


def test_set_read_reads_before_applying_and_tracks(board):
    r = ask(board, 1, P.SET_READ, sp(50, 0, 0, 0, 0, 80))
    assert r.cmd == P.SET_READ | P.REPLY_BIT
    first = P.Readings.unpack(r.payload, 6)
    assert max(abs(m) for m in first.monitor_dkpa) <= 2  # still vented when sampled
    for k in range(200):
        board.clk.t += 0.01
        r = ask(board, (k + 2) & 0xFF, P.SET_READ, sp(50, 0, 0, 0, 0, 80))
    rd = P.Readings.unpack(r.payload, 6)
    assert rd.monitor_dkpa[0] == pytest.approx(500, abs=20)
    assert rd.monitor_dkpa[5] == pytest.approx(800, abs=20)
    assert rd.board_flags & P.BF_RESET and not rd.board_flags & P.BF_VENTED


def test_out_of_range_rejected_whole_never_clamped(board):
    ask(board, 1, P.SET_ALL, sp(10, 10, 10, 10, 10, 10))
    r = ask(board, 2, P.SET_ALL, sp(20, 20, 500.1, 20, 20, 20))
    assert r.cmd == P.ERROR and r.payload == bytes([P.SET_ALL, P.ERR_OUT_OF_RANGE, 2])
    assert board.setpoints_dkpa == [100] * 6  # nothing changed
    rd = P.ReadAll.unpack(ask(board, 3, P.READ).payload, 6)
    assert rd.setpoint_dkpa == (100,) * 6
    r = ask(board, 4, P.SET_ALL, sp(500, 0, 0, 0, 0, 0))  # full scale itself is fine
    assert r.cmd == P.SET_ALL | P.REPLY_BIT


def test_bad_length_unknown_command_bad_value(board):
    r = ask(board, 1, P.SET_READ, sp(1, 2, 3))
    assert r.payload == bytes([P.SET_READ, P.ERR_BAD_LENGTH, 12])
    r = ask(board, 2, 0x42)
    assert r.payload == bytes([0x42, P.ERR_UNKNOWN_COMMAND, P.DETAIL_NONE])
    r = ask(board, 3, P.CONFIG, (5).to_bytes(2, "little"))
    assert r.payload == bytes([P.CONFIG, P.ERR_BAD_VALUE, 0])
    r = ask(board, 4, P.CONFIG, (200).to_bytes(2, "little"))
    assert r.payload == b"\xc8\x00" and board.watchdog_ms == 200
    st = P.Status.unpack(ask(board, 5, P.STATUS, b"\x00").payload, 6)
    assert st.last_error == P.ERR_BAD_VALUE


def test_crc_failure_is_nakked(board):
    frame = bytearray(encode_frame(5, P.SET_ALL, sp(1, 1, 1, 1, 1, 1)))
    frame[7] ^= 0x10
    (nak,) = FrameDecoder().feed(b"".join(board.receive(bytes(frame))))
    assert (nak.seq, nak.cmd) == (5, P.ERROR)
    assert nak.payload == bytes([P.SET_ALL, P.ERR_CRC, 0])
    assert board.setpoints_dkpa == [0] * 6


def test_watchdog_vents_and_refuses_setpoints_until_cleared(board):
    ask(board, 1, P.SET_ALL, sp(60, 60, 60, 0, 0, 0))
    board.clk.t += 0.4
    board.tick()
    assert board.setpoints_dkpa[0] == 600  # 400 ms < 500 ms
    board.clk.t += 0.2
    board.tick()
    assert board.setpoints_dkpa == [0] * 6 and board.tripped
    assert float(np.max(board.bank.setpoint_kpa)) == 0.0
    r = ask(board, 2, P.SET_READ, sp(60, 0, 0, 0, 0, 0))
    assert r.payload == bytes([P.SET_READ, P.ERR_WATCHDOG, P.DETAIL_NONE])
    assert ask(board, 3, P.VENT_ALL).cmd == P.VENT_ALL | P.REPLY_BIT
    st = P.Status.unpack(ask(board, 4, P.STATUS, b"\x01").payload, 6)
    assert st.board_flags & P.BF_WATCHDOG and st.board_flags & P.BF_RESET
    r = ask(board, 5, P.SET_READ, sp(60, 0, 0, 0, 0, 0))
    rd = P.Readings.unpack(r.payload, 6)
    assert not rd.board_flags & (P.BF_WATCHDOG | P.BF_RESET)


def test_heartbeat_feeds_the_watchdog(board):
    ask(board, 1, P.SET_ALL, sp(30, 0, 0, 0, 0, 0))
    for k in range(10):
        board.clk.t += 0.3
        assert ask(board, 2 + k, P.HEARTBEAT).cmd == P.HEARTBEAT | P.REPLY_BIT
        board.tick()
    assert not board.tripped and board.setpoints_dkpa[0] == 300


def test_channel_flags_from_the_monitor(board):
    board.bank.set_supply(False, 1)
    for k in range(150):
        board.clk.t += 0.01
        r = ask(board, k & 0xFF, P.SET_READ, sp(40, 40, 0, 0, 0, 0))
    rd = P.Readings.unpack(r.payload, 6)
    assert rd.channel_flags[1] == P.CF_NO_SUPPLY and rd.channel_flags[0] == 0
    assert rd.board_flags & P.BF_FAULT


def test_sixteen_channels_fit_every_frame_and_seventeen_are_refused():
    clk = Clock()
    b = Board(load_rig(None, n_channels=16), clock=clk, noise_kpa=0.0)
    b.clk = clk
    rd = P.ReadAll.unpack(ask(b, 1, P.READ).payload, 16)
    assert len(rd.setpoint_dkpa) == 16
    r = ask(b, 2, P.SET_READ, sp(*([10.0] * 16)))
    assert len(P.Readings.unpack(r.payload, 16).monitor_dkpa) == 16
    with pytest.raises(InputError, match="at most 16"):
        Board(load_rig(None, n_channels=17))


@given(st.binary(max_size=2048))
def test_random_bytes_never_move_the_board(data):
    clk = Clock()
    b = Board(load_rig(), clock=clk, noise_kpa=0.0)
    for i in range(0, len(data), 13):
        for rep in b.receive(data[i : i + 13]):
            (fr,) = FrameDecoder().feed(rep)
            assert fr.cmd == P.ERROR and fr.payload[1] == P.ERR_CRC  # only NAKs come back
    assert b.setpoints_dkpa == [0] * 6 and b.frames_handled == 0
    assert not b.armed  # no valid frame: the watchdog was never even armed
