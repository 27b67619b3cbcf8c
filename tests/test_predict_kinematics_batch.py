"""Predictor.kinematics for batches: the compact form (each run of equal pressures once) picks
the same predictions as the full one, and a batch with nothing to clip or note (its quick
path) gives what the general path gives for the same rows."""

from __future__ import annotations

import numpy as np

from armctl.model import load_arm
from armctl.predict import Predictor
from armctl.predict.messages import Kinematics

FIELDS = ("lengths", "tip", "frames", "kappa", "phi", "theta", "length", "chamber_lengths", "ends")


def _same(got: np.ndarray, want: np.ndarray) -> None:
    """Predictions of the same rows through numpy in batches of other sizes: equal to rounding
    (another length may take another SIMD kernel's tail), NaN where the other has NaN."""
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


def _held(rng: np.random.Generator, lo: np.ndarray, hi: np.ndarray, n: int) -> np.ndarray:
    """n commands holding each level for 25 samples."""
    levels = rng.uniform(lo, hi, (-(-n // 25), len(lo)))
    return np.repeat(levels, 25, axis=0)[:n]


def _picks_the_full_rows(pred: Predictor, small: Kinematics, full: Kinematics) -> None:
    """Every row's predictions of the compact form are the full form's."""
    rows = np.arange(len(full.ok))
    for name in FIELDS:
        if name == "frames":
            got = pred.frames(small, small.rows(rows))
        else:
            got = getattr(small, name)[small.rows(rows)]
        _same(got, getattr(full, name))


def test_the_compact_kinematics_pick_the_full_ones() -> None:
    arm = load_arm(None)
    lo, hi = arm.pressure_range_kpa()
    p = _held(np.random.default_rng(1), lo, hi, 400)
    p[30, 2] = np.nan  # an unknown reading: its own run
    p[31:40] = hi + 5.0  # clipped: noted
    pred = Predictor(arm)
    full, small = pred.kinematics(p), pred.kinematics(p, compact=True)
    assert full.at is None and small.at is not None and len(small.tip) < len(p) // 10
    assert small.frames is None and full.frames is not None  # compact: frames when asked
    _picks_the_full_rows(pred, small, full)
    for name in ("ok", "finite", "noted"):
        np.testing.assert_array_equal(getattr(small, name), getattr(full, name))
    assert small.notes == full.notes and small.notes[31] is not None and not small.ok[30]


def test_a_batch_with_nothing_to_clip_is_the_general_paths_rows() -> None:
    arm = load_arm(None)
    lo, hi = arm.pressure_range_kpa()
    p = _held(np.random.default_rng(2), lo, hi, 300)
    p[:5] = lo  # the range's ends are inside it
    p[5:10] = hi
    quick = Predictor(arm).kinematics(p)
    # one vented-noise reading (-1 kPa: taken as 0, not noted) sends the batch the general way
    general = Predictor(arm).kinematics(np.concatenate([p, [np.minimum(lo, 0) - 1.0]]))
    assert general.notes[-1] is None and not general.noted[-1]
    for name in ("ok", "finite", "noted"):
        np.testing.assert_array_equal(getattr(quick, name), getattr(general, name)[: len(p)])
    for name in FIELDS:
        _same(getattr(quick, name), getattr(general, name)[: len(p)])
    assert quick.notes == general.notes[: len(p)] and quick.ok.all()


def test_compact_kinematics_keep_runs_that_save_a_quarter() -> None:
    """Runs of 60 % of the rows: the compact form computes them once (it picks only the rows
    written); the full form computes every row (spreading values back would cost more)."""
    arm = load_arm(None)
    lo, hi = arm.pressure_range_kpa()
    rng = np.random.default_rng(4)
    p = np.concatenate([np.repeat(rng.uniform(lo, hi, (120, len(lo))), 2, axis=0),
                        rng.uniform(lo, hi, (60, len(lo)))])  # fmt: skip
    pred = Predictor(arm)
    full, small = pred.kinematics(p), pred.kinematics(p, compact=True)
    assert full.at is None and small.at is not None and len(small.tip) == 180
    _picks_the_full_rows(pred, small, full)
