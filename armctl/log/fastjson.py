"""Columns of fixed-layout JSON messages read with numpy, without decoding each message.

armctl's writer makes compact JSON with its keys in a fixed order (``{"sample":1,
"t_mono_ns":2,...}``). For the topics analysis reads in bulk, a *layout* says exactly which
bytes each message holds: literal pieces (keys, punctuation, constant strings), integers and
lists of numbers between them. A batch of messages is a uint8 matrix (a row holds the first
bytes of one message). The ends of the integers and lists are found row by row
(``np.strings.find``), the literals are compared at each row's own column, and the integers
(digits only, no leading zero, at most 18 of them) are read eight digits per 64-bit word.
Lists are found by their ``]`` and decoded by one orjson call per batch over a flat
``[x,y,z,"|",...]`` array, after a check that they hold only the bytes of numbers, nulls and
commas; the ``"|"`` after each list shows a list of another length.

A layout either holds for every message of the batch (then its columns are exactly what
decoding each message would give) or it says so (``None``) and the caller takes the general
path: any other key order, spacing, a message of another shape, a number orjson refuses, a
list of the wrong length.

The layouts (:data:`STATE_TIPS`, :data:`COMMANDS`, :data:`MEASURED`,
:func:`markers_layout`) give, per batch of messages, a tuple of column arrays (log times
included) or None.

The C parser (``_fastjson.c``, built at install when a compiler is there; :func:`has_c_parser`)
reads the same layouts straight from a chunk, message by message, with no copy into a matrix:
each layout also has a :class:`Program`, made here from the same literal pieces as its numpy
extract, and :func:`c_columns` gives the same columns as the extract for the messages it
accepts, or None (a message the layout does not fit, or a number the parser does not convert
exactly: then the numpy extract reads those messages). ``ARMCTL_FASTJSON_C=0`` in the
environment (or ``_c = None`` here) leaves the C parser out.
"""

from __future__ import annotations

import os
import struct
from collections.abc import Callable
from typing import Any

import numpy as np
import orjson

try:
    from armctl.log import _fastjson as _c  # type: ignore[attr-defined]
except ImportError:  # no compiler at install time: the numpy layouts only
    _c = None
if os.environ.get("ARMCTL_FASTJSON_C", "1") == "0":  # the numpy layouts, C parser or not
    _c = None

Part = tuple[np.ndarray, ...]
Extract = Callable[[np.ndarray, np.ndarray, np.ndarray], "Part | None"]
Layout = tuple[Extract, int, "Program"]  # (numpy extract, row width in bytes, C program)

LIST_BYTES = b"0123456789.eE+-nul,"  # inside a list of numbers or nulls
PAD_ROWS = 4  # rows after the last one (a row's window may run into them)
MAX_INT_DIGITS = 18  # longer integers are left to the general path (int64, exactly)
COMMA, CLOSE = ord(","), ord("]")
_SEP = b',"|",'  # after each list, in place of its "]"

_ZEROS = np.uint64(0x3030303030303030)  # eight "0"
_HIGH = np.uint64(0xF0F0F0F0F0F0F0F0)
_SIXES = np.uint64(0x0606060606060606)
# _MASKS[k]: the last k bytes of a little-endian word (the word's most significant bytes)
_MASKS = np.array([((1 << 64) - 1) ^ ((1 << (8 * (8 - k))) - 1) for k in range(9)], np.uint64)
_strings: Any = getattr(np, "strings", None) or np.char  # numpy < 2: the slower np.char


class _No(Exception):
    """The layout does not hold for this batch."""


def rows_at(raw: bytes, starts: np.ndarray, width: int, out: np.ndarray | None = None) -> Any:
    """``(n, width)`` uint8: the ``width`` bytes of ``raw`` from each start (zeros past its
    end), into ``out`` if given. One copy per row, no per-byte index."""
    n, size = len(starts), len(raw)
    out = np.zeros((n, width), np.uint8) if out is None else out
    if not n:
        return out
    high = starts > size - width
    if not high.any():
        view = np.ndarray((size - width + 1,), f"V{width}", buffer=raw, strides=(1,))
        out[:] = view[starts].view(np.uint8).reshape(n, width)
        return out
    low = ~high
    if low.any():
        view = np.ndarray((size - width + 1,), f"V{width}", buffer=raw, strides=(1,))
        out[low] = view[starts[low]].view(np.uint8).reshape(-1, width)
    frm = int(starts[high].min())
    tail = raw[frm:] + bytes(width)
    view = np.ndarray((len(tail) - width + 1,), f"V{width}", buffer=tail, strides=(1,))
    out[high] = view[starts[high] - frm].view(np.uint8).reshape(-1, width)
    return out


