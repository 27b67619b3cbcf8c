"""The schedule cursor on its own (no threads, no clock): segment entries, skipped samples,
settle-holds."""

from __future__ import annotations

import numpy as np
from _run_helpers import make_schedule

from armctl.runner.cursor import ScheduleCursor


def _walk(cur: ScheduleCursor, measured=None) -> list[tuple[int, int]]:
    """Run the cursor to its end one sample at a time; return every (sample, segment)."""
    seen, k = [], 0
    while not cur.done:
        seen += cur.enter(k)
        cmd = cur.command()
        cur.advance(cmd if measured is None else measured, cmd)
        k += 1
    return seen


def test_every_segment_is_entered_once_at_its_first_sample() -> None:
    sched = make_schedule([("a", [10] * 6, 3), ("b", [20] * 6, 2), ("c", [0] * 6, 4)])
    cur = ScheduleCursor(sched)
    assert _walk(cur) == [(0, 0), (3, 1), (5, 2)]
    assert cur.position == 9


def test_skipping_moves_the_schedule_on_and_reports_skipped_segments() -> None:
    sched = make_schedule([("a", [10] * 6, 3), ("b", [20] * 6, 2), ("c", [0] * 6, 4)])
    cur = ScheduleCursor(sched)
    assert cur.enter(0) == [(0, 0)]
    cur.advance(cur.command(), cur.command())  # sample 0 done
    # samples 1..4 missed: the rest of a (2), all of b (2); c starts at sample 5
    assert cur.skip(1, 4) == [(3, 1), (5, 2)]
    assert (cur.seg_i, cur.j) == (2, 0)
    assert cur.enter(5) == []  # already reported by skip
    np.testing.assert_array_equal(cur.command(), sched.segments[2].command(0))


def test_a_skip_inside_a_segment_keeps_its_ramp_position() -> None:
    sched = make_schedule([("a", [10] * 6, 10)])
    cur = ScheduleCursor(sched)
    assert cur.skip(0, 4) == [(0, 0)]  # the segment due now is reported, then skipped into
    assert cur.j == 4
    np.testing.assert_array_equal(cur.command(), np.full(6, 5.0))


def test_a_settle_hold_ends_when_settled_or_times_out() -> None:
    settle = {"h": {"settle_tol_kpa": 1.0, "settle_min_samples": 3}}
    sched = make_schedule(
        [("a", [10] * 6, 1), ("h", [10] * 6, 50), ("z", [0] * 6, 2)], settle=settle
    )  # a: jump to 10 kPa, h: hold there until settled
    cur = ScheduleCursor(sched)
    cur.advance(np.full(6, 10.0), cur.command())
    events = [cur.advance(np.full(6, 10.5), cur.command()) for _ in range(3)]
    assert events[:2] == [None, None] and events[2][0] == "settled"
    assert cur.seg_i == 2 and cur.position == 51  # progress jumps over the hold's timeout
    cur = ScheduleCursor(sched)
    cur.advance(np.full(6, 10.0), cur.command())
    events = [cur.advance(np.full(6, 0.0), cur.command()) for _ in range(50)]
    assert events[-1][0] == "settle_timeout" and cur.settle_timeouts == 1 and cur.seg_i == 2
