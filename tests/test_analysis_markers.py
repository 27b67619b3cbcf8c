"""Marker CSV import (ProAnalyst style) and its clock alignment."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest
import typer
from _analysis_helpers import injected_log, synthetic_log
from typer.testing import CliRunner

from armctl.analysis.analyze import analyze_log
from armctl.analysis.logdata import load_run
from armctl.analysis.markers import import_markers, read_marker_csv, write_marker_csv
from armctl.errors import InputError


def test_csv_errors_name_line_and_field(tmp_path: Path) -> None:
    p = tmp_path / "m.csv"
    p.write_text("# export\ntime_s,marker,x_mm,y_mm,z_mm\n0.0,tip,1,2,3\n0.1,tip,1,zz,3\n")
    with pytest.raises(InputError) as e:
        read_marker_csv(p)
    assert (e.value.line, e.value.field) == (4, "y_mm")
    p.write_text("t,marker,x_mm,y_mm,z_mm\n")
    with pytest.raises(InputError, match="time_s"):
        read_marker_csv(p)
    p.write_text("frame,z_mm,y_mm,x_mm,marker,time_s\n7,3,2,1,tip,0.5\n8,,,,tip,0.6\n")
    t = read_marker_csv(p)  # any column order, extra columns ignored, empty = not seen
    np.testing.assert_allclose(t.position_mm[0], [1, 2, 3])
    assert np.isnan(t.position_mm[1]).all() and t.names == ["tip", "tip"]


def test_import_aligns_to_the_start_with_offset(tmp_path: Path) -> None:
    log = tmp_path / "run.mcap"
    synthetic_log(log, n_samples=300, rate_hz=100.0)
    before = hashlib.sha256(Path(log).read_bytes()).hexdigest()
    rows = []
    for i in range(-5, 40):  # 10 Hz frames from -0.5 s to 3.9 s (some outside the log)
        rows.append((i / 10, "tip", np.array([i, 0.0, 100.0])))
        rows.append((i / 10, "s1_end", np.array([np.nan] * 3)))
    csv = tmp_path / "m.csv"
    write_marker_csv(csv, rows)
    out = tmp_path / "with.mcap"
    rep = import_markers(log, csv, out, align_to="start", offset_s=0.25)
    # the input is never modified
    assert hashlib.sha256(Path(log).read_bytes()).hexdigest() == before
    data, _ = load_run(out)
    tip = data.markers["tip"]
    # CSV t -> sample round((t + 0.25) * 100); frames from -0.25 s to 2.99 s are inside
    want = [i for i in range(-5, 40) if -0.005 <= (i / 10 + 0.25) <= 2.995]
    assert rep["frames"] == len(want) and rep["frames_dropped_outside_log"] == 45 - len(want)
    np.testing.assert_array_equal(tip.sample, [round((i / 10 + 0.25) * 100) for i in want])
    np.testing.assert_allclose(tip.values[:, 0], want)
    assert np.isnan(data.markers["s1_end"].values).all()  # never seen -> null positions
    assert len(data.command) == 300  # everything else was copied
    # log times line up with the commands of the same sample
    cmd_lt = dict(zip(data.command.sample.tolist(), data.command.log_time_ns.tolist(), strict=True))
    assert all(
        abs(lt - cmd_lt[s]) < 2_000_000
        for s, lt in zip(tip.sample.tolist(), tip.log_time_ns.tolist(), strict=True)
    )


def test_import_needs_a_capture_for_capture_alignment(tmp_path: Path) -> None:
    log = tmp_path / "run.mcap"
    synthetic_log(log, n_samples=50)
    csv = tmp_path / "m.csv"
    write_marker_csv(csv, [(0.0, "tip", np.zeros(3))])
    with pytest.raises(InputError, match="capture"):
        import_markers(log, csv, tmp_path / "o.mcap")
    with pytest.raises(InputError, match="new file"):
        import_markers(log, csv, log, align_to="start")


def test_import_cli_and_analysis_of_the_result(tmp_path: Path) -> None:
    """Export the fake tracker's markers of a run as CSV, strip nothing, re-import them
    aligned to the first capture: the analysis is unchanged."""
    from armctl.cli import analysis_cmds

    log = tmp_path / "inj.mcap"
    injected_log(log)
    data, _ = load_run(log)
    ref = int(data.captures[0]["t_mono_ns"])
    mk = data.markers["tip"]
    csv = tmp_path / "tip.csv"
    write_marker_csv(
        csv, [((t - ref) / 1e9, "tip", p) for t, p in zip(mk.t_mono_ns, mk.values, strict=True)]
    )
    app = typer.Typer()
    analysis_cmds.register(app)
    out = tmp_path / "imported.mcap"
    r = CliRunner().invoke(app, ["import-markers", str(log), str(csv), "-o", str(out), "--json"])
    assert r.exit_code == 0, r.output
    a, b = analyze_log(log), analyze_log(out)
    assert [lv["mean_mm"] for lv in a["groups"]] == pytest.approx(
        [lv["mean_mm"] for lv in b["groups"]], abs=1e-3
    )
