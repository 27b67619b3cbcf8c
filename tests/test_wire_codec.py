"""Frame codec: CRC, the documented worked example, round trips, resync, decoder fuzz."""

from __future__ import annotations

import re
from pathlib import Path

from hypothesis import given
from hypothesis import strategies as st

from armctl.wire import protocol as P
from armctl.wire.codec import Frame, FrameDecoder, crc16, encode_frame

DOC = Path(__file__).resolve().parents[1] / "docs" / "wire-protocol.md"


def test_crc_is_ccitt_false():
    assert crc16(b"123456789") == 0x29B1
    assert crc16(b"") == 0xFFFF


def _doc_hex(tag: str) -> bytes:
    text = DOC.read_text(encoding="utf-8")
    m = re.search(rf"<!-- {tag} -->\s*```\s*\n(.*?)```", text, re.S)
    assert m, f"worked example {tag} missing from {DOC}"
    return bytes.fromhex(re.sub(r"[^0-9a-fA-F]", "", m.group(1)))


def test_worked_example_in_the_doc_is_what_the_codec_produces():
    cmd = encode_frame(7, P.SET_READ, P.pack_setpoints([400, 0, 0, 800, 0, 123]))
    assert _doc_hex("example-command") == cmd
    readings = P.Readings(0x00, (398, 1, 0, 795, -2, 121), (0,) * 6)
    rep = encode_frame(7, P.SET_READ | P.REPLY_BIT, readings.pack())
    assert _doc_hex("example-reply") == rep
    (fr,) = FrameDecoder().feed(rep)
    assert P.Readings.unpack(fr.payload, 6) == readings


frames = st.builds(
    Frame,
    seq=st.integers(0, 255),
    cmd=st.integers(0, 255),
    payload=st.binary(max_size=P.MAX_PAYLOAD),
)


@given(st.lists(frames, max_size=8), st.data())
def test_round_trip_in_arbitrary_chunks(fs, data):
    stream = b"".join(f.encode() for f in fs)
    dec = FrameDecoder()
    out: list[Frame] = []
    i = 0
    while i < len(stream):
        n = data.draw(st.integers(1, 40))
        out += dec.feed(stream[i : i + n])
        i += n
    assert out == fs
    assert dec.crc_errors == 0 and dec.discarded == 0


@given(st.binary(max_size=200), frames, st.binary(max_size=50))
def test_resynchronises_after_garbage(garbage, frame, tail):
    out = FrameDecoder().feed(garbage + frame.encode() + tail)
    assert frame in out


@given(frames, st.integers(0, 1000), st.integers(1, 255))
def test_a_corrupted_byte_never_yields_a_different_frame(frame, pos, xor):
    original = frame.encode()
    wire = bytearray(original)
    pos %= len(wire)
    wire[pos] ^= xor  # a burst of <= 8 bits: CRC-16 detects every one
    out = FrameDecoder().feed(bytes(wire))
    assert frame not in out
    # only frames that were really sent (e.g. one carried inside the payload) may come out
    assert all(f.encode() in original for f in out)


def _valid_command(f: Frame, n: int = 6) -> bool:
    want = P.request_length(f.cmd, n)
    return want is not None and len(f.payload) == want


@given(st.binary(max_size=4096))
def test_decoder_fuzz_random_bytes_never_crash_nor_decode_to_a_command(data):
    dec = FrameDecoder()
    out = dec.feed(data)
    for i in range(0, len(data), 7):  # again, in pieces
        out += FrameDecoder().feed(data[i : i + 7])
    assert not any(_valid_command(f) for f in out)


@given(st.lists(st.binary(max_size=64), max_size=30))
def test_decoder_with_length_table_survives_any_chunking(chunks):
    dec = FrameDecoder(length_ok=lambda c, n: P.reply_length(c, 6) == n)
    for c in chunks:
        dec.feed(c)
    assert len(dec.buf) < P.OVERHEAD + P.MAX_PAYLOAD
