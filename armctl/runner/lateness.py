"""Streaming lateness statistics: p50, p99 and max of a run in constant memory.

A run used to keep every sample's lateness in an array (8 bytes a sample: 29 MB an hour at
1 kHz) only to take three figures from it at the end. :class:`LatenessStats` keeps a
log-linear histogram instead (4,352 counters whatever the run's length): values below 256 ns
are counted exactly, larger ones in buckets 1/128 of their magnitude wide (from v = 256 on,
bucket ``[top << s, (top + 1) << s)`` with ``top = v >> s`` in 128..255). ``max`` is exact; a
percentile is the nearest rank's bucket midpoint (never above ``max``), within 0.4 % of the
exact order statistic. The exact per-sample values stay in the log
(``/pressure/measured.lateness_ns``).
"""

from __future__ import annotations

import math

_SUB_BITS = 7  # 128 buckets per power of two (relative width <= 1/128)
_EXACT = 1 << (_SUB_BITS + 1)  # below this (256 ns) every value has its own bucket
_MAX_SHIFT = 32  # values up to 2**40 ns (18 min); larger ones count in the top bucket
_N_BUCKETS = (_MAX_SHIFT << _SUB_BITS) + _EXACT


def _bucket(v: int) -> int:
    if v < _EXACT:
        return v if v > 0 else 0
    shift = min(v.bit_length() - _SUB_BITS - 1, _MAX_SHIFT)
    top = min(v >> shift, _EXACT - 1)
    return (shift << _SUB_BITS) + top


def _value(i: int) -> int:
    """The bucket's midpoint (its value, for exact buckets)."""
    if i < _EXACT:
        return i
    shift = (i >> _SUB_BITS) - 1
    top = (i & ((1 << _SUB_BITS) - 1)) + (1 << _SUB_BITS)
    return (top << shift) + (1 << shift) // 2


class LatenessStats:
    """Counts of lateness values (ns); ``add`` is called once a sample by the run loop."""

    __slots__ = ("counts", "n", "_max")

    def __init__(self) -> None:
        self.counts = [0] * _N_BUCKETS
        self.n = 0
        self._max = -(1 << 62)

    def add(self, v: int) -> None:
        # _bucket inlined: the loop calls this every sample
        if v < _EXACT:
            i = v if v > 0 else 0
        else:
            shift = v.bit_length() - _SUB_BITS - 1
            i = (shift << _SUB_BITS) + (v >> shift) if shift <= _MAX_SHIFT else _N_BUCKETS - 1
        self.counts[i] += 1
        self.n += 1
        if v > self._max:
            self._max = v

    @property
    def max_ns(self) -> int | None:
        return self._max if self.n else None

    def __len__(self) -> int:
        return self.n

    def percentile(self, q: float) -> int | None:
        """The nearest-rank ``q``-th percentile (0 < q <= 100), to the bucket; None if empty."""
        if not self.n:
            return None
        rank = min(self.n, max(1, math.ceil(q * self.n / 100 - 1e-9)))
        if rank == self.n:
            return self._max
        seen = 0
        for i, c in enumerate(self.counts):
            seen += c
            if seen >= rank:
                return min(_value(i), self._max)
        return self._max  # pragma: no cover - the counts sum to n
