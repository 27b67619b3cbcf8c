"""``analyze`` on a hysteresis sweep (``return: down``): a level reached going up and the same
level reached coming down are separate groups (the points' ``direction`` tag), in the JSON,
the table and the plot's series. Real runs of a small sweep on the fake rig."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
from _analysis_helpers import run_protocol
from _run_helpers import armctl

from armctl.analysis.analyze import analyze_log
from armctl.analysis.fig6_plot import fig6_figure

REPS = 2
LEVELS = [40, 60, 80]
SMALL_HYSTERESIS = f"""\
name: small-hysteresis
description: one chamber up through 40, 60, 80 kPa and back down, twice
rate_hz: 100
limits: {{max_pressure_kpa: 100, max_slew_kpa_s: 100}}
steps:
  - kind: vent
  - kind: sweep
    name: loop
    chambers: [s1c1]
    levels_kpa: {LEVELS}
    return: down
    repetitions: {REPS}
    order: [group, repetition, level]
    rise_s: 0.4
    settle: {{tol_kpa: 2.0, settle_s: 0.3, timeout_s: 3.0}}
    hold_s: 0.5
    vent_s: 1.0
    rest_s: 1.0
"""


@pytest.fixture(scope="module")
def loop_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("hysteresis")
    proto = d / "loop.yaml"
    proto.write_text(SMALL_HYSTERESIS)
    out = d / "loop.mcap"
    run_protocol(proto, out, time_scale=0.05)
    return out


def test_up_and_down_are_separate_groups(loop_log: Path) -> None:
    rep = analyze_log(loop_log)
    assert rep["n_trials"] == REPS * (2 * len(LEVELS) - 1)
    got = [(g["level_kpa"], g["direction"], g["n"]) for g in rep["groups"]]
    # at a level: up, then down; the top is the turning point, reached going up only
    assert got == [
        (40.0, "up", REPS),
        (40.0, "down", REPS),
        (60.0, "up", REPS),
        (60.0, "down", REPS),
        (80.0, "up", REPS),
    ]
    assert len({g["group"] for g in rep["groups"]}) == len(got)
    assert rep["groups"][2]["group"] == "loop: s1c1 60 kPa up"
    assert rep["groups"][3]["group"] == "loop: s1c1 60 kPa down"
    assert "going up and going down" in rep["grouping"]
    by_name = {g["group"]: g for g in rep["groups"]}
    for t in rep["trials"]:  # every trial sits in the group of its own direction
        g = by_name[t["group"]]
        assert t["direction"] == g["direction"]
        assert t["level_kpa"] == g["level_kpa"]
        assert t["direction"] in t["label"].split()


def test_kept_apart_the_points_repeat(loop_log: Path) -> None:
    """The fake regulators' hysteresis puts 60 kPa-up and 60 kPa-down apart: pooled, the
    spread would be that offset; kept apart, each group repeats within a fraction of it."""
    rep = analyze_log(loop_log)
    up, down = (g for g in rep["groups"] if g["level_kpa"] == 60.0)
    apart = float(np.linalg.norm(np.subtract(up["mean_measured_mm"], down["mean_measured_mm"])))
    for g in (up, down):
        assert g["repeatability"]["rms_from_mean_mm"] < apart / 3


def test_table_and_json_show_the_direction(loop_log: Path) -> None:
    r = armctl("analyze", str(loop_log), "--json")
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout)
    assert [g["direction"] for g in rep["groups"]] == ["up", "down", "up", "down", "up"]
    r = armctl("analyze", str(loop_log), env={**os.environ, "COLUMNS": "120"})
    assert r.returncode == 0, r.stderr
    header = next(line for line in r.stdout.splitlines() if "level kPa" in line)
    assert "up/down" in header, r.stdout
    rows = [line.split() for line in r.stdout.splitlines() if line.lstrip().startswith("loop")]
    assert [(row[4], row[6]) for row in rows] == [
        ("40", "up"),
        ("40", "down"),
        ("60", "up"),
        ("60", "down"),
        ("80", "up"),
    ]


def test_plot_draws_up_and_down_as_two_series(loop_log: Path) -> None:
    rep = analyze_log(loop_log)
    fig = fig6_figure(rep["groups"], "hysteresis")
    labels = [t.get_text() for leg in fig.legends for t in leg.get_texts()]
    assert labels == ["loop: s1c1 (up)", "loop: s1c1 (down)"]
