"""Columnar reads of a binary topic: its fixed-size CDR messages straight onto numpy.

A binary topic's messages all have one length (:mod:`armctl.log.cdr`), so in a decompressed
chunk each of its Message records is ``31 + length`` bytes: opcode (1), record length (8),
channel id (2), sequence (4), log time (8), publish time (8), then the message. The chunk's
MessageIndex record gives every record's offset; the records are gathered with one numpy
indexing operation and viewed through the layout's dtype (with the 31-byte record header as
a prefix). No message is parsed one by one and nothing is converted: the floats are the
bytes the writer wrote.

Every gathered record is checked (opcode, record length, channel id, CDR header); a record
that fails is left out and counted, a damaged chunk is skipped with a warning, as the rest of
the reader does (:mod:`armctl.log.reader`). :func:`indexed_table` is ``Log.table`` on a
finished log; :func:`from_messages` the same columns from messages read as a stream.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np

from armctl.log.cdr import HEADER, Layout
from armctl.log.indexed import Span, overlaps
from armctl.log.records import (
    MESSAGE_HEAD,
    Opcode,
    decompressor,
    err,
    mapped,
    read_chunk,
)
from armctl.log.summary import message_index

RECORD_PREFIX = MESSAGE_HEAD  # opcode u8, length u64, channel u16, sequence u32, two times


def record_dtype(layout: Layout) -> np.dtype:
    """One Message record of ``layout``'s messages: the header fields, then the message
    (built once per layout)."""
    got = _RECORD_DTYPES.get(layout)
    if got is None:
        got = _RECORD_DTYPES[layout] = _record_dtype(layout)
    return got


_RECORD_DTYPES: dict[Layout, np.dtype] = {}
_TABLE_DTYPES: dict[tuple[Layout, tuple[str, ...] | None], np.dtype] = {}
TABLE_PREFIX = 8  # a table row: log_time_ns, then the message's bytes (header included)


def _record_dtype(layout: Layout) -> np.dtype:
    msg = layout.dtype(prefix=RECORD_PREFIX)
    own: Any = msg.fields  # a structured dtype: never None
    mine = list(own)
    names = ["_op", "_len", "_cid", "sequence", "log_time_ns", "publish_time_ns", *mine]
    formats: list[Any] = ["u1", "<u8", "<u2", "<u4", "<u8", "<u8"]
    formats += [own[n][0] for n in mine]
    offsets = [0, 1, 9, 11, 15, 23] + [own[n][1] for n in mine]
    return np.dtype(
        {"names": names, "formats": formats, "offsets": offsets, "itemsize": msg.itemsize}
    )


def table_dtype(layout: Layout, fields: tuple[str, ...] | None = None) -> np.dtype:
    """What :meth:`Log.table` returns: ``log_time_ns`` (int64), then the layout's fields,
    each where it is in the message moved :data:`TABLE_PREFIX` bytes on (the CDR header, the
    constant strings and the alignment gaps are padding that no field names). A chunk's
    records therefore become table rows in one byte copy; built once per layout.
    ``fields`` (names of the layout's fields, in any order): a table of those fields alone,
    packed (``log_time_ns`` first, then the fields in the layout's order), each column copied
    on its own (what a reader that needs a few fields of a wide message asks for)."""
    key = (layout, None if fields is None else tuple(fields))
    got = _TABLE_DTYPES.get(key)
    if got is None:
        own: Any = layout.dtype().fields
        if fields is None:
            names, formats, offsets = ["log_time_ns"], ["<i8"], [0]
            for f in layout.fields:
                names.append(f.name)
                formats.append(own[f.name][0])
                offsets.append(TABLE_PREFIX + own[f.name][1])
            got = np.dtype(
                {
                    "names": names,
                    "formats": formats,
                    "offsets": offsets,
                    "itemsize": TABLE_PREFIX + layout.length,
                }
            )
        else:
            unknown = set(fields) - {f.name for f in layout.fields}
            if unknown:
                raise KeyError(f"{layout.name} has no field {sorted(unknown)[0]!r}")
            kept = [f.name for f in layout.fields if f.name in fields]
            got = np.dtype([("log_time_ns", "<i8"), *((n, own[n][0]) for n in kept)])
        _TABLE_DTYPES[key] = got
    return got


def _rows_bytes(arr: np.ndarray) -> np.ndarray:
    """The rows of a structured array as an (n, itemsize) uint8 array (a view when the array
    is contiguous)."""
    arr = np.ascontiguousarray(arr)
    return arr.view(np.uint8).reshape(len(arr), arr.dtype.itemsize)


def gather(
    raw: bytes | memoryview,
    offsets: np.ndarray,
    cid: int,
    layout: Layout,
    rd: np.dtype | None = None,
) -> tuple:
    """``(records, bad)``: the records of channel ``cid`` at ``offsets`` of the decompressed
    chunk ``raw`` as a structured array (``rd``: ``record_dtype(layout)``, passed by a caller
    that reads many chunks), and how many offsets did not hold one (left out)."""
    rd = record_dtype(layout) if rd is None else rd
    buf = np.frombuffer(raw, dtype=np.uint8)
    offsets = np.asarray(offsets, dtype=np.int64)
    fits = (offsets >= 0) & (offsets + rd.itemsize <= len(buf))
    offs = offsets[fits]
    if not len(offs):
        return np.zeros(0, dtype=rd), int(len(offsets))
    stride = rd.itemsize
    if len(offs) > 1 and np.all(np.diff(offs) == stride):  # one run of records: a view
        recs = buf[offs[0] : offs[0] + stride * len(offs)].view(rd)
    else:
        idx = offs[:, None] + np.arange(stride, dtype=np.int64)
        recs = buf[idx].reshape(-1).view(rd)
    ok = (
        (recs["_op"] == Opcode.MESSAGE)
        & (recs["_len"] == stride - 9)
        & (recs["_cid"] == cid)
        & layout.valid_header(recs)  # the CDR header and the per-topic strings
    )
    bad = int(len(offsets) - len(offs) + np.count_nonzero(~ok))
    return (recs if ok.all() else recs[ok]), bad


class _Filler:
    """A table filled chunk by chunk: each chunk's records copied into their rows while the
    chunk is still in the cache (no chunk is kept), the whole row's message bytes in one copy
    for a full table, else each asked-for column on its own. ``columns``: no table, each
    column an array of its own (:meth:`columns`), filled straight from the records."""

    def __init__(
        self, layout: Layout, fields: tuple[str, ...] | None, n: int, columns: bool = False
    ) -> None:
        self.dtype = table_dtype(layout, fields)
        self.full = fields is None and not columns
        self.cols: dict[str, np.ndarray] | None = None
        if columns:
            dt: Any = self.dtype.fields  # a structured dtype: never None
            self.cols = {k: _empty_column(n, dt[k][0]) for k in dt}
        else:
            self.out = np.empty(n, dtype=self.dtype)  # every byte of a row is written
        self.names = [f for f in self.dtype.names or () if f != "log_time_ns"]
        self.pos = 0

    def add(self, recs: np.ndarray) -> None:
        n = len(recs)
        if not n:
            return
        a, b = self.pos, self.pos + n  # never past the rows the message indexes promised
        if self.cols is not None:  # one strided read per field, into its own array
            for name, col in self.cols.items():
                col[a:b] = recs[name]
            self.pos = b
            return
        out = self.out[a:b]
        if self.full:  # the message bytes of each record as they are (one pass)
            _rows_bytes(out)[:, TABLE_PREFIX:] = _rows_bytes(recs)[:, RECORD_PREFIX:]
        else:
            for name in self.names:
                out[name] = recs[name]
        out["log_time_ns"] = recs["log_time_ns"]
        self.pos = b

    def table(self) -> Any:
        """The rows filled, in log-time order (ties keep file order): a table, or with
        ``columns`` a dict of the columns."""
        rows: Any = slice(self.pos)
        t = (self.out if self.cols is None else self.cols)["log_time_ns"][rows]
        if len(t) > 1 and np.any(t[1:] < t[:-1]):
            rows = np.argsort(t, kind="stable")  # within the filled rows
        if self.cols is None:
            return self.out[rows]
        if isinstance(rows, slice):
            return {k: v[rows] for k, v in self.cols.items()}
        return {k: column_major(v[rows]) for k, v in self.cols.items()}


def _empty_column(n: int, dt: np.dtype) -> np.ndarray:
    """An uninitialized column of ``n`` values of ``dt`` (a field's dtype; ``(k,)``-shaped
    for an array field): (n, k) and column-major, each element's values contiguous."""
    if not dt.shape:
        return np.empty(n, dt)
    return np.moveaxis(np.empty((*dt.shape, n), dt.base), -1, 0)


def column_major(a: np.ndarray) -> np.ndarray:
    """``a`` (n values, each a scalar or an array) as :meth:`Log.columns` gives a column:
    contiguous, and for an array field, ``(n, k)`` with each element's column (a chamber's
    ``[:, j]``) contiguous: a view of a ``(k, n)`` array. A writer of columnar files (Parquet,
    Arrow, .mat) then takes every element's column as it is, with no strided copy."""
    if a.ndim == 1:
        return np.ascontiguousarray(a)
    out = _empty_column(len(a), np.dtype((a.dtype, a.shape[1:])))
    out[...] = a
    return out


def split(table: np.ndarray) -> dict[str, np.ndarray]:
    """A table's columns, each its own array (:func:`column_major`: what ``Log.columns``
    gives)."""
    return {k: column_major(table[k]) for k in table.dtype.names or ()}


def from_messages(
    layout: Layout,
    items: Iterable[tuple[int, bytes]],
    warn: Callable,
    fields: tuple[str, ...] | None = None,
) -> Any:
    """A table from ``(log_time_ns, message bytes)`` pairs (the stream reader's way, for a
    file without an index); messages of the wrong length are left out and counted."""
    times: list[int] = []
    datas: list[bytes] = []
    bad = 0
    n = layout.length
    for t, d in items:
        if len(d) == n and bytes(d[:4]) == HEADER:
            times.append(t)
            datas.append(bytes(d))
        else:
            bad += 1
    arr = layout.unpack(b"".join(datas)) if datas else np.zeros(0, dtype=layout.dtype())
    full = np.zeros(len(arr), dtype=table_dtype(layout))
    if len(arr):
        _rows_bytes(full)[:, TABLE_PREFIX:] = _rows_bytes(arr)
    full["log_time_ns"] = np.asarray(times, dtype=np.int64)
    if bad:
        warn(f"{layout.name}: {bad} message(s) of the wrong shape (length) left out")
    if fields is None:
        return full
    out = np.empty(len(full), dtype=table_dtype(layout, fields))
    for name in out.dtype.names or ():
        out[name] = full[name]
    return out


def in_span(got: Any, span: Span | None) -> Any:
    """The rows of a table (or of :meth:`Log.columns`' dict) whose ``log_time_ns`` is in
    ``span`` (ns, both ends included; None: all of them, as they are)."""
    if span is None:
        return got
    t = got["log_time_ns"]
    keep = (t >= span[0]) & (t <= span[1])
    if keep.all():
        return got
    if isinstance(got, dict):
        return {k: column_major(v[keep]) for k, v in got.items()}
    # whole rows, their padding (the CDR header's place) too: every byte stays defined
    return _rows_bytes(got)[keep].reshape(-1).view(got.dtype)


def indexed_table(
    path: Path,
    summary: Any,
    topic: str,
    layout: Layout,
    warn: Callable[[str], None],
    fields: tuple[str, ...] | None = None,
    columns: bool = False,
    span: Span | None = None,
) -> Any:
    """Every message of the binary ``topic`` of a finished log as one table (see the module
    docstring); a damaged chunk is skipped and reported through ``warn``. ``fields``: those
    columns alone (:func:`table_dtype`; the chunks are read all the same). ``columns``: the
    table's columns as a dict of arrays, each copied once from the chunks. ``span``: only the
    rows whose log time is in it; the chunks outside it are not read."""
    table_dtype(layout, fields)  # a field the layout lacks: KeyError, nothing read
    cid = next(c for c, ch in summary.channels.items() if ch.topic == topic)
    chunks = [
        ci for ci in summary.chunk_indexes if cid in ci.message_index_offsets and overlaps(ci, span)
    ]
    chunks.sort(key=lambda c: (c.message_start_time, c.chunk_start_offset))
    decompress = decompressor()
    size = path.stat().st_size
    rd = record_dtype(layout)
    bad = 0
    with open(path, "rb") as fh, mapped(fh) as f:
        plan = []  # the message indexes first (small): the table's size, allocated once
        for ci in chunks:
            try:
                pairs = message_index(f, ci.message_index_offsets[cid], size, cid)
            except Exception as e:  # noqa: BLE001 - a damaged chunk: skip it, say so
                warn(f"chunk at offset {ci.chunk_start_offset} skipped: {err(e)}")
                continue
            if len(pairs):
                plan.append((ci, pairs))
        fill = _Filler(layout, fields, sum(len(p) for _, p in plan), columns)
        for ci, pairs in plan:
            raw = read_chunk(f, ci, size, decompress, warn)
            if raw is None:
                continue
            recs, b = gather(raw, pairs[:, 1].astype(np.int64), cid, layout, rd)
            bad += b
            fill.add(recs)
            del recs, raw  # the chunk's bytes go before the next is read
    if bad:
        warn(
            f"{topic}: {bad} message(s) of the wrong shape left out (not {layout.length}-byte "
            f"{layout.name} records)"
        )
    return in_span(fill.table(), span)
