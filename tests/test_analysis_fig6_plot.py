"""The Fig. 6 plot (``analyze --plot``): y from 0, n labels that overlap nothing, the legend
off the bars; ``--paper`` only for S-motion groups, else a warning that says why."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from _analysis_helpers import PROTOCOLS, injected_log, run_protocol
from _run_helpers import armctl

from armctl.analysis.analyze import analyze_log
from armctl.analysis.fig6_plot import fig6_figure, is_s_motion, paper_comparable


@pytest.fixture(scope="module")
def s_motion_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("smotion")
    text = (PROTOCOLS / "s-motion.yaml").read_text()
    for a, b in (
        ("levels_kpa: [40, 50, 60, 70, 80]", "levels_kpa: [40, 60, 80]"),
        ("repetitions: 5", "repetitions: 2"),
    ):
        assert a in text
        text = text.replace(a, b)
    proto = d / "s.yaml"
    proto.write_text(text)
    log = d / "s.mcap"
    assert run_protocol(proto, log, time_scale=0.02).exit_code == 0
    return log


def _group(chambers: list[str], level: float, n: int = 3, mean: float = 3.0, **kw: Any) -> dict:
    g = {
        "group": "",
        "sweep": kw.get("sweep"),
        "chambers": chambers,
        "level_kpa": level,
        "levels_kpa": kw.get("levels", [level] * len(chambers)),
        "n": n,
        "mean_mm": mean,
        "sd_mm": None if n == 1 else 0.4,
        "max_mm": mean + 0.5,
        "min_mm": mean - 0.5,
    }
    return g


def test_which_groups_the_paper_compares_with() -> None:
    assert is_s_motion(["s1c1", "s2c2", "s2c3"]) and is_s_motion(["s2c1", "s1c2", "s2c3"])
    assert not is_s_motion(["s1c1", "s2c1", "s2c3"])  # same direction on both segments
    assert not is_s_motion(["s1c1", "s2c2"]) and not is_s_motion(["s1c1", "s1c2", "s1c3"])
    s = ["s1c1", "s2c2", "s2c3"]
    assert paper_comparable([_group(s, 40), _group(s, 80)]) == (True, None)
    ok, why = paper_comparable([_group(["s1c1"], 40), _group(["s2c1"], 40)])
    assert not ok and "S motion" in why and "s1c1, s2c1" in why
    assert not paper_comparable([_group(s, 90)])[0]  # outside the paper's 40-80 kPa
    assert not paper_comparable([_group(s, 50, levels=[50, 30, 30])])[0]


def _boxes(fig: Any) -> tuple[Any, Any, list[Any], Any]:
    ax = fig.axes[0]
    r = fig.canvas.get_renderer()
    ticks = [t.get_window_extent(r) for t in ax.get_xticklabels() if t.get_text()]
    leg = fig.legends[0].get_window_extent(r) if fig.legends else None
    return ax, ax.get_window_extent(r), ticks, leg


def test_the_figure_starts_at_zero_and_nothing_overlaps() -> None:
    groups = []
    for k, ch in enumerate((["s1c1"], ["s2c1"], ["s1c1", "s2c2", "s2c3"])):
        for lv in (40.0, 50.0, 60.0, 70.0, 80.0):
            groups.append(_group(ch, lv, n=5 - k, mean=2.0 + k + (30.0 if lv == 80 else 0.0)))
    fig = fig6_figure(groups, "t", paper=True)
    ax, axes_box, ticks, leg = _boxes(fig)
    assert ax.get_ylim()[0] == 0.0
    assert ax.get_ylim()[1] >= 39.5 + 3.32  # the paper's 80 kPa point fits
    labels = [t.get_text() for t in ax.get_xticklabels()]
    assert labels == [f"{lv}\nn=3-5" for lv in (40, 50, 60, 70, 80)]
    assert all(not a.overlaps(b) for i, a in enumerate(ticks) for b in ticks[i + 1 :])
    assert all(t.y1 <= axes_box.y0 + 1 for t in ticks)  # under the axes, off the data
    assert leg is not None and not leg.overlaps(axes_box)  # the legend is off the bars
    assert len(fig.legends[0].get_texts()) == 3 + 2  # three series, two paper entries
    # series at one level are set apart so their bars do not cover each other
    xs = sorted({round(float(x), 6) for line in ax.get_lines() for x in line.get_xdata()})
    assert len([x for x in xs if 38.5 < x < 41.5]) == 3


def test_one_trial_points_have_no_bar_and_the_note_says_so() -> None:
    fig = fig6_figure([_group(["s1c1"], 40, n=1), _group(["s1c1"], 60, n=2)], "t")
    ax = fig.axes[0]
    assert "no bar where n=1 (1 point(s)" in ax.get_title()
    assert [t.get_text() for t in ax.get_xticklabels()] == ["40\nn=1", "60\nn=2"]


def test_paper_on_an_s_motion_log_draws_it(s_motion_log: Path, tmp_path: Path) -> None:
    png = tmp_path / "fig6.png"
    rep = analyze_log(s_motion_log, plot=png, paper=True)
    assert rep["paper_overlay"] == {"drawn": True, "comparable": True, "reason": None}
    assert not [w for w in rep["warnings"] if "--paper" in w]
    assert png.stat().st_size > 5000
    assert [g["level_kpa"] for g in rep["groups"]] == [40.0, 60.0, 80.0]
    assert all(g["n"] == 2 for g in rep["groups"])


def test_paper_elsewhere_says_why_not(tmp_path: Path) -> None:
    log = tmp_path / "inj.mcap"
    injected_log(log)  # every chamber at each level: no S motion
    png = tmp_path / "fig6.png"
    r = armctl("analyze", str(log), "--plot", str(png), "--paper", "--json")
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout)
    ov = rep["paper_overlay"]
    assert ov["drawn"] is False and ov["comparable"] is False and "S motion" in ov["reason"]
    assert ov["reason"] in rep["warnings"]
    assert png.stat().st_size > 5000  # the log's own values are still plotted
    human = armctl("analyze", str(log), "--plot", str(tmp_path / "b.png"), "--paper")
    assert human.returncode == 0
    assert "the paper's values are not drawn" in human.stdout + human.stderr
    plain = json.loads(armctl("analyze", str(log), "--json").stdout)
    assert plain["paper_overlay"] is None
    no_plot = json.loads(armctl("analyze", str(log), "--paper", "--json").stdout)
    assert no_plot["paper_overlay"]["drawn"] is False
