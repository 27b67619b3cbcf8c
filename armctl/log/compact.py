"""The chunk policy of a finished log: no chunks smaller than readers like.

While a run writes, every topic's open chunk is closed at least every ``flush_interval_s``
(crash safety: a ``kill -9`` loses at most about a second). At 100 Hz that makes chunks of a
few KiB, which MCAP tools flag (pymcap-cli doctor: ``SMALL_CHUNKS`` when at least
:data:`SMALL_CHUNK_MIN_COUNT` chunks have a median uncompressed size below
:data:`SMALL_CHUNK_BYTES`) and which cost every reader a record, an index entry and a
decompression call each. When the writer closes a log whose chunks are that small,
:func:`compact` rewrites it once: each topic's Message records, bytes unchanged, in chunks of
up to the writer's chunk size (one topic per chunk, as written; in a short log with many
low-rate topics the big topics' chunks are cut smaller, never below the threshold, so that
the big chunks outnumber the small ones; where even that leaves them fewer, as in a run of a
few seconds, the small topics share one chunk: :func:`quiet_channels`), compressed only where
zstd makes them smaller; schemas, channels, attachments and metadata as they were, in the same
order. The new file replaces the old one atomically; on any failure the old one stays.
"""

from __future__ import annotations

import math
import statistics
from pathlib import Path
from typing import Any

from armctl.log.records import (
    MAGIC,
    Opcode,
    chunk_body,
    decompressor,
    mapped,
    parse,
    read_header,
    read_record,
)
from armctl.log.summary import check_index, is_indexed, message_index, read_summary
from armctl.outputs import OutputFile

SMALL_CHUNK_BYTES = 64 * 1024  # pymcap-cli doctor's advisory small-chunk median
SMALL_CHUNK_MIN_COUNT = 10  # doctor looks at the median only from this many chunks
FLOOR = SMALL_CHUNK_BYTES + 8 * 1024  # no big topic's chunk is cut below this (a margin)


def too_small(sizes: list[int]) -> bool:
    """Chunks (their uncompressed sizes) that doctor would call small."""
    return len(sizes) >= SMALL_CHUNK_MIN_COUNT and statistics.median(sizes) < SMALL_CHUNK_BYTES


