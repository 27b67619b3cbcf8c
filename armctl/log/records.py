"""MCAP records as armctl's reader sees them: the magic, the opcodes (``mcap.opcode``), the
fixed record headers as ``struct`` formats, one record's body read with every length checked,
a chunk's records decompressed and CRC-checked, and the typed items the readers yield.

The record classes themselves (Schema, Channel, Metadata, Attachment, ChunkIndex, ...) are
``mcap.records``'s; this module adds only what the package has no fast or damage-tolerant form
of: the opcodes without importing the package (:class:`Opcode`), reading one record at an
offset (:func:`read_record`) and a chunk body
(:func:`chunk_body`) without trusting any length the file claims.
"""

from __future__ import annotations

import contextlib
import io
import mmap
import struct
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Any, NamedTuple

import orjson

from armctl.log.crc import crc32

MAGIC = b"\x89MCAP0\r\n"  # the file's first and last 8 bytes (the one definition in armctl)
MAX_CHUNK_BYTES = 256 * 1024 * 1024  # largest uncompressed chunk accepted (armctl writes 1 MiB)

REC = struct.Struct("<BQ")  # every record: opcode, record length
MESSAGE = struct.Struct("<HIQQ")  # Message body: channel, sequence, log time, publish time
MESSAGE_HEAD = 9 + MESSAGE.size  # a Message record's bytes before its data (31)
MESSAGE_INDEX_HEAD = struct.Struct("<BQHI")  # opcode, record length, channel, array bytes
CHUNK_INDEX = struct.Struct("<QQQQI")  # start, end time; chunk offset, length; offsets size


class Opcode(IntEnum):
    """The record opcodes, as ``mcap.opcode.Opcode`` has them (a test checks they agree):
    defined here so that opening a log does not import the mcap package."""

    HEADER = 0x01
    FOOTER = 0x02
    SCHEMA = 0x03
    CHANNEL = 0x04
    MESSAGE = 0x05
    CHUNK = 0x06
    MESSAGE_INDEX = 0x07
    CHUNK_INDEX = 0x08
    ATTACHMENT = 0x09
    ATTACHMENT_INDEX = 0x0A
    STATISTICS = 0x0B
    METADATA = 0x0C
    METADATA_INDEX = 0x0D
    SUMMARY_OFFSET = 0x0E
    DATA_END = 0x0F


# ----------------------------------------------------------------- what readers yield
@dataclass
class TopicInfo:
    topic: str
    schema_name: str
    schema_encoding: str
    message_encoding: str
    channel_id: int
    metadata: dict[str, str] = field(default_factory=dict)
    count: int = 0
    first_ns: int | None = None
    last_ns: int | None = None

    @property
    def rate_hz(self) -> float | None:
        if self.count < 2 or self.first_ns is None or self.last_ns is None:
            return None
        span = (self.last_ns - self.first_ns) / 1e9
        return (self.count - 1) / span if span > 0 else None


@dataclass
class Attachment:
    name: str
    media_type: str
    log_time_ns: int
    create_time_ns: int
    size: int
    data: bytes | None = None  # None in attachment_index()

    def text(self) -> str:
        return (self.data or b"").decode("utf-8", errors="replace")


class Message(NamedTuple):
    """One message as stored (undecoded)."""

    topic: str
    log_time_ns: int
    publish_time_ns: int
    sequence: int
    schema_name: str
    data: bytes
    channel_id: int = 0

    def decode(self) -> Any:
        return orjson.loads(self.data)


class Counted(NamedTuple):
    """A chunk's messages of one channel counted from its MessageIndex record (not read)."""

    channel_id: int
    messages: int
    first_ns: int
    last_ns: int


class MetadataRecord(NamedTuple):
    name: str
    metadata: dict[str, str]


StreamItem = Message | Counted | MetadataRecord | Attachment


def attachment_of(rec: Any) -> Attachment:
    """An ``mcap.records.Attachment`` as armctl's :class:`Attachment`."""
    data = bytes(rec.data)
    return Attachment(rec.name, rec.media_type, rec.log_time, rec.create_time, len(data), data)


def err(e: BaseException) -> str:
    """An exception as one line for ``Log.error`` and the warnings."""
    text = str(e)
    if type(e).__name__ == "EndOfFile":
        text = text or "the file ends inside a record (the writer did not finish)"
    return f"{type(e).__name__}: {text}" if text else type(e).__name__


# ----------------------------------------------------------------- reading records
@contextlib.contextmanager
def mapped(f: Any) -> Iterator[Any]:
    """The file memory-mapped (seek and read as a file), or the file itself where it cannot
    be mapped (empty, a pipe): many small seeks and reads then cost no system call."""
    try:
        m = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
    except (OSError, ValueError, AttributeError, io.UnsupportedOperation):
        yield f
        return
    try:
        yield m
    finally:
        m.close()


