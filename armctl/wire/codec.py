"""Frame codec of wire protocol v1: ``A5 5A | LEN | SEQ | CMD | PAYLOAD[LEN] | CRC16``.

The CRC is CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no final XOR;
check value 0x29B1 for b"123456789") over LEN, SEQ, CMD and PAYLOAD, sent little-endian.

:class:`FrameDecoder` is a byte-stream parser that resynchronises after garbage: it looks
for the sync word, checks the length (against an optional per-command table) and the CRC,
and on any failure drops one byte and searches again, so a frame hidden behind garbage or
inside a bogus frame is still found. It never raises on input bytes.
"""

from __future__ import annotations

import binascii
from collections.abc import Callable
from dataclasses import dataclass

from armctl.wire.protocol import HEADER_LEN, MAX_PAYLOAD, OVERHEAD, SYNC

_S0, _S1 = SYNC[0], SYNC[1]


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE."""
    return binascii.crc_hqx(data, 0xFFFF)


@dataclass(frozen=True, slots=True)
class Frame:
    seq: int
    cmd: int
    payload: bytes

    def encode(self) -> bytes:
        return encode_frame(self.seq, self.cmd, self.payload)


def encode_frame(seq: int, cmd: int, payload: bytes = b"") -> bytes:
    if not 0 <= seq <= 0xFF or not 0 <= cmd <= 0xFF:
        raise ValueError("seq and cmd are bytes")
    if len(payload) > MAX_PAYLOAD:
        raise ValueError(f"payload of {len(payload)} bytes exceeds {MAX_PAYLOAD}")
    body = bytes((len(payload), seq, cmd)) + payload
    c = crc16(body)
    return SYNC + body + bytes((c & 0xFF, c >> 8))


LengthCheck = Callable[[int, int], bool]  # (cmd, payload length) -> plausible?


class FrameDecoder:
    """Incremental decoder. ``feed(data)`` returns the complete, CRC-valid frames found.

    ``length_ok(cmd, n)``, if given, rejects implausible headers early (the host knows every
    reply's length), which speeds resynchronisation. Counters: ``crc_errors`` (a complete
    candidate frame failed its CRC), ``discarded`` (bytes dropped while hunting for sync).
    ``crc_failures`` holds (seq, cmd) of the latest CRC failures so the board can NAK them.
    """

    def __init__(self, length_ok: LengthCheck | None = None, max_payload: int = MAX_PAYLOAD):
        self.buf = bytearray()
        self.length_ok = length_ok
        self.max_payload = max_payload
        self.crc_errors = 0
        self.discarded = 0
        self.frames = 0
        self.crc_failures: list[tuple[int, int]] = []

    def reset(self) -> None:
        self.buf.clear()

    def feed(self, data: bytes) -> list[Frame]:
        buf = self.buf
        buf += data
        out: list[Frame] = []
        while True:
            i = buf.find(SYNC)
            if i < 0:
                # keep a trailing first sync byte: the second may come next
                keep = 1 if buf and buf[-1] == _S0 else 0
                self.discarded += len(buf) - keep
                del buf[: len(buf) - keep]
                return out
            if i:
                self.discarded += i
                del buf[:i]
            if len(buf) < HEADER_LEN:
                return out
            n, seq, cmd = buf[2], buf[3], buf[4]
            if n > self.max_payload or (self.length_ok is not None and not self.length_ok(cmd, n)):
                self.discarded += 1
                del buf[:1]
                continue
            total = OVERHEAD + n
            if len(buf) < total:
                return out
            body = bytes(buf[2 : HEADER_LEN + n])
            got = buf[total - 2] | (buf[total - 1] << 8)
            if crc16(body) != got:
                self.crc_errors += 1
                self.crc_failures.append((seq, cmd))
                del self.crc_failures[:-8]
                self.discarded += 1
                del buf[:1]
                continue
            out.append(Frame(seq, cmd, body[3:]))
            self.frames += 1
            del buf[:total]
