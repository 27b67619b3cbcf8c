"""A small chunked MCAP writer with a fast message path.

Why not ``mcap.writer.Writer``: its ``add_message`` costs ~17 us per message on the lab
machines (a dataclass, seven record-builder calls and statistics per message), which alone
caps a log below the 50,000 msg/s target. Here a message is one ``struct.pack`` appended to
the open chunk's buffer plus two list appends; everything else (header, schemas, channels,
chunks, message indexes, attachments, metadata, statistics, summary, footer) is serialised
by the ``mcap`` package's own record classes, so the file layout is the package's. Files are
checked by mcap's reader (CRCs validated) and by the npm ``@mcap/core`` reader in the tests.

Layout: magic, Header, then in the data section Schema/Channel records as they are registered
(outside chunks, so a crash never loses them), zstd Chunks (one channel per chunk, so
a reader decompresses only the topics it reads; :meth:`McapFileWriter.add_chunk_group` writes
one of several, for a short log's quiet topics) each followed by its MessageIndex records,
Attachment and Metadata records; DataEnd; the summary (schemas, channels, statistics,
chunk/attachment/metadata indexes, summary offsets); Footer; magic.
Not thread-safe: :class:`armctl.log.writer.LogWriter` holds the lock.
"""

from __future__ import annotations

import contextlib
import os
import struct
import threading
import zlib
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from typing import IO, Any

from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

from armctl.log.crc import crc32
from armctl.log.records import MAGIC
from armctl.log.records import MESSAGE_INDEX_HEAD as _MSG_INDEX_HEAD

_MSG_HEAD = struct.Struct("<BQHIQQ")  # opcode, record length, channel, sequence, log, publish
_MSG_FIXED = 2 + 4 + 8 + 8
_MSG_DTYPE = [
    ("op", "u1"),
    ("len", "<u8"),
    ("ch", "<u2"),
    ("seq", "<u4"),
    ("log", "<u8"),
    ("pub", "<u8"),
]  # _MSG_HEAD as a packed numpy record
# Chunk: opcode, record length, start, end, uncompressed size, crc, compression name length
_CHUNK_HEAD = struct.Struct("<BQQQQII")


_WRITEBACK_BYTES = 64 * 1024 * 1024  # background writers start a writeback this often


def _datasync(fd: int) -> None:
    with contextlib.suppress(OSError):  # only a head start: the final fsync still decides
        (getattr(os, "fdatasync", None) or os.fsync)(fd)


def message_headers(channel_id: int, sequences: Any, log_times: Any, sizes: Any) -> list[bytes]:
    """The Message record header of each of n messages (publish time = log time) of
    ``sizes`` bytes, built with numpy for all at once."""
    import numpy as np  # lazy: numpy (~0.1 s); import armctl.log.mcap_file needs none

    sizes = np.asarray(sizes, dtype=np.int64)
    n = len(sizes)
    heads = np.zeros(n, _MSG_DTYPE)
    heads["op"] = 5
    heads["len"] = _MSG_FIXED + sizes
    heads["ch"] = channel_id
    heads["seq"] = np.asarray(sequences, dtype=np.int64) & 0xFFFFFFFF
    heads["log"] = log_times
    heads["pub"] = heads["log"]
    hb, h = heads.tobytes(), _MSG_HEAD.size
    return [hb[i : i + h] for i in range(0, h * n, h)]


def _record_bytes(record: Any) -> bytes:
    rb = RecordBuilder()
    record.write(rb)
    return rb.end()


