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

    def _numbers(self, arr: np.ndarray, k: int) -> list[list[bytes]]:
        """Per slot, its m numbers formatted by orjson (one call for the batch)."""
        if not k:
            return []
        nums = orjson.dumps(arr.reshape(-1), option=_NUMPY)[1:-1].split(b",")
        return [nums[j::k] for j in range(k)]

    def render(self, ints: np.ndarray, floats: np.ndarray | None = None) -> list[bytes]:
        """The m messages whose slots hold the rows of ``ints`` (m, n_int; int64) and
        ``floats`` (m, n_float; float64)."""
        ints = np.asarray(ints, dtype=np.int64).reshape(-1, self.n_int)
        m = len(ints)
        if not m:
            return []
        cols = self._numbers(ints, self.n_int)
        if self.n_float:
            f = np.asarray(floats, dtype=np.float64).reshape(m, self.n_float)
            cols += self._numbers(f, self.n_float)
        width = 2 * len(self._slots) + 1
        flat: list[bytes] = [b""] * (width * m)
        for i, piece in enumerate(self._pieces):
            flat[2 * i :: width] = [piece] * m
        for i, j in enumerate(self._slots):
            flat[2 * i + 1 :: width] = cols[j]
        join = b"".join
        return [join(flat[a : a + width]) for a in range(0, width * m, width)]
