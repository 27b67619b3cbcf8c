"""``calibrate`` on identification data of one segment: the others come from the base arm and
the report says which; a refusal (exit 2) leaves no file behind."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml
from _analysis_helpers import PAPER_IDENTIFICATION, PROTOCOLS, run_protocol
from _run_helpers import armctl

from armctl.analysis.calibrate import calibrate
from armctl.analysis.calibration_fit import IdentRecord, fit_segments
from armctl.errors import InputError
from armctl.model import load_arm


@pytest.fixture(scope="module")
def seg1_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """protocols/identification.yaml reduced to segment 1 (two levels, one repetition)."""
    d = tmp_path_factory.mktemp("seg1")
    text = PAPER_IDENTIFICATION
    for a, b in (
        ("segments: [1, 2]", "segments: [1]"),
        ("levels_kpa: [40, 50, 60, 70, 80]", "levels_kpa: [50, 80]"),
        ("repetitions: 5", "repetitions: 1"),
    ):
        assert a in text
        text = text.replace(a, b)
    proto = d / "ident-s1.yaml"
    proto.write_text(text)
    log = d / "ident-s1.mcap"
    assert run_protocol(proto, log, time_scale=0.05).exit_code == 0
    return log


def test_one_segment_fitted_the_other_from_the_base_arm(seg1_log: Path, tmp_path: Path) -> None:
    out, csv, png = tmp_path / "arm.yaml", tmp_path / "lengths.csv", tmp_path / "fig5.png"
    r = armctl(
        "calibrate",
        str(seg1_log),
        "--method",
        "tables",
        "-o",
        str(out),
        "--lengths-csv",
        str(csv),
        "--plot",
        str(png),
        "--json",
    )
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout)
    assert rep["fitted_segments"] == [1] and rep["segments_from_base_arm"] == [2]
    assert [s["segment"] for s in rep["segments"]] == [1]
    base = load_arm(None)
    got = yaml.safe_load(out.read_text())
    want = base.config.model_dump(mode="json")
    assert got["segments"][1] == want["segments"][1]  # segment 2 as the base arm has it
    assert got["segments"][0]["calibration"] != want["segments"][0]["calibration"]
    assert [p for p, _ in rep["segments"][0]["actuated"]["table"]] == [0.0, 50.0, 80.0]
    assert "Taken from the base arm (no pressurised rows in the data): segment(s) 2." in (
        out.read_text()
    )
    arm = load_arm(out)  # a usable arm
    assert arm.n_segments == 2
    assert csv.stat().st_size > 0 and png.stat().st_size > 1000
    human = armctl(
        "calibrate", str(seg1_log), "--method", "tables", "-o", str(tmp_path / "again.yaml")
    )
    assert human.returncode == 0, human.stderr
    assert "fitted: 1" in human.stdout
    assert "segment 2: from the base arm" in human.stdout


def test_fit_segments_skips_a_segment_with_only_rest_rows() -> None:
    arm = load_arm(None)
    seg, ch, p, ls = [], [], [], []
    for s in (1, 2):
        rest = arm.config.segments[s - 1].rest_lengths_mm
        seg.append(s)
        ch.append(0)
        p.append(0.0)
        ls.append(list(rest))
    for lv in (40.0, 80.0):
        q = np.zeros(6)
        q[0] = lv
        seg.append(1)
        ch.append(1)
        p.append(lv)
        ls.append(list(np.asarray(arm.lengths_from_pressures(q[None]))[0, :3]))
    rec = IdentRecord(np.array(seg), np.array(ch), np.array(p), np.array(ls, dtype=float))
    (fit,) = fit_segments(rec)
    assert fit.segment == 1
    only_rest = IdentRecord(np.array([1, 2]), np.zeros(2), np.zeros(2), np.full((2, 3), 80.0))
    with pytest.raises(InputError, match="no rows with a pressurised chamber in any segment"):
        fit_segments(only_rest)


def _new_files(d: Path, before: set[Path]) -> list[Path]:
    return sorted(set(d.rglob("*")) - before)


def test_a_calibrate_refusal_leaves_no_file(seg1_log: Path, tmp_path: Path) -> None:
    d = tmp_path / "outs"
    d.mkdir()
    before = set(d.rglob("*"))
    # a log without identification steps: exit 2 after reading it, no -o, no --lengths-csv
    demo = tmp_path / "demo.mcap"
    assert run_protocol(PROTOCOLS / "demo.yaml", demo, time_scale=0.1).exit_code == 0
    r = armctl(
        "calibrate",
        str(demo),
        "--method",
        "tables",
        "-o",
        str(d / "arm.yaml"),
        "--lengths-csv",
        str(d / "lengths.csv"),
        "--plot",
        str(d / "fig5.png"),
    )
    assert r.returncode == 2, r.stderr
    assert "no identification steps" in r.stderr and "Traceback" not in r.stderr
    assert _new_files(d, before) == []
    # two outputs at one path: refused before anything is written
    r = armctl(
        "calibrate",
        str(seg1_log),
        "--method",
        "tables",
        "-o",
        str(d / "x.csv"),
        "--lengths-csv",
        str(d / "x.csv"),
    )
    assert r.returncode == 2 and "--lengths-csv" in r.stderr, r.stderr
    assert _new_files(d, before) == []
    # a one-segment base arm does not drive the log's six chambers: refused after reading
    one = tmp_path / "one.yaml"
    cfg = load_arm(None).config.model_dump(mode="json")
    cfg["segments"] = cfg["segments"][:1]
    one.write_text(yaml.safe_dump(cfg))
    r = armctl(
        "calibrate",
        str(seg1_log),
        "--method",
        "tables",
        "-o",
        str(d / "arm.yaml"),
        "--arm",
        str(one),
        "--lengths-csv",
        str(d / "lengths.csv"),
    )
    assert r.returncode == 2, r.stderr
    assert _new_files(d, before) == []
    # and through the library: the same refusal, the same empty folder
    with pytest.raises(InputError):
        calibrate(demo, d / "arm.yaml", lengths_csv=d / "lengths.csv")
    assert _new_files(d, before) == []


def test_lengths_csv_with_a_csv_source_is_refused(tmp_path: Path) -> None:
    src = tmp_path / "in.csv"
    src.write_text("segment,chamber,pressure_kpa,l1_mm,l2_mm,l3_mm\n1,1,40,80,78,78\n")
    with pytest.raises(InputError, match="already a lengths CSV"):
        calibrate(src, tmp_path / "arm.yaml", lengths_csv=tmp_path / "l.csv")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.csv"]
