"""``armctl compare-arms LOG --arm A.yaml --arm B.yaml``: two or more arms' errors on one log.

Thin layer over :mod:`armctl.analysis.compare_arms` (docs/analysis.md, docs/json.md).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from armctl.cli.common import JSON_HELP, emit, print_warnings

COMPARE_HELP = """Which arm file predicts a run log better: every arm's location error
(predicted point from the measured pressures against its marker, over analyze's capture
windows) per capture group: n, mean, p95 and max for each arm, and which is better (lower
mean). Use a log the arms were not fitted on (an S-motion or random-pose run)."""


def _mm(v: float | None) -> str:
    return "-" if v is None else f"{v:.2f}"


def _rows(t: Any, group: str, stats: list[dict[str, Any]], labels: list[str], best: Any) -> None:
    """One row per arm: the group named on the first, the better arm marked."""
    for k, (label, st) in enumerate(zip(labels, stats, strict=True)):
        tie = best is None and k == 0
        mark = "tie" if tie else ("better" if best is not None and label == best else "")
        t.add_row(
            group if k == 0 else "",
            f"[{k + 1}]",
            str(st["n"]),
            _mm(st["mean_mm"]),
            _mm(st["p95_mm"]),
            _mm(st["max_mm"]),
            mark,
        )


def _table(rep: dict[str, Any], con: Any) -> None:
    from rich.table import Table  # lazy: start-up: loaded only when this command runs

    labels = [a["label"] for a in rep["arms"]]
    t = Table(
        title=f"location error of the {rep['predicted']} per capture group "
        f"(protocol {rep['protocol']})",
        show_edge=False,
    )
    t.add_column("group", no_wrap=True)
    t.add_column("arm", no_wrap=True)
    for c in ("n", "mean mm", "p95 mm", "max mm"):
        t.add_column(c, justify="right", no_wrap=True)
    t.add_column("", no_wrap=True)
    for g in rep["groups"]:
        _rows(t, g["group"], g["arms"], labels, g["better"])
    t.add_section()
    _rows(t, "all trials", [a["overall"] for a in rep["arms"]], labels, rep["better"])
    con.print(t)
    for k, a in enumerate(rep["arms"]):
        con.print(
            f"[{k + 1}] {a['label']} ({a['name']}): better in {a['groups_better']} of "
            f"{rep['n_groups']} groups"
        )
    print_warnings(con, rep.get("warnings"))


def register(app: typer.Typer) -> None:
    @app.command(
        "compare-arms",
        help=COMPARE_HELP,
        short_help="Which arm file predicts a log better, per group.",
    )
    def compare_arms(
        log: Path = typer.Argument(..., help="Run log (MCAP) with measured pressures and markers."),
        arm: list[str] = typer.Option(
            ...,
            "--arm",
            metavar="<file|built-in>",
            help="An arm file to compare, or 'built-in' (give two or more).",
        ),
        window_s: float = typer.Option(
            0.2, "--window-s", help="Averaging window at a capture (s), at least a tracker period."
        ),
        marker: str = typer.Option(
            "tip", "--marker", help="Marker compared: tip, or s<k>_end (a segment not the last)."
        ),
        as_json: bool = typer.Option(False, "--json", help=JSON_HELP),
    ) -> None:
        # lazy: start-up: loaded only when this command runs
        from armctl.analysis.compare_arms import compare_arms as run_compare

        rep = run_compare(log, arm, window_s=window_s, marker=marker)
        emit(rep, as_json, lambda con: _table(rep, con))
