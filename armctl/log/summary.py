"""The summary section and the index of a finished log: read (fast when plainly well formed),
checked against the file, and the per-channel time spans from the message indexes.

A summary is an ``mcap.summary.Summary`` (schemas, channels, statistics, chunk, attachment
and metadata indexes), whichever way it was read.
"""

from __future__ import annotations

import io
import struct
from pathlib import Path
from typing import Any

from armctl.log.records import CHUNK_INDEX, MAGIC, MESSAGE_INDEX_HEAD, REC, Opcode, mapped

FOOTER_SIZE = 1 + 8 + 8 + 8 + 4  # a Footer record: opcode, length, two offsets, a CRC


def read_summary(f: Any, size: int) -> Any:
    """The summary of the file ``f`` (``size`` bytes, ending with the magic): parsed here when
    plainly well formed (:func:`quick_summary`), else by mcap's ``SeekingReader`` (which
    raises on garbage where a footer would be). None when the file has no summary."""
    try:
        return quick_summary(f, size)
    except Exception:  # noqa: BLE001 - anything unusual: mcap's own reader decides
        # lazy: mcap's reader, only for a summary out of the ordinary
        from mcap.reader import SeekingReader

        f.seek(0)
        return SeekingReader(f).get_summary()


def is_indexed(summary: Any) -> bool:
    """A summary a reader can seek through: statistics, and chunk indexes if any message."""
    return (
        summary is not None
        and summary.statistics is not None
        and (bool(summary.chunk_indexes) or summary.statistics.message_count == 0)
    )


def check_index(summary: Any, size: int) -> None:
    """Every offset and length of the summary lies inside the file (ValueError if not)."""
    for ci in summary.chunk_indexes:
        if ci.chunk_start_offset + ci.chunk_length > size or ci.chunk_length < 9:
            raise ValueError(f"chunk index claims bytes past the end of the file ({size})")
        for off in ci.message_index_offsets.values():
            if off + MESSAGE_INDEX_HEAD.size > size:
                raise ValueError("a message index offset lies past the end of the file")
    for ix in [*summary.attachment_indexes, *summary.metadata_indexes]:
        if ix.offset + ix.length > size:
            raise ValueError(f"an index entry claims bytes past the end of the file ({size})")


def quick_summary(f: Any, size: int) -> Any:
    """The summary section as mcap's ``SeekingReader.get_summary`` reads it, with the many
    ChunkIndex records parsed by ``struct`` (the other records by mcap's own classes). Only
    for a summary whose every record is exactly as long as its fields, followed by the footer
    and the closing magic; anything else raises (ValueError), and the caller asks mcap."""
    from mcap import records as R  # lazy: the mcap package, only when a summary is read
    from mcap.data_stream import ReadDataStream
    from mcap.summary import Summary

    f.seek(size - FOOTER_SIZE - len(MAGIC))
    tail = f.read(FOOTER_SIZE + len(MAGIC))
    opcode, length = REC.unpack_from(tail, 0)
    if opcode != Opcode.FOOTER or length != FOOTER_SIZE - 9 or tail[FOOTER_SIZE:] != MAGIC:
        raise ValueError("no plain footer")
    summary_start = struct.unpack_from("<Q", tail, 9)[0]
    if summary_start == 0:
        return None
    if not max(len(MAGIC), size - (64 << 20)) < summary_start <= size - len(tail):
        raise ValueError("summary start outside the file's last 64 MiB")
    f.seek(summary_start)
    buf = f.read(size - summary_start)
    classes: dict[int, Any] = {
        Opcode.SCHEMA: R.Schema,
        Opcode.CHANNEL: R.Channel,
        Opcode.ATTACHMENT_INDEX: R.AttachmentIndex,
        Opcode.STATISTICS: R.Statistics,
        Opcode.METADATA_INDEX: R.MetadataIndex,
        Opcode.SUMMARY_OFFSET: R.SummaryOffset,
    }
    summary = Summary()
    pos, end = 0, len(buf) - len(MAGIC)
    while True:
        if pos + 9 > end:
            raise ValueError("summary runs past the footer")
        opcode, length = REC.unpack_from(buf, pos)
        body = pos + 9
        nxt = body + length
        if nxt > end:
            raise ValueError("summary record runs past the footer")
        if opcode == Opcode.CHUNK_INDEX:
            summary.chunk_indexes.append(_chunk_index(buf, body, nxt))
        elif opcode == Opcode.FOOTER:  # the one read above, then the magic
            if nxt != end:
                raise ValueError("a footer inside the summary")
            return summary
        elif opcode in classes:
            stream = ReadDataStream(io.BytesIO(buf[body:nxt]))
            rec = classes[opcode].read(stream)
            if stream.count != length:
                raise ValueError("odd summary record")
            if opcode == Opcode.STATISTICS:
                summary.statistics = rec
            elif opcode == Opcode.SCHEMA:
                summary.schemas[rec.id] = rec
            elif opcode == Opcode.CHANNEL:
                summary.channels[rec.id] = rec
            elif opcode == Opcode.ATTACHMENT_INDEX:
                summary.attachment_indexes.append(rec)
            elif opcode == Opcode.METADATA_INDEX:
                summary.metadata_indexes.append(rec)
        else:
            raise ValueError(f"record 0x{opcode:02x} in the summary")
        pos = nxt


