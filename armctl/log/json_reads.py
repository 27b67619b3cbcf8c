"""The one decode path of the JSON topics: orjson, many messages in one call.

Scenes, ``/tf``, annotations, events, ``/log`` and metadata are JSON in every log, and every
topic is JSON in a format 1 log. :func:`decode_topics` is ``Log.read_json``: the messages of
each topic joined into one JSON array and decoded by one orjson call (one by one only when a
message does not decode).
"""

from __future__ import annotations

import contextlib
import gc
from collections.abc import Iterable, Iterator
from typing import Any

import orjson

from armctl.log.records import Message

Decoded = dict[str, tuple[list[int], list[Any]]]  # topic -> (log times, decoded messages)


def loads(data: bytes | memoryview) -> Any:
    """One message's JSON (orjson: bytes or memoryview, no copy)."""
    return orjson.loads(data)


def try_loads(data: bytes) -> Any:
    """One message's JSON, None where it does not decode."""
    try:
        return orjson.loads(data)
    except orjson.JSONDecodeError:
        return None


def loads_many(datas: list[bytes]) -> tuple[list[Any], int]:
    """Decode many JSON messages in one call: (objects, number that could not be decoded and
    are left out)."""
    if not datas:
        return [], 0
    try:
        objs = orjson.loads(_array(datas))
        if len(objs) == len(datas):
            return objs, 0
    except orjson.JSONDecodeError:
        pass
    objs, bad = [], 0  # one bad message (or one holding a top-level comma list): one by one
    for d in datas:
        o = try_loads(d)
        if o is None:
            bad += 1
        else:
            objs.append(o)
    return objs, bad


def _array(datas: list[bytes]) -> bytes:
    """The messages as one JSON array, built by one join (no copy of the whole)."""
    if len(datas) == 1:
        return b"[" + datas[0] + b"]"
    return b",".join([b"[" + datas[0], *datas[1:-1], datas[-1] + b"]"])


def decode_topics(messages: Iterable[Message], topics: list[str]) -> tuple[Decoded, int]:
    """(topic -> (log times, objects), how many messages did not decode and are left out)."""
    times: dict[str, list[int]] = {t: [] for t in topics}
    datas: dict[str, list[bytes]] = {t: [] for t in topics}
    for m in messages:
        times[m.topic].append(m.log_time_ns)
        datas[m.topic].append(m.data)
    out: Decoded = {}
    undecoded = 0
    with no_gc():
        for t in topics:
            objs, bad = loads_many(datas[t])
            if bad:  # keep times and objects paired: one by one
                pairs = [(lt, try_loads(d)) for lt, d in zip(times[t], datas[t], strict=True)]
                kept = [(lt, o) for lt, o in pairs if o is not None]
                out[t] = ([k[0] for k in kept], [k[1] for k in kept])
                undecoded += bad
            else:
                out[t] = (times[t], objs)
    return out, undecoded


@contextlib.contextmanager
def no_gc() -> Iterator[None]:
    """No cyclic garbage collection inside (bulk decoding makes millions of containers,
    none of them cyclic: each collection pass would walk them all again)."""
    on = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if on:
            gc.enable()