class _OpenChunk:
    """The open chunk of one channel: its records and their message index. Single messages
    go to ``tail``; bulk records stay the caller's buffers (``pieces``) until compression
    (joined then, if there are several). Log times and offsets: Python ints from single
    messages, numpy arrays from bulk ones, in order."""

    __slots__ = ("tail", "pieces", "size", "times", "offsets", "parts")

    def __init__(self) -> None:
        self.tail = bytearray()
        self.pieces: list[Any] = []
        self.size = 0  # bytes of records in the chunk
        self.times: list[int] = []
        self.offsets: list[int] = []
        self.parts: list[tuple[Any, Any]] = []

    def add(self, record_head: bytes, data: bytes, log_time: int) -> None:
        self.times.append(log_time)
        self.offsets.append(self.size)
        self.tail += record_head
        self.tail += data
        self.size += len(record_head) + len(data)

    def add_bulk(self, body: Any, times: Any, offsets: Any) -> None:
        """Records ``body`` (kept as it is) with their log times and offsets in ``body``."""
        import numpy as np  # lazy: numpy (~0.1 s); import armctl.log.mcap_file needs none

        if self.times:
            self.parts.append((np.array(self.times, np.int64), np.array(self.offsets, np.int64)))
            self.times, self.offsets = [], []
        if self.tail:
            self.pieces.append(self.tail)
            self.tail = bytearray()
        self.parts.append((times, offsets + self.size))
        self.pieces.append(body)
        self.size += len(body)

    def take(self) -> tuple[list[Any], int, Any]:
        """(record pieces, their size, message index as (k, 2) uint64 log time, offset); the
        chunk is emptied."""
        import numpy as np  # lazy: numpy (~0.1 s); import armctl.log.mcap_file needs none

        parts = self.parts
        if self.times or not parts:
            parts = [*parts, (np.array(self.times, np.int64), np.array(self.offsets, np.int64))]
        index = np.empty((sum(len(t) for t, _ in parts), 2), dtype="<u8")
        at = 0
        for t, o in parts:
            index[at : at + len(t), 0] = t
            index[at : at + len(t), 1] = o
            at += len(t)
        pieces = [*self.pieces, self.tail] if self.tail else self.pieces
        size = self.size
        self.tail, self.pieces, self.size = bytearray(), [], 0
        self.times, self.offsets, self.parts = [], [], []
        return pieces, size, index


