"""JSON messages of one fixed structure, encoded a batch at a time (``/tf``, the backbone).

A visual message's structure never changes, only its numbers. So orjson encodes the message
once, with a marker string in each number's place, and that text is cut at the markers (the
skeleton); for a batch, orjson formats every number of every message in one call (a numpy
array), and each message is the skeleton's pieces joined with its own numbers: no dict is
built per message. The bytes are those orjson gives for the message as a plain dict (orjson
formats a numpy float64 as it formats a Python float, NaN and infinity as ``null``; an
int64 as a Python int); the tests check it.

    sk = Skeleton(msg, ints=["sec", "nsec"], floats=["x0", "y0", ...])
    # msg holds Skeleton.mark(name) where each number goes
    datas = sk.render(ints, floats)      # (m, 2) int64, (m, n_float) float64 -> m messages

An integer slot may also stand inside a string (its digits: :meth:`Skeleton.text`), and a
slot may occur several times (one timestamp for every transform).

The pieces and numbers are put together by numpy, outside the GIL, in one gather of bytes
(no bytes object per number): ``sk.spliced(ints, floats)`` gives the messages' sizes first
and their bytes back to back, each after a prefix of the caller's, by ``.join(prefix)``
(:func:`armctl.log.framing.frame` writes the Message record headers there; ``render`` is
``.messages()``, the same bytes cut apart). orjson's own text is only cut at its commas,
which no number it writes contains.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import orjson

from armctl.log.writer import encode_message

_NUMPY = orjson.OPT_SERIALIZE_NUMPY


def _mark(name: str, kind: str = "N") -> str:
    return f"@@{kind}:{name}@@"


class Skeleton:
    """One message's JSON text cut at its slots (see the module docstring)."""

    def __init__(
        self,
        message: Any,
        ints: Sequence[str],
        floats: Sequence[str] = (),
    ) -> None:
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
        return self.spliced(ints, floats).messages()

    def spliced(self, ints: np.ndarray, floats: np.ndarray | None = None) -> Spliced:
        """The messages of :meth:`render`, laid out and not yet copied (:class:`Spliced`)."""
        ints = np.asarray(ints, dtype=np.int64).reshape(-1, self.n_int)
        m = len(ints)
        f = np.asarray(floats if self.n_float else (), dtype=np.float64).reshape(m, self.n_float)
        return Spliced(self, ints, f)


def _tokens(arr: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(text, starts, lengths)``: the (m, k) numbers of ``arr`` formatted by orjson in one
    call, and where in that text each number is ((m, k) each)."""
    m, k = arr.shape
    flat = np.ascontiguousarray(arr).reshape(-1)
    text = np.frombuffer(orjson.dumps(flat, option=_NUMPY), dtype=np.uint8)
    if not arr.size:
        return text, np.zeros((m, k), np.intp), np.zeros((m, k), np.intp)
    commas = np.flatnonzero(text == _COMMA)
    if len(commas) != arr.size - 1:  # orjson writes no comma inside a number
        raise ValueError("orjson's numbers do not split at their commas")
    starts = np.empty(arr.size, np.intp)
    starts[0], starts[1:] = 1, commas + 1
    lengths = np.empty(arr.size, np.intp)
    lengths[:-1], lengths[-1] = commas, len(text) - 1
    lengths -= starts
    return text, starts.reshape(m, k), lengths.reshape(m, k)


_COMMA = ord(",")


class Spliced:
    """m messages of one skeleton, laid out: each a run of segments (its prefix, then the
    skeleton's pieces with its numbers between them) in one source buffer. ``sizes``: each
    message's length in bytes (its prefix not counted)."""

    def __init__(self, sk: Skeleton, ints: np.ndarray, floats: np.ndarray) -> None:
        m = len(ints)
        self.m = m
        pieces = np.frombuffer(b"".join(sk._pieces), dtype=np.uint8)
        p_len = np.array([len(p) for p in sk._pieces], dtype=np.intp)
        i_text, i_at, i_len = _tokens(ints)
        f_text, f_at, f_len = _tokens(floats)
        # the source: pieces, the ints' text, the floats' text, (at join) the prefixes
        self._src = [pieces, i_text, f_text]
        self._prefix_at = len(pieces) + len(i_text) + len(f_text)
        slots = np.array(sk._slots, dtype=np.intp)
        at = np.concatenate([i_at + len(pieces), f_at + len(pieces) + len(i_text)], axis=1)
        ln = np.concatenate([i_len, f_len], axis=1)
        width = 2 * len(slots) + 2  # the prefix, then piece, number, ..., number, piece
        self._at = np.empty((m, width), np.intp)
        self._len = np.empty((m, width), np.intp)
        self._at[:, 1::2] = np.cumsum(p_len) - p_len
        self._len[:, 1::2] = p_len
        self._at[:, 2::2] = at[:, slots]
        self._len[:, 2::2] = ln[:, slots]
        self.sizes = self._len[:, 1:].sum(axis=1)

    def __len__(self) -> int:
        return self.m

    def join(self, prefix: np.ndarray | None = None) -> bytes:
        """The messages back to back, each after its row of ``prefix`` ((m, p) uint8; None:
        nothing before them), by one gather of the source's bytes."""
        m = self.m
        pre = np.zeros((m, 0), np.uint8) if prefix is None else np.asarray(prefix, np.uint8)
        p = pre.shape[1] if pre.ndim == 2 and len(pre) == m else -1
        if p < 0:
            raise ValueError(f"a prefix row per message: {m} rows of bytes")
        self._at[:, 0] = self._prefix_at + np.arange(m, dtype=np.intp) * p
        self._len[:, 0] = p
        src = np.concatenate([*self._src, pre.reshape(-1)])
        at, ln = self._at.reshape(-1), self._len.reshape(-1)
        if not (ln > 0).all():  # an empty piece or prefix
            at, ln = at[ln > 0], ln[ln > 0]
        if not len(ln):
            return b""
        ends = np.cumsum(ln)
        # each output byte's place in the source: +1 within a segment, a jump at its start
        idx = np.ones(int(ends[-1]), dtype=np.intp)
        idx[0] = at[0]
        idx[ends[:-1]] = at[1:] - (at[:-1] + ln[:-1] - 1)
        np.cumsum(idx, out=idx)
        return src.take(idx).tobytes()

    def messages(self) -> list[bytes]:
        """The messages, each its own bytes."""
        body = self.join()
        ends = np.cumsum(self.sizes).tolist()
        return [body[a:b] for a, b in zip([0, *ends], ends, strict=False)]
