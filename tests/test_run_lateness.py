"""The run's lateness statistics in constant memory (armctl.runner.lateness)."""

from __future__ import annotations

import numpy as np
import pytest

from armctl.runner.lateness import LatenessStats


def _stats(values) -> LatenessStats:
    s = LatenessStats()
    for v in values:
        s.add(int(v))
    return s


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_percentiles_are_the_nearest_rank_to_within_0_4_percent(seed: int) -> None:
    rng = np.random.default_rng(seed)
    x = rng.lognormal(9.0, 2.5, 20_000).astype(np.int64)  # ~100 ns .. ~10 ms, heavy tail
    s = _stats(x)
    assert len(s) == len(x) and s.max_ns == int(x.max())
    xs = np.sort(x)
    for q, rank in ((1, 200), (50, 10_000), (90, 18_000), (99, 19_800), (99.9, 19_980)):
        exact = int(xs[rank - 1])  # the nearest rank: ceil(q / 100 * n)
        got = s.percentile(q)
        assert got is not None
        assert abs(got - exact) <= max(0.5, exact / 256), (q, got, exact)
    assert s.percentile(100) == int(x.max())


def test_small_values_are_exact_and_empty_is_none() -> None:
    assert LatenessStats().percentile(50) is None and LatenessStats().max_ns is None
    s = _stats([0] * 31)
    assert (s.percentile(50), s.percentile(99), s.max_ns) == (0, 0, 0)
    s = _stats([5, 7, 9, 200, 255])
    assert [s.percentile(q) for q in (20, 40, 60, 80, 100)] == [5, 7, 9, 200, 255]


def test_negative_and_huge_values_are_counted_at_the_ends() -> None:
    s = _stats([-3, 2**45, 10])
    assert s.percentile(1) == 0 and s.max_ns == 2**45 and s.percentile(100) == 2**45
    assert s.percentile(60) == 10


def test_memory_does_not_grow_with_the_number_of_samples() -> None:
    s = _stats(range(0, 10**6, 37))
    buckets = len(s.counts)
    for v in range(10**6, 10**9, 997):
        s.add(v)
    assert len(s.counts) == buckets
