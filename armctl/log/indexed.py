"""Messages of a finished log read through its index, in log-time order (ties in file order).

Only the chunks the chunk index says can hold wanted topics (and, given a ``span`` of log
times, messages of that span) are read, in order of their start time; Message records are
parsed with one ``struct.unpack_from`` each and only the wanted ones are sliced out.
Overlapping chunks (a late writer stamping the past) are merged: a message is released once
no chunk still to be read can start before it. A damaged chunk is skipped and reported
through ``warn`` (raised when ``warn`` is None).
"""

from __future__ import annotations

import bisect
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from armctl.log.records import (
    MESSAGE,
    REC,
    Message,
    Opcode,
    decompressor,
    mapped,
    read_chunk,
)

Span = tuple[int, int]  # log times, ns, both ends included
ALL_TIMES: Span = (-(2**63), 2**63 - 1)  # every int64 log time


def overlaps(ci: Any, span: Span | None) -> bool:
    """Whether the chunk of ChunkIndex ``ci`` can hold a message whose log time is in
    ``span`` (ns, both ends included; None: every chunk)."""
    return span is None or (ci.message_end_time >= span[0] and ci.message_start_time <= span[1])


def indexed_messages(
    path: Path,
    summary: Any,
    wanted: set[str] | None,
    warn: Callable[[str], None] | None = None,
    span: Span | None = None,
) -> Iterator[Message]:
    names: dict[int, tuple[str, str]] = {}
    for cid, ch in summary.channels.items():
        sch = summary.schemas.get(ch.schema_id)
        names[cid] = (ch.topic, sch.name if sch is not None else "")
    ids = {cid for cid, (topic, _) in names.items() if wanted is None or topic in wanted}
    chunks = [
        ci
        for ci in summary.chunk_indexes
        if (not ci.message_index_offsets or any(c in ids for c in ci.message_index_offsets))
        and overlaps(ci, span)
    ]
    lo, hi = span if span is not None else ALL_TIMES
    chunks.sort(key=lambda c: (c.message_start_time, c.chunk_start_offset))
    decompress = decompressor()
    unpack_msg, unpack_rec = MESSAGE.unpack_from, REC.unpack_from
    MSG = int(Opcode.MESSAGE)  # noqa: N806 - a plain int in the loop
    pending: list[tuple[int, int, int, int, int, int, bytes]] = []
    size = path.stat().st_size
    with open(path, "rb") as fh, mapped(fh) as f:
        for k, ci in enumerate(chunks):
            raw = read_chunk(f, ci, size, decompress, warn)
            if raw is None:
                continue
            pos, end = 0, len(raw)
            while pos < end:
                if end - pos < 9:
                    break
                opcode, length = unpack_rec(raw, pos)
                body = pos + 9
                if body + length > end or (opcode == MSG and length < MESSAGE.size):
                    if warn is not None:
                        warn(f"chunk at offset {ci.chunk_start_offset}: a record runs past it")
                    break
                if opcode == MSG:
                    cid, seq, lt, pt = unpack_msg(raw, body)
                    if cid in ids and lo <= lt <= hi:
                        # ties in log time: in the order written (chunk offset, then place)
                        at = ci.chunk_start_offset
                        data = raw[body + MESSAGE.size : body + length]
                        pending.append((lt, at, pos, cid, seq, pt, data))
                pos = body + length
            pending.sort()
            bound = chunks[k + 1].message_start_time if k + 1 < len(chunks) else None
            cut = len(pending) if bound is None else bisect.bisect_left(pending, (bound,))
            for lt, _, _, cid, seq, pt, data in pending[:cut]:
                topic, schema = names.get(cid, ("", ""))
                yield Message(topic, lt, pt, seq, schema, data, cid)
            del pending[:cut]
