"""Wire protocol v1 between armctl and the regulator board: ids, codes and payload layouts.

docs/wire-protocol.md is the human specification; this module is its machine form and the
emulator (armctl.sim.board) is its executable one. All multi-byte fields little-endian.

Units on the wire: pressures are integers in 0.1 kPa ("dkPa"): setpoints ``u16``,
monitor readings ``i16`` (the monitor may read slightly below zero). They do not depend
on the board's DAC or ADC: the board converts.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

PROTOCOL_MAJOR = 1
PROTOCOL_MINOR = 0

SYNC = b"\xa5\x5a"
HEADER_LEN = 5  # sync(2) len(1) seq(1) cmd(1)
CRC_LEN = 2
OVERHEAD = HEADER_LEN + CRC_LEN
MAX_PAYLOAD = 96  # READ for 16 channels is 81 bytes
MAX_CHANNELS = 16
DKPA_PER_KPA = 10  # wire pressure unit: 0.1 kPa

# -- commands (host -> board); a success reply uses ``cmd | REPLY_BIT`` --------------------
IDENTIFY = 0x01
SET_ALL = 0x02
SET_READ = 0x03
READ = 0x04
STATUS = 0x05
VENT_ALL = 0x06
HEARTBEAT = 0x07
CONFIG = 0x08
REPLY_BIT = 0x80
ERROR = 0x7F  # error reply (also the NAK for a frame that failed its CRC)
READY = 0xC0  # unsolicited banner after reset, SEQ 0

COMMAND_NAMES = {
    IDENTIFY: "IDENTIFY",
    SET_ALL: "SET_ALL",
    SET_READ: "SET_READ",
    READ: "READ",
    STATUS: "STATUS",
    VENT_ALL: "VENT_ALL",
    HEARTBEAT: "HEARTBEAT",
    CONFIG: "CONFIG",
}

# -- error codes (ERROR payload: failed cmd u8, code u8, detail u8) -----------------------
ERR_CRC = 0x01  # frame failed its CRC (detail 0); the host retransmits at once
ERR_UNKNOWN_COMMAND = 0x02
ERR_BAD_LENGTH = 0x03  # payload length wrong for the command (detail: expected length)
ERR_OUT_OF_RANGE = 0x04  # a setpoint above the channel's range (detail: channel, 0-based)
ERR_WATCHDOG = 0x05  # watchdog tripped: setpoints refused until STATUS clear
ERR_BAD_VALUE = 0x06  # a parameter outside its range (CONFIG)
DETAIL_NONE = 0xFF

ERROR_NAMES = {
    ERR_CRC: "CRC error",
    ERR_UNKNOWN_COMMAND: "unknown command",
    ERR_BAD_LENGTH: "bad payload length",
    ERR_OUT_OF_RANGE: "setpoint out of range",
    ERR_WATCHDOG: "watchdog tripped",
    ERR_BAD_VALUE: "bad value",
}

# -- board flags (u8) ---------------------------------------------------------------------
BF_WATCHDOG = 0x01  # the watchdog tripped and vented every channel (latched)
BF_RESET = 0x02  # the board reset since the last STATUS clear (latched)
BF_FAULT = 0x04  # some channel has a fault flag now
BF_VENTED = 0x08  # every setpoint is zero

BOARD_FLAG_NAMES = {
    BF_WATCHDOG: "watchdog",
    BF_RESET: "reset",
    BF_FAULT: "fault",
    BF_VENTED: "vented",
}

# -- channel flags (u8) -------------------------------------------------------------------
CF_OVERPRESSURE = 0x01
CF_STUCK = 0x02
CF_NO_SUPPLY = 0x04
CF_NO_MONITOR = 0x80  # no monitor fitted: the reading is meaningless (reported as NaN)

CHANNEL_FLAG_NAMES = {CF_OVERPRESSURE: "overpressure", CF_STUCK: "stuck", CF_NO_SUPPLY: "no_supply"}

WATCHDOG_MIN_MS = 20
WATCHDOG_MAX_MS = 60000


# payload length = a + b * n_channels
_REQUEST_LEN = {
    IDENTIFY: (0, 0),
    SET_ALL: (0, 2),
    SET_READ: (0, 2),
    READ: (0, 0),
    STATUS: (1, 0),
    VENT_ALL: (0, 0),
    HEARTBEAT: (0, 0),
    CONFIG: (2, 0),
}
_REPLY_LEN = {
    IDENTIFY | REPLY_BIT: (10, 2),
    READY: (10, 2),
    SET_ALL | REPLY_BIT: (1, 0),
    SET_READ | REPLY_BIT: (1, 3),
    READ | REPLY_BIT: (1, 5),
    STATUS | REPLY_BIT: (11, 1),
    VENT_ALL | REPLY_BIT: (1, 0),
    HEARTBEAT | REPLY_BIT: (1, 0),
    CONFIG | REPLY_BIT: (2, 0),
    ERROR: (3, 0),
}


def request_length(cmd: int, n_channels: int) -> int | None:
    """Payload length of a command for a board with ``n_channels`` (None: unknown command)."""
    ab = _REQUEST_LEN.get(cmd)
    return None if ab is None else ab[0] + ab[1] * n_channels


def reply_length(cmd: int, n_channels: int) -> int | None:
    """Payload length of a reply id (``cmd | REPLY_BIT``, ERROR or READY)."""
    ab = _REPLY_LEN.get(cmd)
    return None if ab is None else ab[0] + ab[1] * n_channels


# -- payloads -----------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class Identity:
    major: int
    minor: int
    n_channels: int
    board_id: int
    watchdog_ms: int
    full_scale_dkpa: tuple[int, ...]

    def pack(self) -> bytes:
        head = struct.pack(
            "<BBBBIH", self.major, self.minor, self.n_channels, 0, self.board_id, self.watchdog_ms
        )
        return head + struct.pack(f"<{self.n_channels}H", *self.full_scale_dkpa)

    @classmethod
    def unpack(cls, p: bytes) -> Identity:
        major, minor, n, _r, board_id, wd = struct.unpack_from("<BBBBIH", p)
        if len(p) < 10 + 2 * n:
            raise ValueError("identify payload too short for its channel count")
        fs = struct.unpack_from(f"<{n}H", p, 10)
        return cls(major, minor, n, board_id, wd, tuple(fs))


@dataclass(frozen=True, slots=True)
class Readings:
    """SET_READ reply: board flags, then per channel monitor (i16 dkPa) and channel flags."""

    board_flags: int
    monitor_dkpa: tuple[int, ...]
    channel_flags: tuple[int, ...]

    def pack(self) -> bytes:
        n = len(self.monitor_dkpa)
        vals: list[int] = [0] * (2 * n)
        vals[0::2] = self.monitor_dkpa
        vals[1::2] = self.channel_flags
        return struct.pack("<B" + "hB" * n, self.board_flags, *vals)

    @classmethod
    def unpack(cls, p: bytes, n: int) -> Readings:
        vals = struct.unpack_from("<" + "hB" * n, p, 1)
        return cls(p[0], tuple(vals[0::2]), tuple(vals[1::2]))


@dataclass(frozen=True, slots=True)
class ReadAll:
    """READ reply: like Readings plus the setpoint (u16 dkPa) each channel holds."""

    board_flags: int
    monitor_dkpa: tuple[int, ...]
    channel_flags: tuple[int, ...]
    setpoint_dkpa: tuple[int, ...]

    def pack(self) -> bytes:
        out = bytearray([self.board_flags])
        for m, f, s in zip(self.monitor_dkpa, self.channel_flags, self.setpoint_dkpa, strict=True):
            out += struct.pack("<hBH", m, f, s)
        return bytes(out)

    @classmethod
    def unpack(cls, p: bytes, n: int) -> ReadAll:
        vals = struct.unpack_from("<" + "hBH" * n, p, 1)
        return cls(p[0], tuple(vals[0::3]), tuple(vals[1::3]), tuple(vals[2::3]))


@dataclass(frozen=True, slots=True)
class Status:
    board_flags: int
    uptime_ms: int
    watchdog_ms: int
    crc_errors: int
    last_error: int
    channel_flags: tuple[int, ...]

    def pack(self) -> bytes:
        return struct.pack(
            "<BIHHBB",
            self.board_flags,
            self.uptime_ms & 0xFFFFFFFF,
            self.watchdog_ms,
            min(self.crc_errors, 0xFFFF),
            self.last_error,
            0,
        ) + bytes(self.channel_flags)

    @classmethod
    def unpack(cls, p: bytes, n: int) -> Status:
        bf, up, wd, crc, last, _r = struct.unpack_from("<BIHHBB", p)
        return cls(bf, up, wd, crc, last, tuple(p[11 : 11 + n]))


def pack_setpoints(dkpa) -> bytes:
    return struct.pack(f"<{len(dkpa)}H", *dkpa)


def unpack_setpoints(p: bytes) -> tuple[int, ...]:
    return struct.unpack(f"<{len(p) // 2}H", p)


def pack_error(cmd: int, code: int, detail: int = DETAIL_NONE) -> bytes:
    return bytes([cmd & 0xFF, code & 0xFF, detail & 0xFF])


def describe_error(payload: bytes) -> str:
    cmd, code, detail = payload[0], payload[1], payload[2]
    name = COMMAND_NAMES.get(cmd, f"0x{cmd:02x}")
    text = ERROR_NAMES.get(code, f"error 0x{code:02x}")
    if code == ERR_OUT_OF_RANGE and detail != DETAIL_NONE:
        text += f" on channel {detail + 1}"
    elif code == ERR_BAD_LENGTH and detail != DETAIL_NONE:
        text += f" (expected {detail} bytes)"
    return f"board rejected {name}: {text}"


def board_flag_names(flags: int) -> list[str]:
    return [name for bit, name in BOARD_FLAG_NAMES.items() if flags & bit]


def channel_fault_names(channel_flags) -> tuple[str, ...]:
    out = []
    for i, f in enumerate(channel_flags):
        if f & 0x07:
            for bit, name in CHANNEL_FLAG_NAMES.items():
                if f & bit:
                    out.append(f"ch{i + 1}:{name}")
    return tuple(out)
