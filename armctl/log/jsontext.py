"""JSON text of many fixed-shape messages at once, from numpy arrays (bulk log writers).

A :class:`Template` is a message whose numbers are :class:`Slot` s::

    t = Template({"sample": Slot("i", 0), "tip_mm": [Slot("mm", c, 4) for c in range(3)]})
    body, offsets, bad = t.render({"i": samples[:, None], "mm": tip_mm})
    # message r is body[offsets[r]:offsets[r + 1]]; bad[r]: write row r another way

The literal text between the slots is orjson's own output for the skeleton, so a rendered
message is byte for byte what :func:`armctl.log.writer.encode_message` writes for the same
message built as a dict with the rounded numbers (:func:`rounded`):

* an integer slot (``decimals=-1``) takes int64 values, written as integers;
* a fixed-point slot with ``decimals=d`` takes float64 values, each rounded to ``d`` places
  (``ki = rint(v * 10**d)``) and written as orjson writes the double ``ki / 10**d``: its
  shortest round-trip decimal, fixed notation from 1e-5 up (``0.00001``, ``181.1``,
  ``1.0``), ``7.3e-8`` below. A value that is not finite or has ``|ki| >= 10**15`` marks
  its message ``bad``: its text is not meaningful and the caller builds it another way;
* a slot made with ``quoted=True`` sits inside a JSON string (``"value":"123"``).

:func:`render` renders several templates per row (row r gives messages r*T ... r*T+T-1).
With ``head=(channel id, sequences, log times)`` each message is preceded by its MCAP
Message record header, so ``body`` is ready to append to a chunk.

The renderer is C (``_jsontext.c``, built at install when a compiler is there) or, without
it, numpy and orjson: both write the same bytes (tested on random values).
"""

from __future__ import annotations

import re
from typing import Any

import numpy as np
import orjson

try:
    from armctl.log import _jsontext as _c  # type: ignore[attr-defined]
except ImportError:  # no compiler at install time: the Python renderer
    _c = None

MAX_FIXED = 1e15  # |ki| below this: at most 15 significant digits, written exactly
_OPT = orjson.OPT_SERIALIZE_NUMPY
_MARK = re.compile(rb'"@@slot(\d+)@@"|@@qslot(\d+)@@')

Head = tuple[int, Any, Any]  # channel id, sequence numbers, log times (one per message)
Rendered = tuple[bytes, np.ndarray, np.ndarray]  # body, offsets (m + 1), bad (m,)


class Slot:
    """A number of a template: column ``column`` of group ``group`` (see the module doc)."""

    __slots__ = ("group", "column", "decimals", "quoted")

    def __init__(self, group: str, column: int, decimals: int = -1, quoted: bool = False):
        if decimals < -1 or decimals > 15:
            raise ValueError("decimals must be -1 (integer) or 0..15")
        self.group, self.column, self.decimals, self.quoted = group, column, decimals, quoted


def rounded(values: Any, decimals: int) -> np.ndarray:
    """The doubles a fixed-point slot writes for ``values``: ``rint(v * 10**d) / 10**d``
    (correctly rounded, 0.0 for -0.0); values it cannot hold (not finite, too large) are
    returned as they are, for orjson to write (NaN as null)."""
    v = np.asarray(values, dtype=float)
    with np.errstate(invalid="ignore", over="ignore"):
        s = np.rint(v * (10.0**decimals))
        return np.where(np.abs(s) < MAX_FIXED, s / (10.0**decimals) + 0.0, v)  # no -0.0