def _need(cond: Any) -> None:
    if not bool(np.all(cond)):
        raise _No


class _Rows:
    """A batch: ``m`` (n, W) uint8 with PAD_ROWS spare rows after, the messages' lengths,
    and ``s``, the rows as bytes strings for ``np.strings``."""

    def __init__(self, m: np.ndarray, lengths: np.ndarray) -> None:
        self.m = m
        self.n = len(lengths)
        self.width = m.shape[1]
        self.lengths = lengths
        self.s = m[: self.n].view(f"S{self.width}").reshape(-1)

    def find(self, sub: bytes, start: Any) -> np.ndarray:
        """Where ``sub`` first is in each row from ``start`` (-1: nowhere in the row)."""
        return np.asarray(_strings.find(self.s, sub, start), dtype=np.int64)

    def lit(self, text: bytes, start: Any) -> None:
        """Every row has ``text`` at column ``start`` (its own, if an array)."""
        if isinstance(start, int):
            if start + len(text) > self.width:
                raise _No
            _need(self.m[: self.n, start : start + len(text)] == np.frombuffer(text, np.uint8))
        else:
            _need(np.asarray(_strings.startswith(self.s, text, start)))

    def has(self, text: bytes, start: np.ndarray) -> np.ndarray:
        """Which rows have ``text`` at their column ``start``."""
        return np.asarray(_strings.startswith(self.s, text, start), dtype=bool)

    def ints(
        self, lo: np.ndarray, hi: np.ndarray, signed: bool = False, rows: np.ndarray | None = None
    ) -> np.ndarray:
        """The integers in columns [lo, hi) of each row (of ``rows``, a mask; ``signed``: a
        ``-`` may lead): JSON integers (no leading zero), at most MAX_INT_DIGITS digits. Read
        8 digits at a time, each 8 bytes as one 64-bit word (the bytes before the integer
        taken as zeros)."""
        flat = self.m.reshape(-1)
        base = np.arange(self.n, dtype=np.int64) * self.width
        if rows is not None:
            lo, hi, base = lo[rows], hi[rows], base[rows]
        if (lo < 8).any() or (hi > self.width).any():
            raise _No
        neg = np.zeros(len(base), dtype=bool)
        if signed:
            neg = (flat[base + lo] == ord("-")) & (hi - lo > 1)
        d0 = lo + neg  # the first digit's column
        n_dig = hi - d0
        _need((n_dig > 0) & (n_dig <= MAX_INT_DIGITS))
        _need(~((flat[base + d0] == ord("0")) & (n_dig > 1)))  # a leading zero: not JSON
        words = np.ndarray((len(flat) - 7,), "<u8", buffer=flat, strides=(1,))
        value = np.zeros(len(base), dtype=np.uint64)
        for j in range(-(-int(n_dig.max()) // 8)):  # the words ending at hi, hi - 8, ...
            x = words[base + hi - 8 * (j + 1)]
            keep = np.clip(n_dig - 8 * j, 0, 8)  # digits in this word (its last bytes)
            mask = _MASKS[keep]
            x = (x & mask) | (_ZEROS & ~mask)
            _need(((x & _HIGH) == _ZEROS) & (((x + _SIXES) & _HIGH) == _ZEROS))
            x = x - _ZEROS
            x = (x * np.uint64(10) + (x >> np.uint64(8))) & np.uint64(0x00FF00FF00FF00FF)
            x = (x * np.uint64(100) + (x >> np.uint64(16))) & np.uint64(0x0000FFFF0000FFFF)
            x = (x * np.uint64(10000) + (x >> np.uint64(32))) & np.uint64(0xFFFFFFFF)
            value += x * np.uint64(10 ** (8 * j))
        v = value.astype(np.int64)
        return np.where(neg, -v, v)

    def lists(
        self,
        spans: list[tuple[np.ndarray, np.ndarray]],
        width: int | None,
        rows: np.ndarray | None,
    ) -> np.ndarray:
        """(m, len(spans), k) float: per row (of ``rows``, a mask), the lists whose inner
        bytes are [start, stop) for each (start, stop) of ``spans`` (the ``]`` at stop, no
        quote inside: the callers check), null -> NaN; all as long as ``width`` (None: as the
        first). One orjson call."""
        flat = self.m.reshape(-1)
        base = np.arange(self.n, dtype=np.int64) * self.width
        cols, masks = [], []
        for start, stop in spans:
            at, span = base + start, stop - start
            if rows is not None:
                at, span = at[rows], span[rows]
            w = int(span.max()) + len(_SEP)
            if w > self.width:
                raise _No
            view = np.ndarray((len(flat) - w + 1,), f"V{w}", buffer=flat, strides=(1,))
            g = view[at].view(np.uint8).reshape(len(at), w)
            end = np.arange(len(at), dtype=np.int64) * w + span
            gf = g.reshape(-1)
            for j, byte in enumerate(_SEP):  # the list's "]" and what follows: ,"|",
                gf[end + j] = byte
            cols.append(g)
            masks.append(
                np.arange(w, dtype=np.int16) < (span + len(_SEP)).astype(np.int16)[:, None]
            )
        m = len(cols[0])
        n = m * len(spans)  # lists
        if len(cols) == 1:
            text = bytes(cols[0][masks[0]].data)
        else:
            text = bytes(np.concatenate(cols, axis=1)[np.concatenate(masks, axis=1)].data)
        if text.translate(None, LIST_BYTES + b'"|'):  # a "|" of a list: orjson refuses it
            raise _No
        items = orjson.loads(b"[" + text[:-1] + b"]")
        k = len(items) // n - 1 if width is None else width
        if len(items) != n * (k + 1) or items[k :: k + 1].count("|") != n:
            raise _No
        del items[k :: k + 1]
        return np.array(items, dtype=float).reshape(m, len(spans), k)


def _int_ends(r: _Rows, lead: int, seps: list[int]) -> list[np.ndarray]:
    """The column of the comma ending each of the leading integers: the first after column
    ``lead``, the next after it plus ``seps[0]`` (the literal between them), ..."""
    ends: list[np.ndarray] = []
    for k, sep in enumerate([0, *seps]):
        at = lead if k == 0 else ends[-1] + sep
        e = r.find(b",", at)
        _need(e > at)
        ends.append(e)
    return ends


# the literal pieces of the layouts (the numpy extracts and the C programs both use these)
_SAMPLE = b'{"sample":'  # every layout's start
_T_MONO = b',"t_mono_ns":'
_STEP = b',"step_index":'
_KPA = b',"kpa":['
_COMMAND_END = b"]}"
_LATENESS = b'],"lateness_ns":'
_RETRIES = b',"faults":[],"retries":'
_MEASURED_ENDS = (b"}", b',"confirmed":true}', b',"confirmed":false}')
_MEASURED = b',"source":"measured","tip_mm":['
_COMMANDED = b',"source":"commanded","tip_mm":['
_SEGMENTS = b'],"segments":'
_MARKER_NEXT = b"]},"  # after a marker's position, before the next one's item
_MARKERS_END = b"]}]}"


# The C parser's program: records of four int32 (op, a, b, c); see _fastjson.c
_LIT, _INT, _SELECT, _LIST, _CHOICE, _END = 1, 2, 3, 4, 5, 6
_SIGNED, _LAZY, _BRACE = 1, 2, 4
Step = tuple[Any, ...]


def lit(text: bytes) -> Step:
    """These bytes."""
    return ("lit", text)


def integer(col: int = -1, signed: bool = False, brace: bool = False, lazy: bool = False) -> Step:
    """An integer up to the first ``,`` (``brace``: or ``}``) as :meth:`_Rows.ints` reads it,
    into int column ``col`` (-1: checked, not kept). ``lazy``: checked only in the messages
    kept (see :func:`select`); in the others only that it has no ``"`` (the state layout)."""
    return ("int", col, _SIGNED * signed | _BRACE * brace | _LAZY * lazy)


def select(keep: bytes, skip: bytes) -> Step:
    """``keep`` here: the message is read; ``skip``: only its layout is checked."""
    return ("select", keep, skip)


def numbers(col: int, k: int | None = None) -> Step:
    """A list's numbers or nulls up to its ``]``, ``k`` of them (None: as many as the first
    message's), appended to float column ``col``'s row."""
    return ("list", col, -1 if k is None else k)


def choice(*texts: bytes) -> Step:
    """One of these bytes (none a prefix of another)."""
    return ("choice", *texts)


def end(whole: bool = True) -> Step:
    """``whole``: the message ends here; else the rest is not looked at."""
    return ("end", whole)


class Program:
    """A layout for the C parser: its steps (:func:`lit`, :func:`integer`, ...), the numpy
    layout's row width (the bytes of a message looked at) and the shape of each float
    column's row (-1: the list's length), e.g. ``(3,)`` or ``(k, 3)``."""

    def __init__(self, width: int, steps: list[Step], shapes: list[tuple[int, ...]]) -> None:
        lits: list[bytes] = []
        ops: list[tuple[int, int, int, int]] = []
        n_int = 0

        def at(*texts: bytes) -> int:
            lits.extend(texts)
            return len(lits) - len(texts)

        for step in steps:
            kind = step[0]
            if kind == "lit":
                ops.append((_LIT, at(step[1]), 0, 0))
            elif kind == "int":
                ops.append((_INT, step[1], step[2], 0))
                n_int = max(n_int, step[1] + 1)
            elif kind == "select":
                ops.append((_SELECT, at(step[1]), at(step[2]), 0))
            elif kind == "list":
                ops.append((_LIST, step[1], step[2], 0))
            elif kind == "choice":
                texts = step[1:]
                if any(a != b and b.startswith(a) for a in texts for b in texts):
                    raise ValueError("a choice between a text and its prefix")
                ops.append((_CHOICE, at(*texts), len(texts), 0))
            elif kind == "end":
                ops.append((_END, int(step[1]), 0, 0))
            else:
                raise ValueError(f"not a step: {kind!r}")
        code = struct.pack(f"={4 * len(ops)}i", *[v for op in ops for v in op])
        self.width, self.steps, self.shapes = width, steps, shapes
        self.code = (width, code, tuple(lits), n_int, len(shapes))


def has_c_parser() -> bool:
    """The C parser was built (and is not switched off)."""
    return _c is not None


def c_columns(
    program: Program, raw: bytes, starts: np.ndarray, ends: np.ndarray, lts: np.ndarray
) -> Part | None:
    """The columns of ``program``'s layout for the messages ``raw[starts[i]:ends[i]]`` (int64
    arrays) with their log times ``lts``, read by the C parser: those the numpy extract
    gives for the same messages, or None (the parser refused them, or is not built)."""
    if _c is None:
        return None
    got = _c.parse(raw, starts, ends, program.code)
    if got is None:
        return None
    n, ints, floats, widths, kept = got
    cols = [np.frombuffer(b, np.int64) for b in ints]
    for b, w, shape in zip(floats, widths, program.shapes, strict=True):
        dims = tuple(w if d == -1 else d for d in shape)
        cols.append(np.frombuffer(b, np.float64).reshape((n, *dims)))
    cols.append(lts if kept is None else lts[np.frombuffer(kept, np.bool_)])
    return tuple(cols)


def _state_tips(rows: np.ndarray, lengths: np.ndarray, lts: np.ndarray) -> Part | None:
    """``/prediction/state`` read up to ``,"segments":`` (the fields before it): (sample,
    t_mono_ns, tip (n, 3), log time) of the ``measured`` states. Every message must have
    the layout, the ``commanded`` ones too (then none of them holds ``"source":"measured"``
    before its cut, and the general path would leave them out)."""
    try:
        r = _Rows(rows, lengths)
        lead = len(_SAMPLE)
        r.lit(_SAMPLE, 0)
        e1, e2 = _int_ends(r, lead, [len(_T_MONO)])
        r.lit(_T_MONO, e1)
        _need(r.find(b'"', lead) == e1 + 1)  # no quote in the sample: the first of "t_mono_ns"
        _need(r.find(b'"', e1 + len(_T_MONO)) == e2 + 1)  # nor in t_mono_ns
        meas = r.has(_MEASURED, e2)
        _need(meas | r.has(_COMMANDED, e2))
        p = np.where(meas, e2 + len(_MEASURED), e2 + len(_COMMANDED))  # after the tip's [
        e3 = r.find(b"]", p)
        _need(e3 > p)
        _need(r.find(b'"', p) == e3 + 2)  # none in the tip: the first is the one of "segments"
        r.lit(_SEGMENTS, e3)
        _need(e3 + len(_SEGMENTS) <= np.minimum(r.lengths, r.width))
        if not meas.any():
            return None
        s = r.ints(np.full(r.n, lead), e1, rows=meas)  # (the commanded ones are not decoded)
        t = r.ints(e1 + len(_T_MONO), e2, rows=meas)
        tip = r.lists([(p, e3)], 3, meas)[:, 0, :]
        return s, t, tip, lts[meas]
    except (_No, ValueError, OverflowError, orjson.JSONDecodeError):
        return None


def _pressures_lead(r: _Rows, keys: list[bytes]) -> tuple[list[np.ndarray], Any, np.ndarray]:
    """A pressure message's start ``{"sample":I,K1:I,...,"kpa":[``, ``keys`` the literals
    after each integer but the last: (the integers' ends, where the kpa list's numbers start,
    the column of its ``]``)."""
    r.lit(_SAMPLE, 0)
    ends = _int_ends(r, len(_SAMPLE), [len(k) for k in keys])
    for k, e in zip(keys, ends, strict=False):
        r.lit(k, e)
    r.lit(_KPA, ends[-1])
    p = ends[-1] + len(_KPA)
    close = r.find(b"]", p)
    _need(close > p)
    return ends, p, close


def _commands(rows: np.ndarray, lengths: np.ndarray, lts: np.ndarray) -> Part | None:
    """``/pressure/command``: (sample, t_mono_ns, step_index, kpa (n, k), log time); every
    message ``{"sample":..,"t_mono_ns":..,"step_index":..,"kpa":[k numbers]}``, the same k."""
    try:
        r = _Rows(rows, lengths)
        (e1, e2, e3), p, e4 = _pressures_lead(r, [_T_MONO, _STEP])
        q = r.find(b'"', p)
        _need((q < 0) | (q > e4))
        r.lit(_COMMAND_END, e4)
        _need((e4 + len(_COMMAND_END) == r.lengths) & (r.lengths <= r.width))
        s = r.ints(np.full(r.n, len(_SAMPLE)), e1)
        t = r.ints(e1 + len(_T_MONO), e2)
        si = r.ints(e2 + len(_STEP), e3, signed=True)
        return s, t, si, r.lists([(p, e4)], None, None)[:, 0, :], lts
    except (_No, ValueError, OverflowError, orjson.JSONDecodeError):
        return None


def markers_layout(first: bytes) -> Layout | None:
    """The layout of ``/markers/measured`` messages like ``first`` (the topic's first
    message): ``{"sample":..,"t_mono_ns":..,"source":S,"markers":[{"name":N1,
    "position_mm":[x,y,z]},...]}`` with the same source and marker names (in the same order)
    as ``first``; None if ``first`` is not like that. The extract gives (sample, t_mono_ns,
    positions (n, k, 3), log time); the names are ``marker_names(first)``."""
    names = marker_names(first)
    if names is None:
        return None
    try:
        src = orjson.loads(first)["source"]
        head = b',"source":' + orjson.dumps(src) + b',"markers":['
        items = [b'{"name":' + orjson.dumps(n) + b',"position_mm":[' for n in names]
    except (orjson.JSONDecodeError, orjson.JSONEncodeError, TypeError, KeyError):
        return None
    k = len(names)
    width = 8 * (-(-(64 + len(head) + sum(len(i) for i in items) + k * 84) // 8))
    steps = [lit(_SAMPLE), integer(0), lit(_T_MONO), integer(1), lit(head + items[0])]
    for j in range(k):
        steps += [numbers(0, 3), lit(_MARKERS_END if j == k - 1 else _MARKER_NEXT + items[j + 1])]
    program = Program(width, [*steps, end()], [(k, 3)])

    def extract(rows: np.ndarray, lengths: np.ndarray, lts: np.ndarray) -> Part | None:
        try:
            r = _Rows(rows, lengths)
            r.lit(_SAMPLE, 0)
            e1, e2 = _int_ends(r, len(_SAMPLE), [len(_T_MONO)])
            r.lit(_T_MONO, e1)
            r.lit(head + items[0], e2)
            p = e2 + len(head) + len(items[0])
            spans = []
            for j in range(k):
                e = r.find(b"]", p)
                _need(e > p)
                q = r.find(b'"', p)
                nxt = _MARKERS_END if j == k - 1 else _MARKER_NEXT + items[j + 1]
                if j == k - 1:
                    _need((q < 0) | (q > e))
                else:
                    _need(q == e + 4)  # none in the list: the first is the one of "name"
                r.lit(nxt, e)
                spans.append((p, e))
                p = e + len(nxt)
            _need((p == r.lengths) & (r.lengths <= r.width))
            pos = r.lists(spans, 3, None)
            s = r.ints(np.full(r.n, len(_SAMPLE)), e1)
            return s, r.ints(e1 + len(_T_MONO), e2), pos, lts
        except (_No, ValueError, OverflowError, orjson.JSONDecodeError):
            return None

    return extract, width, program


def marker_names(first: bytes) -> list[str] | None:
    """The marker names of a markers message of the layout of :func:`markers_layout`."""
    try:
        o = orjson.loads(first)
    except orjson.JSONDecodeError:
        return None
    if not isinstance(o, dict) or list(o) != ["sample", "t_mono_ns", "source", "markers"]:
        return None
    marks = o["markers"]
    if not isinstance(o["source"], str) or not isinstance(marks, list) or not marks:
        return None
    names = []
    for m in marks:
        if not isinstance(m, dict) or list(m) != ["name", "position_mm"]:
            return None
        if not isinstance(m["name"], str):
            return None
        names.append(m["name"])
    return names


def _measured(rows: np.ndarray, lengths: np.ndarray, lts: np.ndarray) -> Part | None:
    """``/pressure/measured``: (sample, t_mono_ns, kpa (n, k), log time); every message
    ``{"sample":..,"t_mono_ns":..,"kpa":[k numbers or nulls],"lateness_ns":..,"faults":[],
    "retries":..}`` with ``,"confirmed":true|false`` or not before the end, the same k, the
    whole message in the row (a fault named, another key, a longer message: None)."""
    try:
        r = _Rows(rows, lengths)
        _need(r.lengths <= r.width)
        (e1, e2), p, e3 = _pressures_lead(r, [_T_MONO])
        q = r.find(b'"', p)
        _need(q == e3 + 2)  # none in the list: the first is the one of "lateness_ns"
        r.lit(_LATENESS, e3)
        a = e3 + len(_LATENESS)
        e4 = r.find(b",", a)
        _need(e4 > a)
        r.ints(a, e4, signed=True)  # digits only (the value is not used)
        r.lit(_RETRIES, e4)
        b = e4 + len(_RETRIES)
        c, z = r.find(b",", b), r.find(b"}", b)
        e5 = np.where((c > 0) & (c < z), c, z)
        _need(e5 > b)
        r.ints(b, e5)
        ends = np.zeros(r.n, dtype=bool)
        for end in _MEASURED_ENDS:  # "}", or ',"confirmed":true}' or false, then the end
            ends |= r.has(end, e5) & (e5 + len(end) == r.lengths)
        _need(ends)
        s = r.ints(np.full(r.n, len(_SAMPLE)), e1)
        t = r.ints(e1 + len(_T_MONO), e2)
        return s, t, r.lists([(p, e3)], None, None)[:, 0, :], lts
    except (_No, ValueError, OverflowError, orjson.JSONDecodeError):
        return None


_STATE_STEPS = [  # the commanded states: their layout checked, nothing read
    lit(_SAMPLE),
    integer(0, lazy=True),
    lit(_T_MONO),
    integer(1, lazy=True),
    select(_MEASURED, _COMMANDED),
    numbers(0, 3),
    lit(_SEGMENTS),
    end(whole=False),
]
_COMMAND_STEPS = [
    lit(_SAMPLE),
    integer(0),
    lit(_T_MONO),
    integer(1),
    lit(_STEP),
    integer(2, signed=True),
    lit(_KPA),
    numbers(0),
    lit(_COMMAND_END),
    end(),
]
_MEASURED_STEPS = [
    lit(_SAMPLE),
    integer(0),
    lit(_T_MONO),
    integer(1),
    lit(_KPA),
    numbers(0),
    lit(_LATENESS),
    integer(signed=True),  # lateness_ns, retries: checked, not kept
    lit(_RETRIES),
    integer(brace=True),
    choice(*_MEASURED_ENDS),
    end(),
]
STATE_TIPS: Layout = (_state_tips, 224, Program(224, _STATE_STEPS, [(3,)]))
COMMANDS: Layout = (_commands, 224, Program(224, _COMMAND_STEPS, [(-1,)]))
MEASURED: Layout = (_measured, 256, Program(256, _MEASURED_STEPS, [(-1,)]))