def _chunk_index(buf: bytes, body: int, nxt: int) -> Any:
    """The ChunkIndex record whose body is ``buf[body:nxt]`` (ValueError unless exact)."""
    from mcap.records import ChunkIndex  # lazy: the mcap package, only when a summary is read

    t0, t1, offset, clen, olen = CHUNK_INDEX.unpack_from(buf, body)
    at = body + CHUNK_INDEX.size
    if olen % 10 or at + olen + 12 > nxt:
        raise ValueError("odd chunk index")
    offsets = {}
    for k in range(at, at + olen, 10):
        cid, off = struct.unpack_from("<HQ", buf, k)
        offsets[cid] = off
    at += olen
    mi_len, slen = struct.unpack_from("<QI", buf, at)
    at += 12
    compression = str(buf[at : at + slen], "utf-8")
    at += slen
    if at + 16 != nxt:
        raise ValueError("odd chunk index")
    csize, usize = struct.unpack_from("<QQ", buf, at)
    return ChunkIndex(
        message_index_offsets=offsets,
        chunk_start_offset=offset,
        chunk_length=clen,
        compression=compression,
        compressed_size=csize,
        message_end_time=t1,
        message_index_length=mi_len,
        message_start_time=t0,
        uncompressed_size=usize,
    )


def message_index(f: Any, offset: int, size: int, cid: int | None = None) -> Any:
    """(n, 2) uint64 (log time, offset in the chunk) pairs of the MessageIndex record at
    ``offset`` (of channel ``cid`` if given). ValueError if it is not one or is damaged."""
    import numpy as np  # lazy: numpy (~0.1 s), only for the index arrays

    if offset < 0 or offset + MESSAGE_INDEX_HEAD.size > size:
        raise ValueError(f"message index at offset {offset} lies past the end of the file")
    f.seek(offset)
    op, length, ch, alen = MESSAGE_INDEX_HEAD.unpack(f.read(MESSAGE_INDEX_HEAD.size))
    if (
        op != Opcode.MESSAGE_INDEX
        or (cid is not None and ch != cid)
        or alen % 16
        or alen + 6 > length
        or alen > size - offset - MESSAGE_INDEX_HEAD.size
    ):
        raise ValueError(f"no message index of channel {cid} at offset {offset}")
    return np.frombuffer(f.read(alen), dtype="<u8").reshape(-1, 2)


def spans_from_index(path: Path, summary: Any) -> dict[int, tuple[int | None, int | None]]:
    """Exact per-channel first/last log time from the message index records, reading only
    the chunks that can hold the extremes (no chunk is decompressed)."""
    by_channel: dict[int, list[Any]] = {}
    for ci in summary.chunk_indexes:
        for cid in ci.message_index_offsets:
            by_channel.setdefault(cid, []).append(ci)
    spans: dict[int, tuple[int | None, int | None]] = {}
    size = path.stat().st_size
    with open(path, "rb") as fh, mapped(fh) as f:

        def times(ci: Any, cid: int) -> Any:
            return message_index(f, ci.message_index_offsets[cid], size)[:, 0]

        for cid, chunks in by_channel.items():
            first: int | None = None
            for ci in sorted(chunks, key=lambda c: c.message_start_time):
                if first is not None and ci.message_start_time >= first:
                    break
                ts = times(ci, cid)
                if len(ts):
                    first = int(ts.min()) if first is None else min(first, int(ts.min()))
            last: int | None = None
            for ci in sorted(chunks, key=lambda c: c.message_end_time, reverse=True):
                if last is not None and ci.message_end_time <= last:
                    break
                ts = times(ci, cid)
                if len(ts):
                    last = int(ts.max()) if last is None else max(last, int(ts.max()))
            spans[cid] = (first, last)
    return spans
