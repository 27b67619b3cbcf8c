"""Columns of fixed-layout JSON messages read with numpy, without decoding each message.

armctl's writer makes compact JSON with its keys in a fixed order (``{"sample":1,
"t_mono_ns":2,...}``). For the topics analysis reads in bulk, a *layout* says exactly which
bytes each message holds: literal pieces (keys, punctuation, constant strings) and tokens
between them (an integer, or a list of numbers in brackets). :class:`Cursor` checks a layout
on many messages at once (each message is a row of a uint8 matrix: its first bytes) and
finds where each token is; the tokens are then decoded by one orjson call per kind over a
flat ``[tok,tok,...]`` array, after a check that they hold only the bytes their kind may
hold. A layout either holds for every message of the batch (then the columns are exactly
what decoding each message would give) or the layout says so (``None``) and the caller takes
the general path: any other key order, spacing, a message of another shape, a number orjson
refuses, a list of the wrong length.

The layouts (:data:`STATE_TIPS`, :data:`COMMANDS`, :func:`markers_layout`) give, per batch
of messages, a tuple of column arrays (log times included) or None.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import orjson

Part = tuple[np.ndarray, ...]
Extract = Callable[[np.ndarray, np.ndarray, np.ndarray], "Part | None"]
Layout = tuple[Extract, int]  # (extract, row width in bytes)

INT_BYTES = b"-0123456789"  # an integer token (orjson checks the grammar)
LIST_BYTES = b"0123456789.eE+-nul,"  # inside a list of numbers or nulls
PAD_ROWS = 4  # zero rows after the last one (windows near the end stay inside)
MAX_INT_BYTES = 18  # longer integer tokens are left to the general path (int64, exactly)
QUOTE, COMMA, CLOSE = ord('"'), ord(","), ord("]")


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


_strings: Any = getattr(np, "strings", None) or np.char  # numpy < 2: the slower np.char


def _find(text: np.ndarray, sub: bytes, start: int) -> np.ndarray:
    """Where ``sub`` first occurs in each bytes item of ``text`` from ``start`` (-1: nowhere)."""
    return np.asarray(_strings.find(text, sub, start), dtype=np.int64)


def _words(text: bytes) -> tuple[np.ndarray, np.ndarray]:
    """``text`` as little-endian 64-bit words and the mask of the bytes it fills."""
    k = -(-len(text) // 8)
    pad = text + bytes(8 * k - len(text))
    mask = b"\xff" * len(text) + bytes(8 * k - len(text))
    return np.frombuffer(pad, "<u8"), np.frombuffer(mask, "<u8")


def _same(g: np.ndarray, text: bytes) -> np.ndarray:
    """Rows of ``g`` (n, >= len(text) rounded up to 8 bytes) that start with ``text``."""
    words, mask = _words(text)
    w = g[:, : 8 * len(words)].view("<u8")
    hit = (w[:, 0] & mask[0]) == words[0]
    for j in range(1, len(words)):
        hit &= (w[:, j] & mask[j]) == words[j]
    return hit


class Span:
    """Where a token lies in each row (offset, length), and the window it was found in
    (``g``, the token from column ``k``)."""

    __slots__ = ("g", "k", "length", "start")

    def __init__(self, start: np.ndarray, length: np.ndarray, g: np.ndarray, k: int) -> None:
        self.start, self.length, self.g, self.k = start, length, g, k


class Cursor:
    """Walks a layout over ``rows`` (at least n + PAD_ROWS rows of W bytes; row i holds the
    first W bytes of message i, whose length is ``lengths[i]``). ``ok`` says which rows still
    match; ``pos`` is each row's offset."""

    def __init__(self, rows: np.ndarray, lengths: np.ndarray) -> None:
        self.n = len(lengths)
        self.width = rows.shape[1]
        self.flat = rows.reshape(-1)
        self.spare = (rows.shape[0] - self.n) * self.width  # bytes after the last row
        self.base = np.arange(self.n, dtype=np.int64) * self.width
        self.lengths = lengths.astype(np.int64)
        self.pos = np.zeros(self.n, dtype=np.int64)
        self.ok = np.ones(self.n, dtype=bool)
        self.rows = np.arange(self.n, dtype=np.int64)

    def window(self, width: int, rows: np.ndarray | None = None) -> np.ndarray:
        """(n, width) bytes of every row (of ``rows``, a mask) from its offset ``pos`` (a
        row's bytes are followed by the next row's); ``width`` rounded up to 8 bytes."""
        width = 8 * (-(-width // 8))
        if width > self.spare:
            raise ValueError(f"a window of {width} bytes (at most {self.spare})")
        where = self.base + np.minimum(self.pos, self.width)
        if rows is not None:
            where = where[rows]
        view = np.ndarray(
            (len(self.flat) - width + 1,), f"V{width}", buffer=self.flat, strides=(1,)
        )
        return view[where].view(np.uint8).reshape(len(where), width)

    def lit(self, text: bytes) -> None:
        """The bytes ``text`` come next."""
        self.ok &= _same(self.window(len(text)), text)
        self.pos += len(text)

    def choice(self, texts: list[bytes]) -> np.ndarray:
        """One of ``texts`` comes next: its index per row (-1: none, the row fails)."""
        g = self.window(max(len(t) for t in texts))
        which = np.full(self.n, -1, dtype=np.int64)
        step = np.zeros(self.n, dtype=np.int64)
        for k, t in enumerate(texts):
            hit = (which < 0) & _same(g, t)
            which[hit] = k
            step[hit] = len(t)
        self.ok &= which >= 0
        self.pos += step
        return which

    def token(
        self, lead: bytes, end: int, width: int, *, quotes: bool = False, wide: int = 0
    ) -> Span:
        """The bytes ``lead``, then a non-empty token ended by the byte ``end`` (``]``: a
        list token, ``[`` ... ``]``, brackets included; else the end is not part of it and
        the token is at most MAX_INT_BYTES long): its Span. ``quotes``: the token holds no
        quote. The token and its end lie within the next ``width`` bytes after ``lead``,
        else within ``wide`` (then read again, wider)."""
        k = len(lead)
        g = self.window(k + width)
        if lead:
            self.ok &= _same(g, lead)
        n_in = self._stop(g, k, end, quotes)
        if wide > width and ((n_in == 0) & self.ok).any():  # a long token: all again, wider
            g = self.window(k + wide)
            n_in = self._stop(g, k, end, quotes)
        self.ok &= n_in > 0
        if end != CLOSE:
            self.ok &= n_in <= MAX_INT_BYTES
        start = self.pos + k
        self.pos = start + n_in
        return Span(start, n_in, g, k)

    def _stop(self, g: np.ndarray, k: int, end: int, quotes: bool) -> np.ndarray:
        """Per row: the length of the token at column ``k`` of ``g`` (its end included if a
        list), 0 if it does not end inside ``g`` (or a list does not start with ``[``)."""
        text = g.view(f"S{g.shape[1]}").reshape(-1)  # a row's last zero bytes do not matter
        lo = k + 1 if end == CLOSE else k
        at = _find(text, bytes((end,)), lo)
        got = at >= 0
        if quotes:
            q = _find(text, b'"', lo)
            got &= (q < 0) | (q > at)
        if end == CLOSE:
            got &= (at > lo) & (g[:, k] == ord("["))
            at = at + 1
        return np.where(got, at - k, 0)

    def end(self, whole: bool) -> None:
        """The layout ends here: at the message's end (``whole``), else anywhere inside it;
        either way inside the row."""
        self.ok &= self.pos <= self.width
        self.ok &= (self.pos == self.lengths) if whole else (self.pos <= self.lengths)

    @staticmethod
    def _text(spans: list[Span], keep: np.ndarray | None, inner: bool, sep: bytes) -> bytes:
        """The tokens of ``spans`` of the ``keep`` rows (all if None), row by row, each
        followed by a comma and ``sep``; ``inner``: without their first and last byte (a
        list's brackets)."""
        cols, masks = [], []
        cut = 1 if inner else 0
        for sp in spans:
            g = sp.g if keep is None else sp.g[keep]
            ln = sp.length if keep is None else sp.length[keep]
            lo = sp.k + cut
            hi = (ln - 2 * cut).astype(np.int16)  # the comma goes there
            w = int(hi.max()) + 1
            g = g[:, lo : lo + w].copy()
            g.reshape(-1)[np.arange(len(g), dtype=np.int64) * w + hi] = COMMA
            cols.append(g)
            masks.append(np.arange(w, dtype=np.int16) <= hi[:, None])
            if sep:
                cols.append(np.broadcast_to(np.frombuffer(sep, np.uint8), (len(g), len(sep))))
                masks.append(np.ones((len(g), len(sep)), dtype=bool))
        g = cols[0] if len(cols) == 1 else np.concatenate(cols, axis=1)
        mask = masks[0] if len(masks) == 1 else np.concatenate(masks, axis=1)
        return bytes(g[mask].data)

    def ints(self, spans: list[Span], keep: np.ndarray | None) -> np.ndarray | None:
        """(m, len(spans)) int64 of the integer tokens of the ``keep`` rows (None: all;
        None is returned when not all are JSON integers)."""
        text = self._text(spans, keep, False, b"")
        if text.translate(None, INT_BYTES + b","):
            return None
        items = orjson.loads(b"[" + text[:-1] + b"]")
        m = self.n if keep is None else int(np.count_nonzero(keep))
        if len(items) != m * len(spans):
            return None
        return np.array(items, dtype=np.int64).reshape(m, len(spans))

    def lists(
        self, spans: list[Span], keep: np.ndarray | None, width: int | None
    ) -> np.ndarray | None:
        """(m, len(spans), width) float of the list tokens of the ``keep`` rows, null -> NaN
        (None: a list that is not ``width`` numbers or nulls; ``width`` None: the lists are
        all as long as the first one). The lists are decoded as one flat list with a ``"|"``
        after each: a list of another length shifts the next ``"|"`` off its place."""
        m = (self.n if keep is None else int(np.count_nonzero(keep))) * len(spans)
        text = self._text(spans, keep, True, b'"|",')
        if text.translate(None, LIST_BYTES + b'"|') or text.count(b'"') != 2 * m:
            return None
        items = orjson.loads(b"[" + text[:-1] + b"]")
        k = len(items) // m - 1 if width is None else width
        if len(items) != m * (k + 1) or items[k :: k + 1].count("|") != m:
            return None
        del items[k :: k + 1]
        return np.array(items, dtype=float).reshape(m // len(spans), len(spans), k)


def _state_tips(rows: np.ndarray, lengths: np.ndarray, lts: np.ndarray) -> Part | None:
    """``/prediction/state`` read up to ``,"segments":`` (the fields before it): (sample,
    t_mono_ns, tip (n, 3), log time) of the ``measured`` states. Every message must have
    the layout, the ``commanded`` ones too (then none of them holds ``"source":"measured"``
    before its cut, and the general path would leave them out)."""
    c = Cursor(rows, lengths)
    s = c.token(b'{"sample":', COMMA, 24, quotes=True)
    t = c.token(b',"t_mono_ns":', COMMA, 24, quotes=True)
    which = c.choice([b',"source":"measured"', b',"source":"commanded"'])
    tip = c.token(b',"tip_mm":', CLOSE, 72, quotes=True, wide=200)
    c.lit(b',"segments":')
    c.end(whole=False)
    if not c.ok.all():
        return None
    keep = which == 0
    if not keep.any():
        return None
    ints = c.ints([s, t], keep)
    vals = c.lists([tip], keep, 3)
    if ints is None or vals is None:
        return None
    return ints[:, 0], ints[:, 1], vals[:, 0, :], lts[keep]


def _commands(rows: np.ndarray, lengths: np.ndarray, lts: np.ndarray) -> Part | None:
    """``/pressure/command``: (sample, t_mono_ns, step_index, kpa (n, k), log time); every
    message ``{"sample":..,"t_mono_ns":..,"step_index":..,"kpa":[k numbers]}``, the same k."""
    c = Cursor(rows, lengths)
    s = c.token(b'{"sample":', COMMA, 24)
    t = c.token(b',"t_mono_ns":', COMMA, 24)
    si = c.token(b',"step_index":', COMMA, 24)
    kpa = c.token(b',"kpa":', CLOSE, 64, wide=200)
    c.lit(b"}")
    c.end(whole=True)
    if not c.ok.all():
        return None
    ints = c.ints([s, t, si], None)
    vals = c.lists([kpa], None, None)
    if ints is None or vals is None:
        return None
    return ints[:, 0], ints[:, 1], ints[:, 2], vals[:, 0, :], lts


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
        items = [b'{"name":' + orjson.dumps(n) + b',"position_mm":' for n in names]
    except (orjson.JSONDecodeError, orjson.JSONEncodeError, TypeError, KeyError):
        return None
    k = len(names)
    width = 8 * (-(-(64 + len(head) + sum(len(i) for i in items) + k * 84) // 8))

    def extract(rows: np.ndarray, lengths: np.ndarray, lts: np.ndarray) -> Part | None:
        c = Cursor(rows, lengths)
        s = c.token(b'{"sample":', COMMA, 24)
        t = c.token(b',"t_mono_ns":', COMMA, 24)
        spans = []
        for j, item in enumerate(items):
            spans.append(c.token((head if j == 0 else b"},") + item, CLOSE, 72, wide=200))
        c.lit(b"}]}")
        c.end(whole=True)
        if not c.ok.all():
            return None
        ints = c.ints([s, t], None)
        vals = c.lists(spans, None, 3)
        if ints is None or vals is None:
            return None
        return ints[:, 0], ints[:, 1], vals, lts

    return extract, width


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


STATE_TIPS: Layout = (_state_tips, 224)
COMMANDS: Layout = (_commands, 224)