def read_record(f: Any, offset: int, length: int, size: int, opcode: int) -> bytes:
    """The body of the record at ``offset`` whose full length (with its 9-byte header) is
    ``length``, checked against the file ``size`` before reading (ValueError if damaged)."""
    if offset < 0 or length < 9 or offset + length > size:
        raise ValueError(f"record at offset {offset} claims bytes past the end of the file")
    f.seek(offset)
    op, n = REC.unpack(f.read(9))
    if op != opcode or n != length - 9:
        raise ValueError(f"no record of kind 0x{opcode:02x} at offset {offset}")
    body = f.read(n)
    if len(body) != n:
        raise ValueError(f"record at offset {offset} is cut short")
    return body


def chunk_body(body: bytes | memoryview, decompress: Any) -> bytes:
    """Decompressed records of a Chunk record body: every length checked against the record
    before use, the size bounded, the CRC verified (ValueError if damaged)."""
    if len(body) < 40:
        raise ValueError("chunk record too short")
    _, _, usize, crc, clen = struct.unpack_from("<QQQII", body, 0)
    at = 32 + clen
    if at + 8 > len(body):
        raise ValueError("chunk header runs past its record")
    compression = bytes(body[32:at]).decode("ascii", errors="replace")
    (rlen,) = struct.unpack_from("<Q", body, at)
    if rlen > len(body) - at - 8:
        raise ValueError("chunk data length claims more than its record holds")
    if usize > MAX_CHUNK_BYTES:
        raise ValueError(f"chunk claims {usize} uncompressed bytes (limit {MAX_CHUNK_BYTES})")
    raw = decompress(compression, body[at + 8 : at + 8 + rlen], usize)
    if len(raw) != usize:
        raise ValueError("chunk decompressed to the wrong size")
    if crc and crc32(raw) != crc:
        raise ValueError("chunk CRC mismatch")
    return raw


def read_chunk(
    f: Any, ci: Any, size: int, decompress: Any, warn: Callable[[str], None] | None
) -> bytes | None:
    """The decompressed records of the chunk that ChunkIndex ``ci`` points at in ``f``
    (``size`` bytes): :func:`read_record` and :func:`chunk_body`; a damaged chunk is None,
    reported through ``warn`` (raised when ``warn`` is None)."""
    try:
        record = read_record(f, ci.chunk_start_offset, ci.chunk_length, size, Opcode.CHUNK)
        return chunk_body(record, decompress)
    except Exception as e:  # noqa: BLE001 - a damaged chunk: skip it, say so
        if warn is None:
            raise
        warn(f"chunk at offset {ci.chunk_start_offset} skipped: {err(e)}")
        return None


def decompressor() -> Any:
    """``decompress(compression, data, size)`` for chunk bodies: "" and zstd (a zstd frame
    that claims another size than its chunk is refused before anything is allocated)."""
    import zstandard  # lazy: zstandard, only for compressed chunks

    zstd = zstandard.ZstdDecompressor()

    def decompress(compression: str, data: bytes, size: int) -> bytes:
        if compression == "":
            return bytes(data)
        if compression == "zstd":
            claimed = zstandard.get_frame_parameters(data).content_size
            if claimed != zstandard.CONTENTSIZE_UNKNOWN and claimed != size:
                raise ValueError(f"zstd frame claims {claimed} bytes, the chunk {size}")
            return zstd.decompress(data, max_output_size=size)
        if compression == "lz4":  # pragma: no cover - not written by armctl
            import lz4.frame  # type: ignore[import-not-found]

            return lz4.frame.decompress(data)
        raise ValueError(f"unsupported chunk compression {compression!r}")

    return decompress


def parse(opcode: int, body: bytes) -> Any:
    """A Header, Schema, Channel, Attachment or Metadata record body as ``mcap.records``
    reads it."""
    # lazy: the mcap package, only for records it parses
    from mcap.data_stream import ReadDataStream
    from mcap.records import Attachment as RAttachment
    from mcap.records import Channel, Header, Metadata, Schema

    classes: dict[int, Any] = {
        Opcode.HEADER: Header,
        Opcode.SCHEMA: Schema,
        Opcode.CHANNEL: Channel,
        Opcode.ATTACHMENT: RAttachment,
        Opcode.METADATA: Metadata,
    }
    return classes[opcode].read(ReadDataStream(io.BytesIO(body)))


def read_header(f: Any, size: int) -> Any:
    """The Header record right after the magic of the file ``f`` (``size`` bytes), as
    ``mcap.records.Header`` (``profile``, ``library``); ValueError (or mcap's own error on
    garbage inside it) when the file is cut or damaged there. The magic is the caller's
    to check."""
    f.seek(len(MAGIC))
    head = f.read(REC.size)
    if len(head) != REC.size:
        raise ValueError("the file ends inside its header")
    _, n = REC.unpack(head)
    return parse(Opcode.HEADER, read_record(f, len(MAGIC), REC.size + n, size, Opcode.HEADER))