class Template:
    """A message skeleton with :class:`Slot` s, rendered for many rows (see the module doc)."""

    def __init__(self, skeleton: Any) -> None:
        slots: list[Slot] = []

        def mark(o: Any) -> str:
            if not isinstance(o, Slot):
                raise TypeError(f"not JSON: {type(o).__name__}")
            slots.append(o)
            return f"@@{'q' if o.quoted else ''}slot{len(slots) - 1}@@"

        text = orjson.dumps(skeleton, default=mark)
        parts = _MARK.split(text)  # literal, plain id, quoted id, literal, ...
        self.literals = tuple(parts[0::3])
        ids = zip(parts[1::3], parts[2::3], strict=True)
        if [int(a if a is not None else b) for a, b in ids] != list(range(len(slots))):
            raise ValueError("a template literal looks like a slot marker")
        self.slots = slots
        self.groups: list[str] = []
        self.widths: dict[str, int] = {}
        self.decimals: dict[str, int] = {}
        for s in slots:
            if s.group not in self.widths:
                self.groups.append(s.group)
                self.widths[s.group] = 0
                self.decimals[s.group] = s.decimals
            if s.column != self.widths[s.group] or s.decimals != self.decimals[s.group]:
                raise ValueError(
                    f"group {s.group!r}: columns must come in order 0, 1, ... with one decimals"
                )
            self.widths[s.group] += 1
        if not slots:
            raise ValueError("a template needs at least one slot")
        index = {g: i for i, g in enumerate(self.groups)}
        self._slot_bytes = np.array(
            [(index[s.group], s.column, s.decimals) for s in slots], dtype=np.int32
        ).tobytes()
        self._format = b"%b".join(lit.replace(b"%", b"%%") for lit in self.literals)

    def arrays(self, groups: dict[str, Any]) -> list[np.ndarray]:
        """The groups as C-contiguous (n, width) arrays: int64 for integer groups, float64
        for fixed-point ones; every group with the same n."""
        out = []
        n = -1
        for g in self.groups:
            dt = np.int64 if self.decimals[g] < 0 else np.float64
            a = np.ascontiguousarray(groups[g], dtype=dt)
            w = self.widths[g]
            if not (a.ndim == 2 and a.shape[1] == w) and not (a.ndim == 1 and w == 1):
                raise ValueError(f"group {g!r}: expected (n, {w}), got {a.shape}")
            a = a.reshape(len(a), w)
            if n >= 0 and len(a) != n:
                raise ValueError(f"group {g!r}: {len(a)} rows, the others {n}")
            n = len(a)
            out.append(a)
        return out

    def render(self, groups: dict[str, Any], head: Head | None = None) -> Rendered:
        """``(body, offsets, bad)`` of one message per row (see :func:`render`)."""
        return render([(self, groups)], head)

    def _texts(self, arrays: list[np.ndarray]) -> tuple[list[bytes], np.ndarray]:
        """The Python renderer for one template: (messages, bad per row)."""
        n = len(arrays[0])
        bad = np.zeros(n, dtype=bool)
        its = {}
        for g, a in zip(self.groups, arrays, strict=True):
            d = self.decimals[g]
            if d >= 0:
                with np.errstate(invalid="ignore", over="ignore"):
                    s = np.rint(a * (10.0**d))
                    ok = np.abs(s) < MAX_FIXED
                bad |= ~ok.all(axis=1)
                a = np.where(ok, s, 0.0) / (10.0**d) + 0.0  # ki is an integer: never -0.0
            its[g] = iter(orjson.dumps(a.ravel(), option=_OPT)[1:-1].split(b","))
        fmt = self._format
        rows = zip(*[its[s.group] for s in self.slots], strict=True)
        return [fmt % row for row in rows], bad


def render(items: list[tuple[Template, dict[str, Any]]], head: Head | None = None) -> Rendered:
    """``(body, offsets, bad)``: T templates (each with its groups, n rows) give n*T
    messages, row by row (row r: messages r*T ... r*T+T-1); ``head``: an MCAP Message
    record header before each (sequences and log times per message)."""
    specs = [(t, t.arrays(g)) for t, g in items]
    n = len(specs[0][1][0])
    if any(len(a[0]) != n for _, a in specs):
        raise ValueError("every template needs the same rows")
    m = n * len(specs)
    h = None
    if head is not None:
        seq = np.ascontiguousarray(head[1], dtype=np.int64).reshape(m)
        lt = np.ascontiguousarray(head[2], dtype=np.int64).reshape(m)
        h = (int(head[0]), seq, lt)
    if _c is not None:
        cspecs = tuple((t.literals, t._slot_bytes, tuple(a)) for t, a in specs)
        body, offs, bad = _c.render(cspecs, n, h)
        return body, np.frombuffer(offs, dtype=np.int64), np.frombuffer(bad, dtype=bool)
    return _render_py(specs, n, h)


def _render_py(
    specs: list[tuple[Template, list[np.ndarray]]], n: int, head: Head | None
) -> Rendered:
    """:func:`render` without the C renderer."""
    T = len(specs)
    m = n * T
    if m == 0:
        return b"", np.zeros(1, dtype=np.int64), np.zeros(0, dtype=bool)
    msgs: list[bytes] = [b""] * m
    bad = np.zeros(m, dtype=bool)
    for t, (tpl, arrays) in enumerate(specs):
        msgs[t::T], bad[t::T] = tpl._texts(arrays)
    lens = np.fromiter(map(len, msgs), np.int64, m)
    if head is not None:
        from armctl.log.mcap_file import message_headers

        parts: list[bytes] = [b""] * (2 * m)
        parts[0::2] = message_headers(head[0], head[1], head[2], lens)
        parts[1::2] = msgs
        msgs = parts
        lens = lens + 31
    offsets = np.zeros(m + 1, dtype=np.int64)
    np.cumsum(lens, out=offsets[1:])
    return b"".join(msgs), offsets, bad


def split(body: bytes, offsets: np.ndarray) -> list[bytes]:
    """The rendered messages one by one."""
    o = offsets.tolist()
    return [body[a:b] for a, b in zip(o[:-1], o[1:], strict=True)]


def has_c_renderer() -> bool:
    return _c is not None
