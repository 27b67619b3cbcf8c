"""Messages of a finished log read through its index, in log-time order (ties in file order).

Only the chunks the chunk index says can hold wanted topics are read, in order of their start
time; Message records are parsed with one ``struct.unpack_from`` each and only the wanted ones
are sliced out. Overlapping chunks (a late writer stamping the past) are merged: a message is
released once no chunk still to be read can start before it. A damaged chunk is skipped and
reported through ``warn`` (raised when ``warn`` is None).
"""

from __future__ import annotations

import bisect
from collections.abc import Callable, Container, Iterator
from pathlib import Path
from typing import Any, NamedTuple

from armctl.log.records import (
    MESSAGE,
    MESSAGE_HEAD,
    REC,
    Message,
    Opcode,
    decompressor,
    mapped,
    read_chunk,
)


def indexed_messages(
    path: Path, summary: Any, wanted: set[str] | None, warn: Callable[[str], None] | None = None
) -> Iterator[Message]:
    names: dict[int, tuple[str, str]] = {}
    for cid, ch in summary.channels.items():
        sch = summary.schemas.get(ch.schema_id)
        names[cid] = (ch.topic, sch.name if sch is not None else "")
    ids = {cid for cid, (topic, _) in names.items() if wanted is None or topic in wanted}
    chunks = [
        ci
        for ci in summary.chunk_indexes
        if not ci.message_index_offsets or any(c in ids for c in ci.message_index_offsets)
    ]
    chunks.sort(key=lambda c: (c.message_start_time, c.chunk_start_offset))
    decompress = decompressor()
    pending: list[tuple[int, int, int, int, int, int, bytes]] = []
    size = path.stat().st_size
    with open(path, "rb") as fh, mapped(fh) as f:
        for k, ci in enumerate(chunks):
            raw = read_chunk(f, ci, size, decompress, warn)
            if raw is None:
                continue
            at = ci.chunk_start_offset
            for pos, cid, seq, lt, pt, data in _messages(raw, at, ids, warn):
                # ties in log time: in the order written (chunk offset, then place)
                pending.append((lt, at, pos, cid, seq, pt, data))
            pending.sort()
            bound = chunks[k + 1].message_start_time if k + 1 < len(chunks) else None
            cut = len(pending) if bound is None else bisect.bisect_left(pending, (bound,))
            for lt, _, _, cid, seq, pt, data in pending[:cut]:
                topic, schema = names.get(cid, ("", ""))
                yield Message(topic, lt, pt, seq, schema, data, cid)
            del pending[:cut]


class Texts(NamedTuple):
    """A topic's messages read by :func:`indexed_texts`: log times (log-time order, ties in
    file order) and the message bytes as ``parts``, each part one message or the messages of
    one chunk separated by commas (with whitespace where the record headers were), so that
    ``b"[" + b",".join(parts) + b"]"`` is the JSON array of every message; ``bounds[k]``:
    (start, end) of each message of ``parts[k]`` within it."""

    times: list[int]
    parts: list[bytes]
    bounds: list[Any]


_HEAD: Any = None  # np.arange(MESSAGE_HEAD), made on first use (numpy is lazy here)


def indexed_texts(
    path: Path, summary: Any, wanted: list[str], warn: Callable[[str], None]
) -> dict[str, Texts]:
    """:func:`indexed_messages`' messages of ``wanted`` topics, the same ones in the same
    order, read a chunk at a time: a chunk holding one channel whose message index tiles it
    (every record a message of that channel, end to end: what armctl writes) becomes one part
    by a few numpy operations (no per-message Python); any other chunk is walked record by
    record as :func:`indexed_messages` does. A damaged chunk is skipped and reported through
    ``warn``."""
    import numpy as np  # lazy: numpy, only for bulk reads

    global _HEAD
    if _HEAD is None:
        _HEAD = np.arange(MESSAGE_HEAD, dtype=np.int64)
    topic_of = {cid: ch.topic for cid, ch in summary.channels.items() if ch.topic in wanted}
    chunks = [
        ci
        for ci in summary.chunk_indexes
        if not ci.message_index_offsets or any(c in topic_of for c in ci.message_index_offsets)
    ]
    chunks.sort(key=lambda c: (c.message_start_time, c.chunk_start_offset))
    decompress = decompressor()
    size = path.stat().st_size
    # per topic: keys (log time, chunk offset, record offset) per message, parts, bounds
    keys: dict[str, list[Any]] = {t: [] for t in wanted}
    parts: dict[str, list[bytes]] = {t: [] for t in wanted}
    bounds: dict[str, list[Any]] = {t: [] for t in wanted}
    with open(path, "rb") as fh, mapped(fh) as f:
        for ci in chunks:
            raw = read_chunk(f, ci, size, decompress, warn)
            if raw is None:
                continue
            at = ci.chunk_start_offset
            got = _tiled(f, size, ci, raw, np) if len(ci.message_index_offsets) == 1 else None
            if got is not None:
                cid, lt, off, ln = got
                topic = topic_of[cid]
                keys[topic].append(np.stack([lt, np.full(len(lt), at, np.int64), off]))
                seg = np.frombuffer(raw, dtype=np.uint8).copy()
                seg[(off[:, None] + _HEAD).ravel()] = 0x20  # the record headers: whitespace
                seg[off[1:] + MESSAGE_HEAD - 1] = 0x2C  # ... and a comma between messages
                parts[topic].append(seg.tobytes())
                bounds[topic].append(np.stack([off + MESSAGE_HEAD, off + 9 + ln], axis=1))
                continue
            for lt_, pos, cid, data in _walk(raw, at, topic_of, warn):
                topic = topic_of[cid]
                keys[topic].append(np.array([[lt_], [at], [pos]], dtype=np.int64))
                parts[topic].append(data)
                bounds[topic].append(np.array([[0, len(data)]], dtype=np.int64))
    return {t: _in_order(keys[t], parts[t], bounds[t], np) for t in wanted}


