"""``analyze``, ``import-markers``, ``calibrate`` and ``compare-arms`` refusals: exit 2, one
line, and no file left behind; the ``--marker`` error names the valid markers (the last
segment's end is ``tip``). The refusals
go through the CLI's main() in pytest's process (armctl_here); an accepted analyze runs as
a process."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from _analysis_helpers import PROTOCOLS, injected_log, run_protocol, synthetic_log
from _run_helpers import armctl, armctl_here

from armctl.analysis.markers import write_marker_csv


@pytest.fixture(scope="module")
def demo_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    log = tmp_path_factory.mktemp("demo") / "demo.mcap"
    assert run_protocol(PROTOCOLS / "demo.yaml", log, time_scale=0.1).exit_code == 0
    return log


def _refused(r, *words: str) -> None:  # noqa: ANN001 - a CompletedProcess
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    assert "Traceback" not in r.stderr
    lines = [line for line in r.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, r.stderr
    for w in words:
        assert w in lines[0], lines[0]


def test_marker_past_the_last_segment_end_names_tip(demo_log: Path) -> None:
    r = armctl_here("analyze", str(demo_log), "--marker", "s2_end")
    _refused(r, "--marker", "'tip'", "2-segment", "valid markers: tip, s1_end")
    assert "--tracker fake" not in r.stderr
    r = armctl_here("analyze", str(demo_log), "--marker", "s5_end")
    _refused(r, "2 segment(s)", "valid markers: tip, s1_end")
    r = armctl_here("analyze", str(demo_log), "--marker", "elbow")
    _refused(r, "--marker", "'tip'", "s<k>_end")
    ok = armctl("analyze", str(demo_log), "--marker", "s1_end", "--json")
    assert ok.returncode == 0, ok.stderr


def test_analyze_refusals_leave_no_plot(tmp_path: Path, demo_log: Path) -> None:
    d = tmp_path / "plots"
    d.mkdir()
    no_markers = tmp_path / "plain.mcap"
    synthetic_log(no_markers, n_samples=200, predictions=True)
    cases = [
        (["analyze", str(no_markers)], "marker"),  # no markers at all
        (["analyze", str(demo_log), "--marker", "s2_end"], "tip"),
        (["analyze", str(demo_log), "--window-s", "0"], "--window-s"),
        (["analyze", str(tmp_path / "missing.mcap")], "missing.mcap"),
    ]
    for args, word in cases:
        r = armctl_here(*args, "--plot", str(d / "fig6.png"))
        _refused(r, word)
        assert list(d.iterdir()) == [], args
    # a plot path that is no image is refused before the log is read
    r = armctl_here("analyze", str(demo_log), "--plot", str(d / "fig6.txt"))
    _refused(r, "--plot")
    assert list(d.iterdir()) == []


def test_import_markers_refusals_leave_no_log(tmp_path: Path) -> None:
    log = tmp_path / "inj.mcap"
    injected_log(log)
    d = tmp_path / "outs"
    d.mkdir()
    bad = tmp_path / "bad.csv"
    bad.write_text("time_s,marker,x_mm,y_mm,z_mm\n0.0,tip,1,2,3\n0.1,tip,1,zz,3\n")
    good = tmp_path / "good.csv"
    write_marker_csv(good, [(0.0, "tip", np.zeros(3))])
    no_capture = tmp_path / "plain.mcap"
    synthetic_log(no_capture, n_samples=50)
    cases = [
        ([str(log), str(bad)], "bad.csv:3: y_mm"),
        ([str(log), str(tmp_path / "none.csv")], "none.csv"),
        ([str(no_capture), str(good)], "capture"),
        ([str(log), str(good), "--align", "middle"], "--align"),
    ]
    for args, word in cases:
        r = armctl_here("import-markers", *args, "-o", str(d / "with.mcap"))
        _refused(r, word)
        assert list(d.iterdir()) == [], args


@pytest.mark.parametrize("value", ["nan", "inf", "-inf", "0"])
def test_calibrate_and_compare_arms_refuse_a_window_that_is_not_a_time(
    tmp_path: Path, demo_log: Path, value: str
) -> None:
    # a sweep of hostile numbers found calibrate's --window-s nan/inf a traceback; the three
    # commands now share one check (trial_windows.check_window_s), made before the log is read
    out = tmp_path / "cal.yaml"
    r = armctl_here("calibrate", str(demo_log), "--window-s", value, "--out", str(out))
    _refused(r, "--window-s", "must be > 0 s")
    assert not out.exists()
    arm = str(Path(__file__).parents[1] / "armctl" / "data" / "default_arm.yaml")
    r = armctl_here("compare-arms", str(demo_log), "--arm", arm, "--arm", arm, "--window-s", value)
    _refused(r, "--window-s", "must be > 0 s")