def chunk_targets(totals: dict[int, int], chunk_size: int) -> dict[int, int]:
    """Per channel (its records' total bytes), the size its chunks close at: ``chunk_size``,
    or less where a short log would otherwise hold as many small chunks (topics with little
    data: one chunk each) as big ones; no chunk of a big topic is made small for that."""
    pieces = {c: max(1, math.ceil(n / chunk_size)) for c, n in totals.items()}
    n_small = sum(1 for n in totals.values() if n < FLOOR)
    while sum(p for c, p in pieces.items() if totals[c] >= FLOOR) <= n_small:
        can = [c for c, p in pieces.items() if totals[c] // (p + 1) >= FLOOR]
        if not can:
            break
        c = max(can, key=lambda c: totals[c] / pieces[c])
        pieces[c] += 1
    return {c: math.ceil(n / pieces[c]) for c, n in totals.items()}


def quiet_channels(totals: dict[int, int], chunk_size: int) -> set[int]:
    """The channels (their records' total bytes) that share one chunk: none, unless the
    chunks of :func:`chunk_targets` would still be small (a short log with more quiet topics,
    each under :data:`FLOOR`, than its big topics make chunks of it); then every quiet one.
    A log without a big topic (a run of a second or two) keeps a chunk per topic: one chunk
    of everything would leave nothing to read before a damaged or cut part."""
    quiet = {c for c, n in totals.items() if n < FLOOR}
    if len(quiet) == len(totals):
        return set()
    targets = chunk_targets(totals, chunk_size)
    sizes = []
    for c, n in totals.items():
        k = max(1, math.ceil(n / targets[c]))
        sizes += [n // k] * k
    return quiet if too_small(sizes) else set()


def compact(
    path: Path, chunk_size: int, compression: str = "zstd", *, always: bool = False
) -> bool:
    """Rewrite the finished log ``path`` with bigger chunks if its chunks are too small and
    ``chunk_size`` allows bigger ones (``always``: whatever their size, as a run's close
    leaves its log: ``benchmarks/bench_export.py --as-run``); True if it was rewritten.
    Never raises for the log's sake: a log it cannot re-chunk exactly (damaged, several
    topics in a chunk) is left as it is."""
    if chunk_size < SMALL_CHUNK_BYTES:
        return False
    try:
        log = _Finished(path)
    except Exception:  # noqa: BLE001 - not a finished, indexed log: left as it is
        return False
    summary = log.summary
    if not always and not too_small([ci.uncompressed_size for ci in summary.chunk_indexes]):
        return False
    if any(len(ci.message_index_offsets) != 1 for ci in summary.chunk_indexes):
        return False
    out = OutputFile(path, force=True)  # a temporary file beside it, renamed on commit
    try:
        _rewrite(log, out.file, chunk_size, compression)
    except Exception:  # noqa: BLE001 - anything unexpected: the log stays as written
        out.discard()
        return False
    except BaseException:  # an interrupt: the log stays as written, nothing left behind
        out.discard()
        raise
    out.commit()
    return True


class _Finished:
    """A finished log's header and summary, checked against the file (raises if not)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        size = path.stat().st_size
        with open(path, "rb") as f:
            if f.read(len(MAGIC)) != MAGIC:
                raise ValueError("not an MCAP file")
            f.seek(size - len(MAGIC))
            if f.read(len(MAGIC)) != MAGIC:
                raise ValueError("not finished")
            header = read_header(f, size)
            self.profile, self.library = header.profile, header.library
            self.summary = read_summary(f, size)
            if not is_indexed(self.summary):
                raise ValueError("no index")
            check_index(self.summary, size)


def _rewrite(log: _Finished, f: Any, chunk_size: int, compression: str) -> None:
    """The records of ``log`` into the file ``f``, re-chunked (ValueError if not exact)."""
    import numpy as np  # lazy: numpy (~0.1 s), only when a log is rewritten

    # lazy: the writer, only when a log is rewritten
    from armctl.log.mcap_file import McapFileWriter

    summary = log.summary
    w = McapFileWriter(
        f, profile=log.profile, library=log.library, chunk_size=chunk_size,
        compression=compression, background=True,
    )  # fmt: skip
    for sid in sorted(summary.schemas):
        s = summary.schemas[sid]
        if w.add_schema(s.name, s.encoding, bytes(s.data)) != sid:
            raise ValueError("schema ids are not 1, 2, 3, ...")
    for cid in sorted(summary.channels):
        ch = summary.channels[cid]
        if w.add_channel(ch.topic, ch.message_encoding, ch.schema_id, dict(ch.metadata)) != cid:
            raise ValueError("channel ids are not 1, 2, 3, ...")
    size = log.path.stat().st_size
    decompress = decompressor()
    totals: dict[int, int] = {}
    for ci in summary.chunk_indexes:
        (cid,) = ci.message_index_offsets
        totals[cid] = totals.get(cid, 0) + ci.uncompressed_size
    quiet = quiet_channels(totals, chunk_size)
    shared = {c: n for c, n in totals.items() if c not in quiet}
    if quiet:  # the quiet topics' one chunk counts as one small (or big) chunk
        shared[-1] = sum(totals[c] for c in quiet)
    targets = chunk_targets(shared, chunk_size)
    group: list[tuple[int, bytes, Any, Any]] = []  # the quiet topics' records, in file order
    left = dict(totals)  # bytes of each channel not added yet
    held = dict.fromkeys(totals, 0)  # bytes in each channel's open chunk
    places: dict[int, tuple[int, int]] = {  # offset -> (opcode, record length)
        ci.chunk_start_offset: (Opcode.CHUNK, ci.chunk_length) for ci in summary.chunk_indexes
    }
    places.update({a.offset: (Opcode.ATTACHMENT, a.length) for a in summary.attachment_indexes})
    places.update({x.offset: (Opcode.METADATA, x.length) for x in summary.metadata_indexes})
    chunks = {ci.chunk_start_offset: ci for ci in summary.chunk_indexes}
    with open(log.path, "rb") as fh, mapped(fh) as m:
        for at in sorted(places):
            opcode, length = places[at]
            body = read_record(m, at, length, size, opcode)
            if opcode == Opcode.ATTACHMENT:
                a = parse(opcode, body)
                w.add_attachment(a.create_time, a.log_time, a.name, a.media_type, bytes(a.data))
                continue
            if opcode == Opcode.METADATA:
                md = parse(opcode, body)
                w.add_metadata(md.name, dict(md.metadata))
                continue
            ci = chunks[at]
            ((cid, ix_at),) = ci.message_index_offsets.items()
            pairs = message_index(m, ix_at, size, cid)
            raw = chunk_body(body, decompress)
            offs = np.append(pairs[:, 1].astype(np.int64), len(raw))
            if not len(pairs) or offs[0] != 0 or np.any(np.diff(offs) <= 0):
                raise ValueError("a chunk that is not one run of its topic's records")
            left[cid] -= len(raw)
            if cid in quiet:
                group.append((cid, raw, offs, pairs[:, 0].astype(np.int64)))
                if not any(left[c] for c in quiet):  # the last of them: their chunk
                    w.add_chunk_group(group)
                    group = []
                continue
            w.add_records(cid, raw, offs, pairs[:, 0].astype(np.int64), alone=True)
            held[cid] += len(raw)
            # closed at its target, unless what is left would make a small last chunk
            if held[cid] >= targets[cid] and (left[cid] <= 0 or left[cid] >= FLOOR):
                w.close_channel(cid)
                held[cid] = 0
    w.finish()
