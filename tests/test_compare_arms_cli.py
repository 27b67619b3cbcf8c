"""``armctl compare-arms``: two or more arms' location errors on one fake-rig log, per group."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from tests._run_helpers import ROOT, armctl

DEFAULT_ARM = ROOT / "armctl" / "data" / "default_arm.yaml"
# the true arm is the built-in arm itself: no ballooning, no marker offset, no noise
IDEAL = """
ballooning: {gradual_per_kpa: 0.0, steep_gain: 0.0}
tracker: {noise_sd_mm: 0.0, marker_offset_mm: [0, 0, 0]}
"""
PROTOCOL = """
name: compare-short
rate_hz: 100
limits: {max_pressure_kpa: 100, max_slew_kpa_s: 50}
steps:
  - {kind: hold, duration_s: 1.0}
  - {kind: capture, label: rest, tags: {pose: rest}, duration_s: 0.5}
  - kind: sweep
    name: short
    chambers: [s1c1, [s1c2, s2c3]]
    levels_kpa: [40, 80]
    repetitions: 2
    rise_s: 2.0
    settle: {tol_kpa: 2.0, settle_s: 0.5, timeout_s: 5.0}
    hold_s: 1.0
    vent_s: 1.0
    rest_s: 1.0
"""


def _json(r) -> dict:
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


def _error(r) -> str:
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    assert "Traceback" not in r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    return lines[0]


@pytest.fixture(scope="module")
def work(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("compare")
    proto = d / "short.yaml"
    proto.write_text(PROTOCOL)
    true = d / "ideal_true.yaml"
    true.write_text(IDEAL)
    log = d / "short.mcap"
    r = armctl(
        "run", str(proto), "--true-arm", str(true), "--time-scale", "0.1", "-q",
        "--out", str(log),
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    wide = d / "wide.yaml"  # the built-in arm with chambers 1 mm further out: bends less
    text = DEFAULT_ARM.read_text()
    assert text.count("chamber_offset_mm: 12.0") == 2
    wide.write_text(text.replace("chamber_offset_mm: 12.0", "chamber_offset_mm: 13.0"))
    return {"dir": d, "log": log, "wide": wide}


def test_the_true_arms_own_arm_wins_every_bent_group(work: dict[str, Path]) -> None:
    rep = _json(
        armctl("compare-arms", str(work["log"]), "--arm", "built-in", "--arm", str(work["wide"]),
               "--json")
    )  # fmt: skip
    assert rep["version"] == 1 and rep["ok"] is True and rep["marker"] == "tip"
    assert [a["label"] for a in rep["arms"]] == ["built-in", str(work["wide"])]
    assert rep["arms"][1]["name"] == "paper-two-segment"
    names = [g["group"] for g in rep["groups"]]
    assert names == [
        "no chamber 0 kPa",
        "short: s1c1 40 kPa",
        "short: s1c1 80 kPa",
        "short: s1c2+s2c3 40 kPa",
        "short: s1c2+s2c3 80 kPa",
    ]
    assert rep["n_groups"] == 5
    for g in rep["groups"]:
        a, b = g["arms"]
        assert a["label"] == "built-in" and b["label"] == str(work["wide"])
        assert set(a) == {"label", "n", "mean_mm", "p95_mm", "max_mm"}
        assert a["n"] == b["n"] == (1 if g["level_kpa"] == 0 else 2)
        for s in (a, b):
            assert s["mean_mm"] <= s["p95_mm"] <= s["max_mm"]
        if g["level_kpa"] == 0:
            # about straight at rest (vented readings wobble by tenths of a kPa): both close
            assert max(a["mean_mm"], b["mean_mm"]) < 0.5
        else:
            # the ideal true arm is the built-in arm: about a millimetre at most (the
            # pressures wobble inside a window; the markers are a 50 Hz subset), the other off
            assert a["mean_mm"] < 2.0 < b["mean_mm"] and b["mean_mm"] > 5 * a["mean_mm"], g
            assert g["better"] == "built-in"
    assert rep["better"] == "built-in"
    assert rep["arms"][0]["groups_better"] >= 4 and rep["arms"][1]["groups_better"] <= 1
    o = rep["arms"][0]["overall"]
    assert o["n"] == 9 and o["mean_mm"] < rep["arms"][1]["overall"]["mean_mm"]


def test_the_built_in_arm_gives_analyzes_numbers(work: dict[str, Path]) -> None:
    """The run predicted with the built-in arm: compare-arms' own predictions of it must give
    analyze's errors, up to the log's rounding of its predictions (0.1 um = 1e-4 mm per axis)."""
    rep = _json(
        armctl("compare-arms", str(work["log"]), "--arm", str(DEFAULT_ARM), "--arm",
               str(work["wide"]), "--json")
    )  # fmt: skip
    ana = _json(armctl("analyze", str(work["log"]), "--json"))
    assert [g["group"] for g in rep["groups"]] == [g["group"] for g in ana["groups"]]
    by_group: dict[str, list[float]] = {}
    for t in ana["trials"]:
        by_group.setdefault(t["group"], []).append(t["error_mm"])
    for g, a in zip(rep["groups"], ana["groups"], strict=True):
        mine = g["arms"][0]
        assert mine["n"] == a["n"]
        assert mine["mean_mm"] == pytest.approx(a["mean_mm"], abs=2e-4)
        assert mine["max_mm"] == pytest.approx(a["max_mm"], abs=2e-4)
        want_p95 = float(np.percentile(by_group[g["group"]], 95))
        assert mine["p95_mm"] == pytest.approx(want_p95, abs=2e-4)


def test_table_names_each_arm_and_the_better(work: dict[str, Path]) -> None:
    r = armctl(
        "compare-arms", str(work["log"]), "--arm", "built-in", "--arm", str(work["wide"]),
        "--arm", str(ROOT / "tests" / "data" / "calibrated_arm.yaml"),
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert "mean mm" in r.stdout and "p95 mm" in r.stdout and "all trials" in r.stdout
    # a row per arm, the group named on its first; the better arm's row is marked
    at = next(i for i, ln in enumerate(lines) if "short: s1c1 80 kPa" in ln)
    rows = lines[at : at + 3]
    assert [("[1]" in ln, "[2]" in ln, "[3]" in ln) for ln in rows] == [
        (True, False, False),
        (False, True, False),
        (False, False, True),
    ]
    assert rows[0].rstrip().endswith("better") and "better" not in rows[1] + rows[2]
    assert f"[2] {work['wide']}" in r.stdout
    assert "[1] built-in (paper-two-segment): better in" in r.stdout


def test_a_tie_has_no_winner() -> None:
    from armctl.analysis.compare_arms import TIE_MM, _better

    def s(mean: float | None) -> dict:
        return {"n": 1, "mean_mm": mean, "p95_mm": mean, "max_mm": mean}

    assert _better(["a", "b"], [s(1.0), s(1.0 + TIE_MM / 2)]) is None
    assert _better(["a", "b"], [s(1.0), s(1.0 + 2 * TIE_MM)]) == "a"
    assert _better(["a", "b", "c"], [s(3.0), s(None), s(2.0)]) == "c"
    assert _better(["a", "b"], [s(3.0), s(None)]) is None


def test_the_segment_end_marker(work: dict[str, Path]) -> None:
    rep = _json(
        armctl("compare-arms", str(work["log"]), "--arm", "built-in", "--arm", str(work["wide"]),
               "--marker", "s1_end", "--json")
    )  # fmt: skip
    assert rep["predicted"] == "segment 1 end"
    g = next(g for g in rep["groups"] if g["group"] == "short: s1c1 80 kPa")
    assert g["better"] == "built-in" and g["arms"][0]["mean_mm"] < 2.0


def test_bad_input_is_one_line_exit_2(work: dict[str, Path], tmp_path: Path) -> None:
    log, wide = str(work["log"]), str(work["wide"])
    bad_arm = tmp_path / "bad.yaml"
    bad_arm.write_text(
        DEFAULT_ARM.read_text().replace("chamber_offset_mm: 12.0", "chamber_offset_mm: -1", 1)
    )
    one_seg = tmp_path / "one.yaml"
    text = DEFAULT_ARM.read_text()
    one_seg.write_text(text[: text.index("  - name: s2")])
    cases = {
        "one arm": (["--arm", "built-in"], "at least two arms"),
        "twice": (["--arm", wide, "--arm", wide], "given twice"),
        "missing arm": (["--arm", "built-in", "--arm", str(tmp_path / "no.yaml")], "not found"),
        "bad arm": (["--arm", "built-in", "--arm", str(bad_arm)], f"{bad_arm}:"),
        "chambers": (["--arm", "built-in", "--arm", str(one_seg)], "3 chambers"),
        "marker": (["--arm", "built-in", "--arm", wide, "--marker", "s2_end"], "tip"),
        "window": (["--arm", "built-in", "--arm", wide, "--window-s", "0"], "--window-s"),
    }
    for name, (args, want) in cases.items():
        line = _error(armctl("compare-arms", log, *args))
        assert want in line, (name, line)
    assert "chamber_offset_mm" in _error(
        armctl("compare-arms", log, "--arm", "built-in", "--arm", str(bad_arm))
    )
    not_log = tmp_path / "x.mcap"
    not_log.write_bytes(b"not an mcap file")
    line = _error(armctl("compare-arms", str(not_log), "--arm", "built-in", "--arm", wide))
    assert str(not_log) in line
    # a run without a marker tracker has nothing to compare with
    bare = tmp_path / "bare.mcap"
    r = armctl("run", str(ROOT / "protocols" / "demo.yaml"), "--tracker", "none",
               "--time-scale", "0.1", "-q", "--out", str(bare))  # fmt: skip
    assert r.returncode == 0, r.stderr
    line = _error(armctl("compare-arms", str(bare), "--arm", "built-in", "--arm", wide))
    assert "no 'tip' marker" in line and str(bare) in line
    bare.unlink()
    r = armctl("compare-arms", log, "--arm", "built-in", "--json")
    assert r.returncode == 2 and json.loads(r.stdout)["ok"] is False
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.yaml", "one.yaml", "x.mcap"]


def test_json_keys_are_the_documented_ones(work: dict[str, Path]) -> None:
    import re

    doc = (ROOT / "docs" / "json.md").read_text()
    row = next(ln for ln in doc.splitlines() if ln.startswith("| `compare-arms` |"))
    text = row.split("|")[2].strip().split("`")[1]
    nested = dict(re.findall(r"(\w+)\[\] \{([^}]*)\}", text))
    top = {k.strip() for k in re.sub(r"\{[^}]*\}|\[\]", "", text).split(",") if k.strip()}
    rep = _json(
        armctl("compare-arms", str(work["log"]), "--arm", "built-in", "--arm", str(work["wide"]),
               "--json")
    )  # fmt: skip
    assert set(rep) == top
    for key, inner in nested.items():
        assert set(rep[key][0]) == {k.strip().removesuffix("[]") for k in inner.split(",")}, key
    assert set(rep["arms"][0]["overall"]) == {"n", "mean_mm", "p95_mm", "max_mm"}