def _tiled(f: Any, size: int, ci: Any, raw: bytes, np: Any) -> tuple | None:
    """(channel id, log times, record offsets, record lengths) of a one-channel chunk whose
    message index lists Message records of that channel laid end to end over the whole
    chunk, in order of time; None for any other chunk (or a damaged index)."""
    from armctl.log.summary import message_index  # lazy: summary imports this module's kin

    ((cid, mi),) = ci.message_index_offsets.items()
    try:
        pairs = message_index(f, mi, size, cid)
    except ValueError:
        return None
    n = len(pairs)
    buf = np.frombuffer(raw, dtype=np.uint8)
    if not n or n * MESSAGE_HEAD > len(buf):
        return None
    off = pairs[:, 1].astype(np.int64)
    if (
        off[0] != 0
        or (n > 1 and not bool((off[1:] > off[:-1]).all()))
        or off[-1] > len(buf) - MESSAGE_HEAD
    ):
        return None
    head = buf[(off[:, None] + _HEAD).ravel()].reshape(n, MESSAGE_HEAD)
    op = head[:, 0]
    ln = head[:, 1:9].copy().view("<u8").ravel().astype(np.int64)
    ch = head[:, 9:11].copy().view("<u2").ravel()
    lt = head[:, 15:23].copy().view("<u8").ravel()
    ends = off + 9 + ln
    if (
        not bool((op == Opcode.MESSAGE).all() and (ch == cid).all())
        or bool((ln < MESSAGE.size).any())
        or ends[-1] != len(buf)
        or not np.array_equal(ends[:-1], off[1:])
        or (n > 1 and bool((lt[1:] < lt[:-1]).any()))
        or bool((lt >= 1 << 63).any())
    ):
        return None
    return cid, lt.astype(np.int64), off, ln


def _walk(raw: bytes, at: int, ids: dict[int, str], warn: Callable[[str], None]) -> list:
    """(log time, record offset, channel id, data) of the wanted messages of a chunk, walked
    record by record (:func:`_messages`), in order of (time, offset)."""
    out = [(lt, pos, cid, data) for pos, cid, _, lt, _, data in _messages(raw, at, ids, warn)]
    out.sort(key=lambda m: (m[0], m[1]))
    return out


def _messages(
    raw: bytes, at: int, ids: Container[int], warn: Callable[[str], None] | None
) -> Iterator[tuple[int, int, int, int, int, bytes]]:
    """(record offset, channel id, sequence, log time, publish time, data) of every Message
    record of a channel in ``ids`` in the decompressed chunk ``raw`` (at file offset ``at``),
    in file order, one ``struct`` call a record; stops at a record that runs past the chunk
    (reported through ``warn`` when given)."""
    unpack_msg, unpack_rec = MESSAGE.unpack_from, REC.unpack_from
    MSG = int(Opcode.MESSAGE)  # noqa: N806 - a plain int in the loop
    pos, end = 0, len(raw)
    while pos < end:
        if end - pos < 9:
            break
        opcode, length = unpack_rec(raw, pos)
        body = pos + 9
        if body + length > end or (opcode == MSG and length < MESSAGE.size):
            if warn is not None:
                warn(f"chunk at offset {at}: a record runs past it")
            break
        if opcode == MSG:
            cid, seq, lt, pt = unpack_msg(raw, body)
            if cid in ids:
                yield pos, cid, seq, lt, pt, raw[body + MESSAGE.size : body + length]
        pos = body + length


def _in_order(keys: list, parts: list[bytes], bounds: list, np: Any) -> Texts:
    """A topic's parts as :class:`Texts`: as read when that is (log time, chunk offset,
    record offset) order, else split into messages and sorted."""
    if not keys:
        return Texts([], [], [])
    k = np.concatenate(keys, axis=1)
    lt, at, pos = k
    n = len(lt)
    if n > 1:
        d = np.diff(lt)
        tie = d == 0
        later = (np.diff(at) > 0) | ((np.diff(at) == 0) & (np.diff(pos) > 0))
        ordered = bool((d >= 0).all()) and bool(later[tie].all())
    else:
        ordered = True
    if ordered:
        return Texts(lt.tolist(), parts, bounds)
    order = np.lexsort((pos, at, lt))
    one = [p[s:e] for p, b in zip(parts, bounds, strict=True) for s, e in b.tolist()]
    msgs = [one[i] for i in order.tolist()]
    return Texts(lt[order].tolist(), msgs, [np.array([[0, len(m)]]) for m in msgs])
