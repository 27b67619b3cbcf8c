"""The damage-tolerant front-to-back read of a log: truncated, unindexed or damaged files.

:class:`StreamWalker` reads an MCAP file like mcap's ``NonSeekingReader`` (same records, same
errors at a cut) but parses Message records with one ``struct`` call and copies the data of
wanted topics only. It yields typed items (:data:`armctl.log.records.StreamItem`):
:class:`Message`, :class:`Counted` (a chunk counted from its MessageIndex record, without
decompressing it), :class:`MetadataRecord`, :class:`Attachment`; it raises at the first record
that cannot be read (a cut). With ``warn``, a damaged chunk or record is skipped and named
instead (never a traceback): every length is checked against the file before it is read.

:func:`scan` makes one pass for what a facade needs of such a file: schemas, channels,
per-channel counts and spans, metadata and attachments, and the error that stopped the read.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from armctl.log.records import (
    MAGIC,
    MESSAGE,
    REC,
    Attachment,
    Counted,
    Message,
    MetadataRecord,
    Opcode,
    StreamItem,
    attachment_of,
    chunk_body,
    decompressor,
    err,
    parse,
)

Warn = Callable[[str], None]


class StreamWalker:
    """See the module docstring. ``footer`` tells whether it got to the end of a finished
    file; ``schemas`` and ``channels`` are the records met (id -> mcap record)."""

    def __init__(
        self,
        path: Path,
        *,
        topics: set[str] | None,
        want_data: bool,
        warn: Warn | None = None,
        count: bool = False,
    ) -> None:
        self.path = path
        self.topics = topics
        self.want_data = want_data
        self.warn = warn  # None: raise at the first damaged record; else skip it and say so
        self.count = count  # count messages from the message index records where possible
        self.schemas: dict[int, Any] = {}
        self.channels: dict[int, Any] = {}
        self.footer = False
        self._names: dict[int, tuple[str, str, bool]] = {}
        self._unknown: set[int] = set()

    def _add(self, opcode: int, body: bytes) -> None:
        from mcap.exceptions import McapError  # lazy: the mcap package, only when a log is scanned

        rec = parse(opcode, body)
        if opcode == Opcode.SCHEMA:
            self.schemas[rec.id] = rec
            return
        if rec.schema_id != 0 and rec.schema_id not in self.schemas:
            if self.warn is None:
                raise McapError(f"no schema record found with id {rec.schema_id}")
            self.warn(f"channel {rec.topic!r}: its schema record is missing or damaged")
        self.channels[rec.id] = rec
        sch = self.schemas.get(rec.schema_id)
        wanted = self.topics is None or rec.topic in self.topics
        self._names[rec.id] = (rec.topic, sch.name if sch is not None else "", wanted)

    def _skip(self, what: str, pos: int, e: BaseException) -> None:
        """A damaged record: raise (no ``warn``) or skip it and say so."""
        if self.warn is None:
            raise e
        self.warn(f"{what} at offset {pos} skipped: {err(e)}")

    def _messages(self, buf: bytes, pos: int, end: int) -> Iterator[Message]:
        from mcap.exceptions import McapError  # lazy: the mcap package, only when a log is scanned

        unpack_rec, unpack_msg = REC.unpack_from, MESSAGE.unpack_from
        MSG = int(Opcode.MESSAGE)  # noqa: N806 - a plain int in the loop
        names, want_data = self._names, self.want_data
        while pos < end:
            if end - pos < 9:
                raise McapError("chunk ends inside a record header")
            opcode, length = unpack_rec(buf, pos)
            body = pos + 9
            nxt = body + length
            if nxt > end or (opcode == MSG and length < MESSAGE.size):
                raise McapError("record runs past the end of its chunk")
            if opcode == MSG:
                cid, seq, lt, pt = unpack_msg(buf, body)
                info = names.get(cid)
                if info is None:
                    if self.warn is None:
                        raise McapError(f"no channel record found with id {cid}")
                    if cid not in self._unknown:
                        self._unknown.add(cid)
                        self.warn(f"messages of channel {cid} skipped: no channel record")
                elif info[2]:
                    data = buf[body + MESSAGE.size : nxt] if want_data else b""
                    yield Message(info[0], lt, pt, seq, info[1], data, cid)
            elif opcode in (Opcode.SCHEMA, Opcode.CHANNEL):
                self._add(opcode, buf[body:nxt])
            pos = nxt

    def _chunk(
        self, f: Any, pos: int, body: bytes | None, length: int, decompress: Any
    ) -> list[Message]:
        """The messages of the chunk record at ``pos`` (its body read now if None)."""
        if body is None:
            here = f.tell()
            f.seek(pos + 9)
            body = f.read(length)
            f.seek(here)
        try:
            raw = chunk_body(body, decompress)
            return list(self._messages(raw, 0, len(raw)))
        except Exception as e:  # noqa: BLE001 - zstd, CRC or record errors: a damaged chunk
            self._skip("chunk", pos, e)
            return []

    def _index_counts(self, body: bytes) -> Counted | None:
        """What a MessageIndex record body counts, None if unusable."""
        if len(body) < 6:
            return None
        cid, alen = struct.unpack_from("<HI", body, 0)
        if alen % 16 or alen > len(body) - 6 or cid not in self._names:
            return None
        n = alen // 16
        if not n:
            return Counted(cid, 0, 0, 0)
        import numpy as np  # lazy: numpy (~0.1 s), only when a log is scanned

        times = np.frombuffer(body, "<u8", count=2 * n, offset=6)[0::2]
        return Counted(cid, n, int(times.min()), int(times.max()))

    def __iter__(self) -> Iterator[StreamItem]:
        # lazy: the mcap package, only when a log is scanned
        from mcap.exceptions import EndOfFile, InvalidMagic

        decompress = decompressor()
        size = self.path.stat().st_size
        # count mode: a chunk is counted from the MessageIndex records that follow it; it is
        # decompressed only if they are missing or unusable
        pending: _PendingChunk | None = None

        def settle(index_complete: bool) -> Iterator[StreamItem]:
            nonlocal pending
            if pending is None:
                return
            p, pending = pending, None
            if p.ok and index_complete and p.counts:
                yield from (c for c in p.counts if c.messages)
            else:
                yield from self._chunk(f, p.pos, None, p.length, decompress)

        with open(self.path, "rb") as f:
            if f.read(len(MAGIC)) != MAGIC:
                raise InvalidMagic(b"")
            pos = len(MAGIC)
            while True:
                head = f.read(9)
                if len(head) < 9:
                    yield from settle(False)
                    if not head:
                        return
                    raise EndOfFile()
                opcode, length = REC.unpack(head)
                if length > size - pos - 9:  # a cut, or a length no file here can hold
                    yield from settle(opcode != Opcode.MESSAGE_INDEX)
                    raise EndOfFile()
                if opcode != Opcode.MESSAGE_INDEX:
                    yield from settle(True)
                rec_pos = pos
                pos += 9 + length
                if opcode == Opcode.CHUNK and self.count:  # counted from its index
                    f.seek(length, 1)
                    pending = _PendingChunk(rec_pos, length)
                    continue
                body = f.read(length)
                if opcode == Opcode.MESSAGE_INDEX:
                    if pending is not None:
                        got = self._index_counts(body)
                        if got is None:
                            pending.ok = False
                        else:
                            pending.counts.append(got)
                    continue
                if opcode == Opcode.CHUNK:
                    yield from self._chunk(f, rec_pos, body, length, decompress)
                    continue
                try:
                    if opcode == Opcode.MESSAGE:  # a message outside chunks (unchunked files)
                        yield from self._messages(head + body, 0, 9 + length)
                    elif opcode in (Opcode.SCHEMA, Opcode.CHANNEL):
                        self._add(opcode, body)
                    elif opcode == Opcode.ATTACHMENT:
                        yield attachment_of(parse(opcode, body))
                    elif opcode == Opcode.METADATA:
                        rec = parse(opcode, body)
                        yield MetadataRecord(rec.name, dict(rec.metadata))
                except Exception as e:  # noqa: BLE001 - a damaged record
                    self._skip(f"record 0x{opcode:02x}", rec_pos, e)
                    continue
                if opcode == Opcode.FOOTER:
                    self.footer = True
                    return


@dataclass
class _PendingChunk:
    """A chunk record not read yet (count mode), with the counts of its message indexes."""

    pos: int
    length: int
    counts: list[Counted] = field(default_factory=list)
    ok: bool = True


@dataclass
class Scan:
    """What one front-to-back pass found (see :func:`scan`)."""

    schemas: dict[int, Any] = field(default_factory=dict)
    channels: dict[int, Any] = field(default_factory=dict)
    per_channel: dict[int, tuple[int, int | None, int | None]] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    attachments: list[Attachment] = field(default_factory=list)
    error: str | None = None

    def count(self, cid: int, n: int, first: int, last: int) -> None:
        m, a, b = self.per_channel.get(cid, (0, None, None))
        self.per_channel[cid] = (
            m + n,
            first if a is None or first < a else a,
            last if b is None or last > b else b,
        )


def scan(path: Path, warn: Warn) -> Scan:
    """One pass over the stream: schemas, channels, counts, metadata, attachments; ``error``
    says what stopped it (None if it reached the footer)."""
    out = Scan()
    walker = StreamWalker(path, topics=None, want_data=False, warn=warn, count=True)
    try:
        for item in walker:
            if isinstance(item, Message):
                out.count(item.channel_id, 1, item.log_time_ns, item.log_time_ns)
            elif isinstance(item, Counted):
                out.count(item.channel_id, item.messages, item.first_ns, item.last_ns)
            elif isinstance(item, MetadataRecord):
                out.metadata[item.name] = item.metadata
            else:
                out.attachments.append(item)
    except Exception as e:  # noqa: BLE001 - stop at the first unreadable record
        out.error = err(e)
    out.schemas = walker.schemas
    out.channels = walker.channels
    if out.error is None and not walker.footer:
        out.error = "the file ends without an MCAP footer (the writer did not finish)"
    return out
