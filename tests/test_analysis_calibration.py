"""Calibration fitting (paper Fig. 5): known curves are recovered, output loads as an arm."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from _analysis_helpers import PAPER_IDENTIFICATION, run_protocol
from hypothesis import given
from hypothesis import strategies as st

from armctl.analysis.calibrate import calibrate
from armctl.analysis.calibration_fit import (
    IdentRecord,
    fit_segments,
    isotonic,
    read_lengths_csv,
    write_lengths_csv,
)
from armctl.errors import InputError
from armctl.model import load_arm


@given(st.lists(st.floats(-100, 100), min_size=1, max_size=30))
def test_isotonic_is_monotone_and_optimal(y: list[float]) -> None:
    y_a = np.array(y)
    f = isotonic(y_a)
    assert np.all(np.diff(f) >= -1e-9)
    assert f.mean() == pytest.approx(y_a.mean(), abs=1e-6)  # PAVA preserves the mean
    # no monotone perturbation of the fit does better (local optimality check)
    for i in range(len(f)):
        g = f.copy()
        g[i:] += 0.01
        if np.all(np.diff(g) >= -1e-9):
            assert np.sum((g - y_a) ** 2) >= np.sum((f - y_a) ** 2) - 1e-9


def _ident_from_arm(arm, levels, reps, noise, rng) -> IdentRecord:  # noqa: ANN001
    seg, ch, p, ls, rep = [], [], [], [], []
    for s in (1, 2):
        for c in (1, 2, 3):
            for lv in [0.0, *levels]:
                for r in range(reps):
                    pk = np.zeros(6)
                    pk[3 * (s - 1) + c - 1] = lv
                    ln = arm.lengths_from_pressures(pk)[3 * (s - 1) : 3 * s]
                    seg.append(s)
                    ch.append(c if lv > 0 else 0)
                    p.append(lv)
                    ls.append(ln + rng.normal(0, noise, 3))
                    rep.append(r + 1)
    return IdentRecord(
        np.array(seg), np.array(ch), np.array(p), np.array(ls), np.array(rep, dtype=float)
    )


def test_fit_recovers_the_builtin_curves_exactly() -> None:
    arm = load_arm(None)
    levels = [10, 20, 30, 40, 50, 60, 70, 80]
    rec = _ident_from_arm(arm, levels, reps=2, noise=0.0, rng=np.random.default_rng(0))
    fits = fit_segments(rec)
    for f, seg in zip(fits, arm.config.segments, strict=True):
        np.testing.assert_allclose(
            f.actuated.length_mm, seg.calibration.actuated.length_mm, atol=1e-9
        )
        np.testing.assert_allclose(
            f.passive.length_mm, seg.calibration.passive.length_mm, atol=1e-9
        )
        assert np.max(np.abs(f.actuated.residual_mm)) < 1e-9


def test_noisy_csv_round_trip_to_a_usable_arm(tmp_path: Path) -> None:
    arm = load_arm(None)
    rng = np.random.default_rng(1)
    rec = _ident_from_arm(arm, [40, 50, 60, 70, 80], reps=5, noise=0.3, rng=rng)
    csv = tmp_path / "lengths.csv"
    write_lengths_csv(csv, rec)
    out = tmp_path / "fitted.yaml"
    rep = calibrate(csv, out, plot=tmp_path / "fig5.png")
    fitted = load_arm(out)
    for s, seg in enumerate(arm.config.segments):
        truth = np.interp(
            [0, 40, 50, 60, 70, 80],
            seg.calibration.actuated.pressure_kpa,
            seg.calibration.actuated.length_mm,
        )
        got = fitted.config.segments[s].calibration.actuated.length_mm
        assert np.max(np.abs(np.array(got) - truth)) < 0.4  # 15 samples per level, SD 0.3
        assert rep["segments"][s]["actuated"]["residual_rms_mm"] == pytest.approx(0.3, rel=0.3)
    p = np.array([60.0, 0, 0, 0, 70, 0])
    assert (
        np.linalg.norm(fitted.forward_pressures(p).tip_mm - arm.forward_pressures(p).tip_mm) < 3.0
    )
    assert (tmp_path / "fig5.png").stat().st_size > 1000


def test_calibration_from_markers_of_a_fake_rig_run(tmp_path: Path) -> None:
    """The identification protocol on the fake rig with an ideal true arm (no ballooning, no
    marker offset, no noise): lengths derived from markers give back the arm's curves."""
    true = tmp_path / "ideal.yaml"
    true.write_text(
        "ballooning: {gradual_per_kpa: 0.0, steep_gain: 0.0}\n"
        "tracker: {noise_sd_mm: 0.0, marker_offset_mm: [0, 0, 0], rate_hz: 100}\n"
    )
    proto = tmp_path / "ident.yaml"
    text = PAPER_IDENTIFICATION
    text = text.replace("levels_kpa: [40, 50, 60, 70, 80]", "levels_kpa: [50, 80]")
    text = text.replace("repetitions: 5", "repetitions: 1")
    proto.write_text(text)
    log = tmp_path / "ident.mcap"
    # time scale 0.1, not 0.05: a 1 s hold is 10 samples at 100 Hz, and the fake regulators
    # run 10x real time, so a loop woken late on a loaded 2-core machine neither empties a
    # capture's hold nor jumps its pressures
    res = run_protocol(proto, log, time_scale=0.1, true_arm=true)
    assert res.exit_code == 0, res.reason
    rep = calibrate(log, tmp_path / "fit.yaml", lengths_csv=tmp_path / "derived.csv")
    arm = load_arm(None)
    for s, seg in enumerate(arm.config.segments):
        table = dict((p, v) for p, v in rep["segments"][s]["actuated"]["table"])
        for lv in (50.0, 80.0):
            want = float(
                np.interp(
                    lv, seg.calibration.actuated.pressure_kpa, seg.calibration.actuated.length_mm
                )
            )
            # the regulators settle within 2 kPa (protocol tolerance): allow that much
            slope = float(
                np.interp(
                    lv - 1,
                    seg.calibration.actuated.pressure_kpa,
                    np.gradient(
                        seg.calibration.actuated.length_mm, seg.calibration.actuated.pressure_kpa
                    ),
                )
            )
            assert abs(table[lv] - want) <= 2.0 * slope + 0.05, (s, lv, table[lv], want)
        assert rep["segments"][s]["rest_mm"] == pytest.approx(seg.rest_lengths_mm[0], abs=0.05)
    assert read_lengths_csv(tmp_path / "derived.csv").segment.size == rep["rows"]


def test_bad_lengths_csv_names_line_and_field(tmp_path: Path) -> None:
    p = tmp_path / "bad.csv"
    p.write_text(
        "segment,chamber,pressure_kpa,l1_mm,l2_mm,l3_mm\n1,1,40,80,76,76\n1,4,50,81,76,76\n"
    )
    with pytest.raises(InputError) as e:
        calibrate(p, tmp_path / "x.yaml")
    assert e.value.line == 3 and e.value.field == "chamber"
    p.write_text("segment,chamber,pressure,l1_mm\n")
    with pytest.raises(InputError, match="missing column"):
        read_lengths_csv(p)
    assert not (tmp_path / "x.yaml").exists()
