"""Rebuilding a schedule from recorded commands: lossless, windows, loops, ramp-in."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from armctl.errors import InputError
from armctl.replay.schedule import Recorded, max_slew_of, schedule_from_recorded


def _replayed(sched) -> np.ndarray:  # noqa: ANN001
    return np.vstack([[s.command(j) for j in range(s.n_samples)] for s in sched.segments])


def _rec(kpa: np.ndarray, samples: np.ndarray | None = None, **kw) -> Recorded:  # noqa: ANN003
    n = len(kpa)
    s = np.arange(n, dtype=np.int64) if samples is None else samples
    return Recorded(
        sample=s, t_mono_ns=s * 10_000_000, step_index=np.zeros(n, np.int64), kpa=kpa, **kw
    )


@settings(max_examples=40)
@given(
    st.lists(
        st.tuples(st.integers(1, 40), st.floats(0, 90), st.booleans()), min_size=1, max_size=12
    ),
    st.integers(0, 2**31),
)
def test_piecewise_commands_are_reproduced_exactly(pieces, seed) -> None:  # noqa: ANN001
    rng = np.random.default_rng(seed)
    rows, cur = [], np.zeros(3)
    for n, level, ramp in pieces:
        target = np.full(3, level) * rng.uniform(0.5, 1, 3)
        for k in range(n):
            rows.append(cur + (target - cur) * (k + 1) / n if ramp else target)
        cur = target
    kpa = np.array(rows)
    sched, facts = schedule_from_recorded(
        _rec(kpa), rate_hz=100.0, max_pressure_kpa=np.full(3, 100.0)
    )
    got = _replayed(sched)
    assert got.shape == kpa.shape
    np.testing.assert_allclose(got, kpa, atol=1e-6)
    assert len(sched.segments) <= 2 * len(pieces) + 1  # compressed, not one per sample
    assert facts["gaps_filled"] == 0


def test_gaps_are_interpolated_and_keep_time() -> None:
    kpa = np.array([[1.0], [2.0], [5.0], [6.0]])
    rec = _rec(kpa, samples=np.array([0, 1, 4, 5]))
    sched, facts = schedule_from_recorded(rec, rate_hz=100.0, max_pressure_kpa=np.array([50.0]))
    # a missed sample is not a jump: 2 -> 5 over three samples, as the run's ramp went
    np.testing.assert_allclose(_replayed(sched)[:, 0], [1, 2, 3, 4, 5, 6])
    assert facts["gaps_filled"] == 2 and sched.max_samples == 6


def test_window_speed_and_loops() -> None:
    kpa = np.linspace(0, 60, 1000)[:, None].repeat(2, axis=1)  # a 10 s ramp at 100 Hz
    sched, facts = schedule_from_recorded(
        _rec(kpa),
        rate_hz=100.0,
        speed=4.0,
        start_s=2.0,
        end_s=5.0,
        loop=2,
        max_pressure_kpa=np.full(2, 100.0),
        max_slew_kpa_s=10.0,
    )
    assert sched.rate_hz == 400.0
    assert (facts["first_sample"], facts["last_sample"]) == (200, 499)
    got = _replayed(sched)
    ramps = [seg for seg in sched.segments if seg.tags.get("replay") == "ramp-in"]
    # loop 1 ramps in from 0 kPa to the command before sample 200, loop 2 from the last
    # command back to it; both at <= max_slew_kpa_s in real time (the replay's rate)
    assert len(ramps) == 2
    np.testing.assert_allclose(ramps[0].start_kpa, 0.0)
    np.testing.assert_allclose(ramps[0].end_kpa, kpa[199])
    np.testing.assert_allclose(ramps[1].start_kpa, kpa[499])
    for r in ramps:
        slope = np.max(np.abs(r.end_kpa - r.start_kpa)) / r.n_samples * sched.rate_hz
        assert slope <= 10.0 + 1e-9
    n1 = ramps[0].n_samples
    np.testing.assert_allclose(got[n1 : n1 + 300], kpa[200:500], atol=1e-9)
    np.testing.assert_allclose(got[-300:], kpa[200:500], atol=1e-9)
    assert facts["loops"] == 2 and len(got) == 600 + facts["ramp_in_samples"]


def test_empty_window_is_input_error() -> None:
    with pytest.raises(InputError, match="no recorded samples"):
        schedule_from_recorded(
            _rec(np.zeros((100, 1))), rate_hz=100.0, start_s=5.0, max_pressure_kpa=np.array([10.0])
        )


def test_max_slew_of_counts_jumps() -> None:
    kpa = np.array([[0.0], [10.0], [10.0]])
    sched, _ = schedule_from_recorded(_rec(kpa), rate_hz=100.0, max_pressure_kpa=np.array([50.0]))
    assert max_slew_of(sched) == pytest.approx(1000.0)


def _stepped(kpa, samples, kinds_at):  # noqa: ANN001 - (n, 1) kPa, recorded samples, steps
    starts = sorted(kinds_at)
    steps = [{"step_index": i, "kind": kinds_at[s], "sample": s} for i, s in enumerate(starts)]
    si = np.searchsorted(np.array(starts), samples, side="right") - 1
    return Recorded(
        sample=np.asarray(samples, np.int64),
        t_mono_ns=np.asarray(samples, np.int64) * 10_000_000,
        step_index=si.astype(np.int64),
        kpa=np.asarray(kpa, float),
        step_samples=np.array(starts, np.int64),
        steps=steps,
    )


def test_a_gap_at_a_step_boundary_belongs_to_the_next_recorded_step() -> None:
    # a ramp (1 kPa per sample) whose last sample 3 was missed, then a vent from sample 4
    rec = _stepped([[1.0], [2.0], [3.0], [2.0], [0.0]], [0, 1, 2, 4, 5], {0: "ramp", 4: "vent"})
    sched, facts = schedule_from_recorded(rec, rate_hz=100.0, max_pressure_kpa=np.array([50.0]))
    got = _replayed(sched)[:, 0]
    np.testing.assert_allclose(got, [1, 2, 3, 2.5, 2, 0])
    kinds = [s.kind for s in sched.segments for _ in range(s.n_samples)]
    assert kinds[3] == "vent"  # the change was sent in the vent step: exempt, as in the run
    assert kinds[:3] == ["ramp"] * 3 and facts["gaps_filled"] == 1


def test_a_gap_before_a_set_holds_so_the_set_stays_one_jump() -> None:
    kinds = {0: "hold", 3: "set", 4: "hold"}
    rec = _stepped([[0.0], [0.0], [4.0], [4.0]], [0, 1, 3, 4], kinds)
    sched, _ = schedule_from_recorded(rec, rate_hz=100.0, max_pressure_kpa=np.array([50.0]))
    np.testing.assert_allclose(_replayed(sched)[:, 0], [0, 0, 0, 4, 4])
    jump = [s for s in sched.segments if s.kind == "set"]
    assert len(jump) == 1 and jump[0].n_samples == 1
