"""JSON messages of one fixed structure, encoded a batch at a time (``/tf``, the backbone).

A visual message's structure never changes, only its numbers. So orjson encodes the message
once, with a marker string in each number's place, and that text is cut at the markers (the
skeleton). A batch of m messages is one (m, width) byte matrix: the skeleton's pieces in
every row and, between them, each slot's numbers written by numpy in a field of one width
(4-byte words from tables of three digits; a NUL byte where a number has no character). The
matrix's bytes without their NULs are the m messages, one after another (JSON text never
holds a NUL). No dict is built and no Python runs per message or per number.

The bytes are those orjson gives for the message as a plain dict (its shortest round-trip
form of a double, ``1e-6`` below 1e-5, NaN and infinity as ``null``, ``-0.0``; an int64 as
a Python int); the tests check it. A float slot is written by numpy when its numbers are on
a decimal grid (``decimals``: the caller rounded them with ``np.round(x, decimals)``), where
that shortest form is the grid's decimal with its trailing zeros cut. A batch with a number
off its grid or beyond 1e15 steps of it (never, for a prediction) has its numbers formatted
by orjson instead (one call for the batch), the same bytes either way.

    sk = Skeleton(msg, ints=["sec", "nsec"], floats=["x0", "y0", ...], decimals=6)
    # msg holds Skeleton.mark(name) where each number goes
    datas = sk.render(ints, floats)      # (m, 2) int64, (m, n_float) float64 -> m messages

An integer slot may also stand inside a string (its digits: :meth:`Skeleton.text`), and a
slot may occur several times (one timestamp for every transform).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import orjson

from armctl.log.writer import encode_message

_NUMPY = orjson.OPT_SERIALIZE_NUMPY
_GRID_STEPS = 10**15  # a grid number's steps at most this: its digits fit a double exactly
_POW10 = 10 ** np.arange(20, dtype=np.uint64)  # 1 .. 1e19 (uint64)
_THOUSAND = np.uint64(1000)
_ZERO, _DOT, _MINUS, _E = (ord(c) for c in "0.-e")
_NULL = np.frombuffer(b"null", np.uint8)


def _words(texts: list[bytes]) -> np.ndarray:
    """Little-endian 4-byte words ``[0, c0, c1, c2]`` of 3-character texts (NUL: unused)."""
    return np.frombuffer(b"".join(b"\0" + t for t in texts), "<u4").copy()


# Numbers are written in 4-byte words, three digits a word after a byte for the sign or the
# point; a NUL byte is a place the number does not use (dropped with every other at the end).
_TEXT3 = [b"%03d" % v for v in range(1000)]
_FULL = _words(_TEXT3)  # "007"
_LEAD = _words([t.lstrip(b"0").rjust(3, b"\0") if v else b"\0\0" + b"0" for v, t in
                enumerate(_TEXT3)])  # fmt: skip  # the leading group: "\0\0" "7"
_TRIM = _words([t.rstrip(b"0").ljust(3, b"\0") for t in _TEXT3])  # the last: "07" "\0"
_ZEROS3 = np.array([3] + [len(t) - len(t.rstrip(b"0")) for t in _TEXT3[1:]])  # trailing 0s
# a fraction's group g: trimmed at [g] if no non-zero group follows it, else in full at
# [1000 + g] (its trailing zeros then are not the fraction's)
_GROUPS = np.uint64(1000)
_TRIM_FULL = np.concatenate([_TRIM, _FULL])
_ZEROS_TRIM = np.concatenate([_ZEROS3, np.zeros(1000, _ZEROS3.dtype)])


def _mark(name: str, kind: str = "N") -> str:
    return f"@@{kind}:{name}@@"


def _digit_count(a: np.ndarray) -> np.ndarray:
    """Decimal digits of each uint64 (1 for 0)."""
    return np.maximum(np.searchsorted(_POW10, a, side="right"), 1)


def _groups(a: np.ndarray, n: int) -> list[np.ndarray]:
    """The ``n`` groups of three digits of uint64 ``a`` (< 1000**n), the first first."""
    out = []
    for _ in range(n - 1):
        q = a // _THOUSAND
        out.append(a - q * _THOUSAND)
        a = q
    out.append(a)
    return out[::-1]


def _int_words(a: np.ndarray, words: np.ndarray, first: int, n: int) -> None:
    """Integer digits of uint64 ``a`` (no leading zeros; "0" for 0) into columns
    ``first .. first + n - 1`` of ``words`` (their first bytes left as they are)."""
    started = np.zeros(len(a), dtype=bool)  # a non-zero group came before
    groups = _groups(a, n)
    for i, g in enumerate(groups):
        if i == n - 1:
            w = _LEAD.take(g) if i == 0 else np.where(started, _FULL.take(g), _LEAD.take(g))
        else:
            w = np.where(started, _FULL.take(g), np.where(g > 0, _LEAD.take(g), 0))
            started |= g > 0
        words[:, first + i] |= w.astype("<u4")


def _ints(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """int64 ``v`` (n,) as text in fields of one width, NUL in the places a number does
    not use: (chars (n, width), lengths (n,))."""
    neg = v < 0
    a = v.astype(np.uint64)
    if neg.any():
        a = np.where(neg, ~a + np.uint64(1), a)  # |v|, -2**63 included
    count = _digit_count(a)
    n_words = -(-int(count.max(initial=1)) // 3)
    chars = np.zeros((len(v), 4 * n_words), np.uint8)
    chars[:, 0] = neg * np.uint8(_MINUS)
    _int_words(a, chars.view("<u4"), 0, n_words)
    return chars, count + neg


def _grid_floats(x: np.ndarray, decimals: int) -> tuple[np.ndarray, np.ndarray] | None:
    """float64 ``x`` (n,) on the grid of ``decimals`` as orjson writes them, in fields of one
    width, NUL in the places a number does not use: (chars (n, width), lengths (n,)); None
    when a number is off the grid or too large."""
    finite = np.isfinite(x)
    fin = bool(finite.all())
    xf = x if fin else np.where(finite, x, 0.0)
    scale = 10.0**decimals
    k = np.rint(xf * scale)
    if not (np.abs(k).max(initial=0.0) < _GRID_STEPS and np.array_equal(k / scale, xf)):
        return None
    n = len(x)
    neg = np.signbit(x)  # -0.0 too
    if not fin:
        neg &= finite
    a = np.abs(k).astype(np.uint64)
    one = _POW10[decimals]
    ip = a // one
    fr = a - ip * one
    n_int = _digit_count(ip) if ip.max(initial=0) > 0 else None
    wi = 1 if n_int is None else -(-int(n_int.max()) // 3)  # words of the integer
    d = max(decimals, 1)  # "1.0": one fraction digit at least
    wf = -(-d // 3)  # words of the fraction
    pad = 3 * wf - decimals  # the fraction's last word's unused digits (zeros)
    # field: [sign, integer digits] words, then [".", fraction digits] words
    chars = np.zeros((n, 4 * (wi + wf)), np.uint8)
    words = chars.view("<u4")
    chars[:, 0] = neg * np.uint8(_MINUS)
    _int_words(ip, words, 0, wi)
    groups = _groups(fr * _POW10[pad] if pad else fr, wf)
    later = np.zeros(n, dtype=bool)  # a non-zero group comes after
    zeros = np.zeros(n, np.intp)  # trailing zero digits
    for i in range(wf - 1, -1, -1):
        g = groups[i]
        at = g + _GROUPS * later  # the group's text: trimmed (the last non-zero) or in full
        words[:, wi + i] = _TRIM_FULL.take(at)
        zeros += _ZEROS_TRIM.take(at)
        later |= g > 0
    chars[fr == 0, 4 * wi + 1] = _ZERO  # ".0"
    chars[:, 4 * wi] = _DOT
    n_fr = np.maximum(3 * wf - zeros, 1)
    lengths = neg + (1 if n_int is None else n_int) + 1 + n_fr
    if decimals >= 6:  # 0 < |x| < 1e-5: m[.mmm]e-E, from the fraction's significant digits
        sci = (a > 0) & (a < _POW10[decimals - 5])
        if not fin:
            sci &= finite
        rows = np.flatnonzero(sci)
        if len(rows):
            _sci(chars, lengths, rows, a[rows], decimals)
    if not fin:
        bad = np.flatnonzero(~finite)
        chars[bad] = 0
        chars[bad, :4] = _NULL
        lengths[bad] = 4
    return chars, lengths


def _sci(
    chars: np.ndarray, lengths: np.ndarray, rows: np.ndarray, a: np.ndarray, decimals: int
) -> None:
    """Rows of numbers a * 10**-decimals below 1e-5 rewritten as orjson writes them:
    [sign] m [. m m ...] e - [E] E (at most decimals + 1 bytes: the field holds them)."""
    r, rest = len(rows), decimals - 6  # at most this many digits after the point
    digits = np.zeros((r, decimals + 2), np.uint8)
    q = a.copy()
    for p in range(decimals - 1, -1, -1):  # a's decimals digits, zero-padded
        nq = q // np.uint64(10)
        digits[:, p] = (q - nq * np.uint64(10)).astype(np.uint8) + _ZERO
        q = nq
    lead = decimals - _digit_count(a)  # the first significant digit's place
    tz = np.zeros(r, np.intp)  # trailing zeros
    nz = np.zeros(r, dtype=bool)
    for p in range(decimals - 1, -1, -1):
        nz |= digits[:, p] != _ZERO
        tz += ~nz
    after = decimals - tz - lead - 1  # significant digits after the first
    exp = lead + 1  # 10**-exp
    sub = np.zeros((r, chars.shape[1]), np.uint8)
    sub[:, 0] = chars[rows, 0]
    at = np.arange(r)
    sub[:, 1] = digits[at, lead]
    sub[:, 2] = (after > 0) * np.uint8(_DOT)
    for j in range(rest):
        sub[:, 3 + j] = digits[at, np.minimum(lead + 1 + j, decimals - 1)] * (j < after)
    e = 3 + rest
    sub[:, e] = _E
    sub[:, e + 1] = _MINUS
    sub[:, e + 2] = (exp >= 10) * (exp // 10 + _ZERO).astype(np.uint8)
    sub[:, e + 3] = (exp % 10 + _ZERO).astype(np.uint8)
    chars[rows] = sub
    lengths[rows] = (sub[:, 0] > 0) + 1 + (after > 0) + after + 3 + (exp >= 10)


class Skeleton:
    """One message's JSON text cut at its slots (see the module docstring)."""

    def __init__(
        self,
        message: Any,
        ints: Sequence[str],
        floats: Sequence[str] = (),
        decimals: int | Sequence[int] | None = None,
    ) -> None:
        """``decimals``: the float slots' numbers are rounded to this many decimals (one
        for all or one per slot); None: any double (formatted by orjson)."""
        text = encode_message(message)
        names = [*ints, *floats]
        found: list[tuple[int, int, int]] = []  # (position, length, slot)
        for j, name in enumerate(names):
            # a number's marker is a JSON string: cut with its quotes; a string's digits not
            for marker in (b'"' + _mark(name).encode() + b'"', _mark(name, "S").encode()):
                at = text.find(marker)
                while at >= 0:
                    found.append((at, len(marker), j))
                    at = text.find(marker, at + len(marker))
        found.sort()
        if {j for _, _, j in found} != set(range(len(names))):
            raise ValueError("a slot's marker is missing from the message")
        pieces, pos = [], 0
        for at, n, _ in found:
            pieces.append(text[pos:at])
            pos = at + n
        pieces.append(text[pos:])
        if any(b"@@" in p for p in pieces):
            raise ValueError("the message holds a marker that is not a slot")
        self.n_int, self.n_float = len(ints), len(floats)
        self._slots = [j for _, _, j in found]
        self._pieces = pieces
        self._piece_bytes = [np.frombuffer(p, np.uint8) for p in pieces]
        if decimals is None:
            self._decimals: list[int] | None = None
        else:
            dec = [decimals] * self.n_float if isinstance(decimals, int) else list(decimals)
            if len(dec) != self.n_float or any(not 0 <= int(x) <= 15 for x in dec):
                raise ValueError("decimals: one count (0..15) for all or one per float slot")
            self._decimals = [int(x) for x in dec]
        self._by_decimals: dict[int, list[int]] = {}
        for j, d in enumerate(self._decimals or []):
            self._by_decimals.setdefault(d, []).append(j)
        self._piece_total = sum(map(len, pieces))
        self._templates: dict[tuple[int, ...], tuple[np.ndarray, list[int]]] = {}

    @staticmethod
    def mark(name: str) -> str:
        """The value to put where slot ``name``'s number goes."""
        return _mark(name)

    @staticmethod
    def text(name: str) -> str:
        """The value of a string field that holds integer slot ``name``'s digits."""
        return _mark(name, "S")

    def render(self, ints: np.ndarray, floats: np.ndarray | None = None) -> list[bytes]:
        """The m messages whose slots hold the rows of ``ints`` (m, n_int; int64) and
        ``floats`` (m, n_float; float64)."""
        f = np.asarray(floats if floats is not None else (), dtype=np.float64)
        m = len(f.reshape(-1, self.n_float)) if self.n_float else None
        ints = np.asarray(ints, dtype=np.int64).reshape(m or -1, self.n_int)
        m = len(ints)
        if not m:
            return []
        f = f.reshape(m, self.n_float)
        fields = self._fields(ints, f)
        if fields is None:
            return self._joined(ints, f)
        # one row per message: the pieces, and each slot's field (0 where it has no text)
        widths = tuple(c.shape[1] for c, _ in fields)
        template, at = self._template(widths)
        rows = np.empty((m, len(template)), np.uint8)
        rows[:] = template
        sizes = np.full(m, self._piece_total, np.int64)
        for c, j in zip(at, self._slots, strict=True):
            chars, lengths = fields[j]
            rows[:, c : c + widths[j]] = chars
            sizes += lengths
        body = rows.tobytes().translate(None, b"\0")  # JSON text never holds a NUL byte
        ends = np.cumsum(sizes).tolist()
        if len(body) != ends[-1]:  # (never: a field's length is its characters')
            return self._joined(ints, f)
        return [body[a:b] for a, b in zip([0, *ends[:-1]], ends, strict=True)]

    def _template(self, widths: tuple[int, ...]) -> tuple[np.ndarray, list[int]]:
        """A message row for fields of these widths (per slot): the pieces' bytes, zeros in
        the fields; and each slot occurrence's first column."""
        got = self._templates.get(widths)
        if got is None:
            parts: list[np.ndarray] = [self._piece_bytes[0]]
            at, col = [], len(self._piece_bytes[0])
            for i, j in enumerate(self._slots):
                at.append(col)
                parts += [np.zeros(widths[j], np.uint8), self._piece_bytes[i + 1]]
                col += widths[j] + len(self._piece_bytes[i + 1])
            got = self._templates[widths] = (np.concatenate(parts), at)
        return got

    def _fields(
        self, ints: np.ndarray, f: np.ndarray
    ) -> list[tuple[np.ndarray, np.ndarray]] | None:
        """Per slot, its m numbers as text in fields of one width (0 where unused) and
        their lengths; None when a float is off its grid (or the slots have no grid)."""
        m = len(ints)
        out: list[tuple[np.ndarray, np.ndarray]] = []
        if self.n_int:
            c, n = _ints(ints.reshape(-1))
            w = c.shape[1]
            c3, n2 = c.reshape(m, self.n_int, w), n.reshape(m, self.n_int)
            out += [(c3[:, j], n2[:, j]) for j in range(self.n_int)]
        if not self.n_float:
            return out
        if self._decimals is None:
            return None
        floats: list[Any] = [None] * self.n_float
        for d, cols in self._by_decimals.items():
            got = _grid_floats(f[:, cols].reshape(-1), d)
            if got is None:
                return None
            c, n = got
            w = c.shape[1]
            c3, n2 = c.reshape(m, len(cols), w), n.reshape(m, len(cols))
            for i, j in enumerate(cols):
                floats[j] = (c3[:, i], n2[:, i])
        return out + floats

    # ---------------------------------------------------------------- orjson's numbers
    def _numbers(self, arr: np.ndarray, k: int) -> list[list[bytes]]:
        """Per slot, its m numbers formatted by orjson (one call for the batch)."""
        if not k:
            return []
        nums = orjson.dumps(arr.reshape(-1), option=_NUMPY)[1:-1].split(b",")
        return [nums[j::k] for j in range(k)]

    def _joined(self, ints: np.ndarray, f: np.ndarray) -> list[bytes]:
        """The messages with orjson's numbers, joined with the pieces (any double)."""
        m = len(ints)
        cols = self._numbers(ints, self.n_int) + self._numbers(f, self.n_float)
        width = 2 * len(self._slots) + 1
        flat: list[bytes] = [b""] * (width * m)
        for i, piece in enumerate(self._pieces):
            flat[2 * i :: width] = [piece] * m
        for i, j in enumerate(self._slots):
            flat[2 * i + 1 :: width] = cols[j]
        join = b"".join
        return [join(flat[a : a + width]) for a in range(0, width * m, width)]