class McapFileWriter:
    def __init__(
        self,
        stream: IO[bytes],
        *,
        profile: str,
        library: str,
        chunk_size: int = 1024 * 1024,
        compression: str = "zstd",
        background: bool = False,
    ) -> None:
        """``background``: chunks are compressed by two worker threads while the caller
        goes on (bulk writers); records other than chunks wait for the chunks before them."""
        if compression not in ("zstd", ""):
            raise ValueError("compression must be 'zstd' or ''")
        if compression == "zstd":
            import zstandard  # lazy: zstandard, only when chunks are compressed

            self._zstd = zstandard
            # level 1 (half the time of 3, about the same size on these JSON chunks) with a
            # 1024-entry hash table: 10 % faster again, no bigger, on 1 MB prediction chunks
            self._params = zstandard.ZstdCompressionParameters.from_level(1, hash_log=10)
        self._local = threading.local()  # a ZstdCompressor is not thread-safe: one per thread
        self._stream = stream
        self._compression = compression
        self._chunk_size = chunk_size
        self._pos = 0
        self._schemas: dict[int, Schema] = {}
        self._channels: dict[int, Channel] = {}
        self._open: dict[int, _OpenChunk] = {}
        # the summary's ChunkIndex records, serialised as each chunk is written (~100 bytes a
        # chunk instead of ~300 as objects: a run at 1 kHz closes ~13 chunks a second)
        self._chunk_index_records = bytearray()
        self._chunk_count = 0
        self._attachment_indexes: list[AttachmentIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._counts: dict[int, int] = {}
        self._message_count = 0
        self._start: int | None = None
        self._end: int | None = None
        self._finished = False
        self._pending: deque[tuple[int, int, Any, Any]] = deque()  # cid, size, index, job
        self._synced = 0  # file position of the last writeback
        self._max_pending = 6  # chunks in flight (2 workers: both cores when free)
        self._pool: ThreadPoolExecutor | None = None
        if background:
            self._pool = ThreadPoolExecutor(2, thread_name_prefix="armctl-mcap-compress")
        self._emit(MAGIC)
        self._emit(_record_bytes(Header(profile=profile, library=library)))

    @property
    def chunk_size(self) -> int:
        return self._chunk_size

    @property
    def compression(self) -> str:
        """``zstd`` (where it makes a chunk smaller) or ``""`` (none)."""
        return self._compression

    # ------------------------------------------------------------------ data section
    def _emit(self, data: bytes | bytearray | memoryview) -> None:
        self._stream.write(data)
        self._pos += len(data)

    def add_schema(self, name: str, encoding: str, data: bytes) -> int:
        self.drain()
        sid = len(self._schemas) + 1
        schema = Schema(id=sid, name=name, encoding=encoding, data=data)
        self._schemas[sid] = schema
        self._emit(_record_bytes(schema))
        return sid

    def add_channel(
        self, topic: str, message_encoding: str, schema_id: int, metadata: dict[str, str]
    ) -> int:
        self.drain()
        cid = len(self._channels) + 1
        if cid > 0xFFFF:
            raise ValueError("too many channels")
        channel = Channel(
            id=cid,
            topic=topic,
            message_encoding=message_encoding,
            metadata=dict(metadata),
            schema_id=schema_id,
        )
        self._channels[cid] = channel
        self._open[cid] = _OpenChunk()
        self._counts[cid] = 0
        self._emit(_record_bytes(channel))
        return cid

    def add_message(
        self, channel_id: int, sequence: int, log_time: int, publish_time: int, data: bytes
    ) -> None:
        """Append one message to its channel's open chunk. When that chunk exceeds chunk_size
        every open chunk is closed, so a cut file loses about the same span of every topic."""
        buf = self._open[channel_id]
        head = _MSG_HEAD.pack(
            5, _MSG_FIXED + len(data), channel_id, sequence & 0xFFFFFFFF, log_time, publish_time
        )
        buf.add(head, data, log_time)
        if buf.size >= self._chunk_size:
            self.close_chunk()

    def add_messages(
        self, channel_id: int, first_sequence: int, log_times: list[int], data: list[bytes]
    ) -> None:
        """Append many messages of one channel (publish time = log time, sequence numbers
        from ``first_sequence``) to its open chunk, the record headers assembled with numpy
        for all of them at once; the records are those :meth:`add_message` writes. Then
        every open chunk is closed if this one exceeds chunk_size."""
        import numpy as np  # lazy: numpy (~0.1 s); import armctl.log.mcap_file needs none

        n = len(data)
        if not n:
            return
        sizes = np.fromiter(map(len, data), np.int64, n)
        seq = first_sequence + np.arange(n, dtype=np.int64)
        parts = [b""] * (2 * n)  # header, message, header, message, ...
        parts[0::2] = message_headers(channel_id, seq, log_times, sizes)
        parts[1::2] = data
        rec = sizes + _MSG_HEAD.size
        offsets = np.zeros(n + 1, dtype=np.int64)
        np.cumsum(rec, out=offsets[1:])
        self.add_records(channel_id, b"".join(parts), offsets, log_times)

    def add_records(
        self, channel_id: int, body: Any, offsets: Any, log_times: Any, *, alone: bool = False
    ) -> None:
        """Append Message records already framed (``body``: n records one after another,
        ``offsets`` their n + 1 offsets in it, ``log_times`` theirs) to the channel's open
        chunk; then every open chunk is closed if this one exceeds chunk_size. ``alone``: the
        caller closes the chunk (:meth:`close_channel`; a finished log being re-chunked, see
        :mod:`armctl.log.compact`)."""
        import numpy as np  # lazy: numpy (~0.1 s); import armctl.log.mcap_file needs none

        buf = self._open[channel_id]
        buf.add_bulk(body, np.asarray(log_times, np.int64), np.asarray(offsets[:-1]))
        if not alone and buf.size >= self._chunk_size:
            self.close_chunk()

    def close_channel(self, channel_id: int) -> None:
        """Compress and write this channel's open chunk alone (no-op when empty)."""
        buf = self._open[channel_id]
        if buf.size:
            self._close(channel_id, buf)

    def add_record_groups(self, groups: list[tuple[int, Any, Any, Any, Any]], n_rows: int) -> None:
        """Message records already framed, of several channels, for rows 0 .. n_rows - 1 (a
        batch of samples): per channel ``(id, body, offsets (m + 1), log times (m), rows
        (m, ascending): each record's row)``. All open chunks close together at the first
        row where one of them reaches chunk_size, as with :meth:`add_message`, so that every
        chunk holds one slice of its channel's body (compressed in one piece)."""
        import numpy as np  # lazy: numpy (~0.1 s); import armctl.log.mcap_file needs none

        bounds = np.arange(n_rows + 1)
        cuts = []  # per group: its first record at each row (n_rows + 1), their offsets
        for _, _, offsets, _, rows in groups:
            at = np.searchsorted(np.asarray(rows), bounds)
            cuts.append((at, np.asarray(offsets)[at]))
        start = 0
        while start < n_rows:
            cut = n_rows
            for (cid, *_), (_, edge) in zip(groups, cuts, strict=True):
                need = self._chunk_size - self._open[cid].size + int(edge[start])
                cut = min(cut, max(start + 1, int(np.searchsorted(edge, need))))
            for (cid, body, offsets, times, _), (at, edge) in zip(groups, cuts, strict=True):
                i, j = int(at[start]), int(at[cut])
                if j > i:
                    a = int(edge[start])
                    piece = memoryview(body)[a : int(edge[cut])]
                    o = np.asarray(offsets[i:j], np.int64) - a
                    self._open[cid].add_bulk(piece, np.asarray(times[i:j], np.int64), o)
            if any(self._open[cid].size >= self._chunk_size for cid, *_ in groups):
                self.close_chunk()
            start = cut

    @property
    def chunk_pending(self) -> bool:
        return any(b.size for b in self._open.values())

    def close_chunk(self) -> None:
        """Compress and write every open chunk and its message index (no-op when empty)."""
        for cid, buf in self._open.items():
            if buf.size:
                self._close(cid, buf)

    def _close(self, cid: int, buf: _OpenChunk) -> None:
        """One channel per chunk: a reader decompresses only the topics it asks for."""
        pieces, size, index = buf.take()
        if self._pool is None:
            self._emit_chunk({cid: index}, size, self._pack(pieces))
            return
        # zstd and crc32 release the GIL: the caller goes on encoding meanwhile
        self._pending.append((cid, size, index, self._pool.submit(self._pack, pieces)))
        while self._pending and (
            self._pending[0][3].done() or len(self._pending) > self._max_pending
        ):
            self._emit_pending()

    def _pack(self, pieces: list[Any]) -> tuple[Any, int, str]:
        """(stored bytes, crc32 of the records, compression) of a chunk's records, given in
        pieces. A chunk zstd does not make smaller is stored uncompressed (compression "")."""
        # one piece: zstd's one-shot path (streaming pieces costs 15 % more than a copy)
        data = pieces[0] if len(pieces) == 1 else b"".join(pieces)
        crc = crc32(data)
        if self._compression != "zstd":
            return data, crc, ""
        comp = getattr(self._local, "zstd", None)
        if comp is None:
            comp = self._local.zstd = self._zstd.ZstdCompressor(compression_params=self._params)
        packed = comp.compress(data)
        if len(packed) >= len(data):
            return data, crc, ""
        return packed, crc, "zstd"

    def add_chunk_group(self, parts: list[tuple[int, Any, Any, Any]]) -> None:
        """One chunk holding the Message records of several channels (a finished short log's
        quiet topics, :mod:`armctl.log.compact`), each channel with its MessageIndex record:
        ``parts`` ``(channel id, body, offsets (n + 1), log times (n))``, records already
        framed (a channel may have several parts). The records are laid out in order of log
        time (ties: the order of ``parts``, then of the records)."""
        import numpy as np  # lazy: numpy (~0.1 s); import armctl.log.mcap_file needs none

        self.drain()
        recs = []  # (log time, part, record): every record of every channel
        for j, (_, body, offsets, times) in enumerate(parts):
            view = memoryview(body)
            offs = np.asarray(offsets, np.int64).tolist()
            recs += [
                (int(t), j, view[a:b])
                for t, a, b in zip(np.asarray(times).tolist(), offs[:-1], offs[1:], strict=True)
            ]
        recs.sort(key=lambda r: (r[0], r[1]))  # stable: a channel's records stay in order
        data = bytearray()
        at: dict[int, list[tuple[int, int]]] = {cid: [] for cid, *_ in parts}
        for t, j, rec in recs:
            at[parts[j][0]].append((t, len(data)))
            data += rec
        packed = self._pack([bytes(data)])
        indexes = {cid: np.array(pairs, dtype="<u8").reshape(-1, 2) for cid, pairs in at.items()}
        self._emit_chunk(indexes, len(data), packed)

    def _emit_pending(self) -> None:
        cid, size, index, fut = self._pending.popleft()
        self._emit_chunk({cid: index}, size, fut.result())

    def _writeback(self) -> None:
        """Start writing what is in the file to the disk (fdatasync in a worker), so that
        the final fsync of a big bulk-written log has little left to do."""
        self._synced = self._pos
        try:
            fd = self._stream.fileno()
            self._stream.flush()
        except (AttributeError, OSError, ValueError):  # not a file (tests: BytesIO)
            return
        assert self._pool is not None
        self._pool.submit(_datasync, fd)

    def drain(self) -> None:
        """Write every chunk still being compressed (in order); other records follow them."""
        while self._pending:
            self._emit_pending()

    def _emit_chunk(
        self, indexes: dict[int, Any], size: int, packed: tuple[Any, int, str]
    ) -> None:
        """The Chunk record (its header packed here, the data written as it is) and the
        MessageIndex record of each of its channels (``indexes``: channel id -> (k, 2)
        uint64 log time, offset; one channel but in a finished short log's quiet chunk)."""
        data, crc, compression = packed
        start = min(int(ix[:, 0].min()) for ix in indexes.values())
        end = max(int(ix[:, 0].max()) for ix in indexes.values())
        comp = compression.encode()
        head = _CHUNK_HEAD.pack(
            0x06, 8 + 8 + 8 + 4 + 4 + len(comp) + 8 + len(data), start, end, size, crc,
            len(comp),
        ) + comp + struct.pack("<Q", len(data))  # fmt: skip
        chunk_start = self._pos
        chunk_length = len(head) + len(data)
        self._emit(head)
        self._emit(data)
        index_offsets, index_length, n = {}, 0, 0
        for cid, index in indexes.items():
            k = len(index)
            rec = _MSG_INDEX_HEAD.pack(7, 2 + 4 + 16 * k, cid, 16 * k) + index.tobytes()
            index_offsets[cid] = self._pos
            index_length += len(rec)
            self._counts[cid] += k
            n += k
            self._emit(rec)
        if self._pool is not None and self._pos - self._synced >= _WRITEBACK_BYTES:
            self._writeback()
        self._add_chunk_index(
            ChunkIndex(
                message_start_time=start,
                message_end_time=end,
                chunk_start_offset=chunk_start,
                chunk_length=chunk_length,
                message_index_offsets=index_offsets,
                message_index_length=index_length,
                compression=compression,
                compressed_size=len(data),
                uncompressed_size=size,
            )
        )
        self._message_count += n
        self._start = start if self._start is None else min(self._start, start)
        self._end = end if self._end is None else max(self._end, end)

    def add_attachment(
        self, create_time: int, log_time: int, name: str, media_type: str, data: bytes
    ) -> None:
        self.drain()
        rec = _record_bytes(
            Attachment(
                create_time=create_time,
                log_time=log_time,
                name=name,
                media_type=media_type,
                data=data,
            )
        )
        self._attachment_indexes.append(
            AttachmentIndex(
                offset=self._pos,
                length=len(rec),
                log_time=log_time,
                create_time=create_time,
                data_size=len(data),
                name=name,
                media_type=media_type,
            )
        )
        self._emit(rec)

    def add_metadata(self, name: str, metadata: dict[str, str]) -> None:
        self.drain()
        rec = _record_bytes(Metadata(name=name, metadata=dict(metadata)))
        self._metadata_indexes.append(MetadataIndex(offset=self._pos, length=len(rec), name=name))
        self._emit(rec)

    def copy_chunk(self, chunk_record: bytes, index_record: bytes, ci: Any, cid: int) -> None:
        """Append a one-channel chunk read verbatim from another file (its Chunk record and
        its MessageIndex record, bytes as stored) for channel ``cid`` of this file, which
        must be the id the chunk's messages carry."""
        self.drain()
        (k,) = struct.unpack_from("<I", index_record, 1 + 8 + 2)
        n = k // 16
        chunk_start = self._pos
        self._emit(chunk_record)
        index_start = self._pos
        self._emit(index_record)
        self._add_chunk_index(
            ChunkIndex(
                message_start_time=ci.message_start_time,
                message_end_time=ci.message_end_time,
                chunk_start_offset=chunk_start,
                chunk_length=len(chunk_record),
                message_index_offsets={cid: index_start},
                message_index_length=len(index_record),
                compression=ci.compression,
                compressed_size=ci.compressed_size,
                uncompressed_size=ci.uncompressed_size,
            )
        )
        self._counts[cid] += n
        self._message_count += n
        start, end = ci.message_start_time, ci.message_end_time
        self._start = start if self._start is None else min(self._start, start)
        self._end = end if self._end is None else max(self._end, end)

    def _add_chunk_index(self, ci: ChunkIndex) -> None:
        self._chunk_index_records += _record_bytes(ci)
        self._chunk_count += 1

    # ------------------------------------------------------------------ summary
    def finish(self) -> None:
        """Close the chunk, write DataEnd, the summary, the footer and the magic."""
        if self._finished:
            return
        self.close_chunk()
        self.drain()
        if self._pool is not None:
            self._pool.shutdown()
        self._emit(_record_bytes(DataEnd(data_section_crc=0)))
        summary_start = self._pos
        groups: list[tuple[int, list[bytes]]] = [
            (Opcode.SCHEMA, [_record_bytes(s) for s in self._schemas.values()]),
            (Opcode.CHANNEL, [_record_bytes(c) for c in self._channels.values()]),
            (
                Opcode.STATISTICS,
                [
                    _record_bytes(
                        Statistics(
                            message_count=self._message_count,
                            schema_count=len(self._schemas),
                            channel_count=len(self._channels),
                            attachment_count=len(self._attachment_indexes),
                            metadata_count=len(self._metadata_indexes),
                            chunk_count=self._chunk_count,
                            message_start_time=self._start or 0,
                            message_end_time=self._end or 0,
                            # channels with messages only (as mcap's writer does; doctor
                            # calls a zero entry an unknown channel)
                            channel_message_counts={c: n for c, n in self._counts.items() if n},
                        )
                    )
                ],
            ),
            (Opcode.CHUNK_INDEX, [bytes(self._chunk_index_records)] if self._chunk_count else []),
            (Opcode.ATTACHMENT_INDEX, [_record_bytes(a) for a in self._attachment_indexes]),
            (Opcode.METADATA_INDEX, [_record_bytes(m) for m in self._metadata_indexes]),
        ]
        summary = bytearray()
        offsets: list[SummaryOffset] = []
        for opcode, records in groups:
            if not records:
                continue
            group = b"".join(records)
            offsets.append(
                SummaryOffset(
                    group_opcode=opcode,
                    group_start=summary_start + len(summary),
                    group_length=len(group),
                )
            )
            summary += group
        summary_offset_start = summary_start + len(summary)
        for off in offsets:
            summary += _record_bytes(off)
        crc = zlib.crc32(summary)
        crc = zlib.crc32(
            struct.pack("<BQQQ", Opcode.FOOTER, 8 + 8 + 4, summary_start, summary_offset_start),
            crc,
        )
        self._emit(summary)
        self._emit(
            _record_bytes(
                Footer(
                    summary_start=summary_start,
                    summary_offset_start=summary_offset_start,
                    summary_crc=crc,
                )
            )
        )
        self._emit(MAGIC)
        self._finished = True
