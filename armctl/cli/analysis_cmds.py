"""``armctl analyze``, ``armctl calibrate``, ``armctl import-markers``: the paper's analyses.

Thin layer over :mod:`armctl.analysis` (docs/analysis.md is the long form).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from armctl.cli.common import FORCE_HELP, JSON_HELP, emit, print_warnings

ANALYZE_HELP = """Location error (paper Fig. 6): distance between the predicted point (from the
measured pressures) and its marker, averaged over each capture's still window; mean, SD, max
and n per group of trials that commanded the same thing (sweep, chambers, level, and up or
down in a hysteresis sweep), and repeatability across repetitions."""

CALIBRATE_HELP = """Identify the arm from identification data. A log with segment-end markers:
the whole model (rest lengths, per-chamber curves, chamber angles, ballooning d(p), marker
offsets, optionally gravity sag) fitted to every marker sample by robust least squares, with
held-out validation by capture group; exit 1 and nothing written when a held-out group is worse
than the base arm (unless --force). --method tables, or a lengths CSV
(segment,chamber,pressure_kpa,l1_mm,l2_mm,l3_mm): the paper's Fig. 5 tables. Writes an arm YAML
that works with predict, run --arm and replay --predict-only."""

IMPORT_HELP = """Add a tracker's marker export (CSV: time_s,marker,x_mm,y_mm,z_mm) to a log as
/markers/measured, in a NEW log (the input is never modified). Clock rule: CSV time 0 is the
log's first capture mark (--align capture) or its first sample (--align start), plus
--offset-s."""


def _mm(v: float | None) -> str:
    """A figure in mm for a table; '-' where it is undefined (an SD of one trial)."""
    return "-" if v is None else f"{v:.2f}"


def _levels_table(rep: dict[str, Any], con: Any) -> None:
    from rich.table import Table  # lazy: start-up: loaded only when this command runs

    t = Table(
        title=f"location error of the {rep['predicted']} ({rep['n_trials']} trials, "
        f"protocol {rep['protocol']})",
        show_edge=False,
    )
    t.add_column("sweep", no_wrap=True)
    t.add_column("chambers", min_width=14)  # wraps: mixed poses name each chamber's level
    t.add_column("level kPa", justify="right")
    # a hysteresis sweep's levels are reached going up and going down: separate groups
    directed = any(g.get("direction") for g in rep["groups"])
    if directed:
        t.add_column("up/down")
    for c in ("n", "mean mm", "SD mm", "max mm", "repeat. RMS mm"):
        t.add_column(c, justify="right")
    for g in rep["groups"]:
        levels = [v for v in g.get("levels_kpa") or [] if v is not None]
        if len(set(levels)) > 1:  # chambers at different levels: each one's level
            chambers = " + ".join(f"{c} {v:g}" for c, v in zip(g["chambers"], levels, strict=False))
        else:
            chambers = "+".join(g["chambers"]) or "-"
        way = [g.get("direction") or "-"] if directed else []
        t.add_row(
            g["sweep"] or "-",
            chambers,
            f"{g['level_kpa']:g}",
            *way,
            str(g["n"]),
            _mm(g["mean_mm"]),
            _mm(g["sd_mm"]),
            _mm(g["max_mm"]),
            _mm(g["repeatability"]["rms_from_mean_mm"]),
        )
    con.print(t)
    con.print(f"groups: {rep['grouping']}")
    print_warnings(con, rep.get("warnings"))
    if rep.get("plot"):
        con.print(f"plot: {rep['plot']}")


def _identify_human(rep: dict[str, Any], con: Any) -> None:
    from rich.table import Table  # lazy: start-up: loaded only when this command runs

    t = Table(
        title=f"tip error per capture group ({rep['captures']} captures, {rep['folds']} folds "
        "by group), mm: mean / p95 / max",
        show_edge=False,
    )
    for c in ("group", "n", "base arm", "in-sample", "held-out", ""):
        t.add_column(c, no_wrap=True, justify="left" if c == "group" else "right")

    def f(e: dict[str, Any]) -> str:
        if e["mean_mm"] is None:
            return "-"
        return f"{e['mean_mm']:.2f} / {e['p95_mm']:.2f} / {e['max_mm']:.2f}"

    for r in rep["per_group"]:
        t.add_row(
            r["group"], str(r["base"]["n"]), f(r["base"]), f(r["in_sample"]), f(r["held_out"]),
            "WORSE" if r["worse_than_base"] else "",
        )  # fmt: skip
    con.print(t)
    held = rep["held_parameters"]
    con.print(
        f"fit: {rep['marker_samples']} marker samples, RMS {rep['fit_rms_mm']:.3f} mm, "
        f"{rep['fit_seconds']:.1f} s; held at the base arm's values ({len(held)}): "
        + (", ".join(held) if held else "none")
    )
    if rep["worse_groups"]:
        con.print(
            f"HELD-OUT ERROR WORSE THAN THE BASE ARM in {len(rep['worse_groups'])} "
            f"group(s): {', '.join(rep['worse_groups'])}"
        )
        con.print(
            "nothing written (use --force to write it anyway)"
            if rep["refused"]
            else f"written anyway (--force) -> {rep['out']}"
        )
    else:
        con.print(f"every held-out group at or below the base arm's error -> {rep['out']}")
    print_warnings(con, rep.get("warnings"))


def _calib_human(rep: dict[str, Any], con: Any) -> None:
    if rep.get("source_kind") == "log-markers":
        _identify_human(rep, con)
        return
    con.print(
        f"calibrated {len(rep['segments'])} segment(s) (fitted: "
        f"{', '.join(str(k) for k in rep['fitted_segments'])}) from {rep['rows']} rows "
        f"({rep['source_kind']}) -> {rep['out']}"
    )
    for s in rep["segments"]:
        a, p = s["actuated"], s["passive"]
        pts = ", ".join(f"{x:g}:{y:.1f}" for x, y in a["table"])
        con.print(
            f"  segment {s['segment']}: rest {s['rest_mm']:.2f} mm; actuated {pts} "
            f"(residual RMS {a['residual_rms_mm']:.3f} mm, max {a['residual_max_mm']:.3f})"
            f"; passive RMS {p['residual_rms_mm']:.3f} mm"
        )
    for k in rep.get("segments_from_base_arm") or []:
        con.print(
            f"  segment {k}: from the base arm {rep['base_arm']} (no pressurised rows for it "
            "in the data)"
        )
    print_warnings(con, rep.get("warnings"))


def register(app: typer.Typer) -> None:
    @app.command(
        "analyze", help=ANALYZE_HELP, short_help="Location error of a run log (paper Fig. 6)."
    )
    def analyze(
        log: Path = typer.Argument(..., help="Run log (MCAP) with predictions and markers."),
        plot: Path = typer.Option(None, "--plot", help="Write a Fig. 6-like PNG."),
        window_s: float = typer.Option(
            0.2, "--window-s", help="Averaging window at a capture (s), at least a tracker period."
        ),
        marker: str = typer.Option(
            "tip",
            "--marker",
            help="Marker compared with its prediction: tip, or s<k>_end (a segment not the last).",
        ),
        paper: bool = typer.Option(
            False, "--paper", help="Show the paper's Fig. 6 values on the plot (S-motion logs)."
        ),
        force: bool = typer.Option(False, "--force", help=FORCE_HELP),
        as_json: bool = typer.Option(False, "--json", help=JSON_HELP),
    ) -> None:
        from armctl.cli.analyze_fast import analyze_main  # lazy: start-up: when it runs

        analyze_main(log, plot, window_s, marker, paper, force, as_json, human=_levels_table)

    @app.command(
        "calibrate", help=CALIBRATE_HELP, short_help="Fit the pressure-to-length tables (Fig. 5)."
    )
    def calibrate(
        source: Path = typer.Argument(..., help="Identification log (MCAP) or lengths CSV."),
        out: Path = typer.Option(..., "-o", "--out", help="Arm YAML to write."),
        arm: Path = typer.Option(None, "--arm", help="Base arm [default: the log's, or built-in]."),
        plot: Path = typer.Option(None, "--plot", help="Write a Fig. 5-like PNG."),
        lengths_csv: Path = typer.Option(
            None, "--lengths-csv", help="Also write the derived lengths (log input) as CSV."
        ),
        window_s: float = typer.Option(0.2, "--window-s", help="Averaging window after a capture."),
        method: str = typer.Option(
            "markers",
            "--method",
            help="Log input: markers (fit the whole model to the marker samples, validated "
            "on held-out capture groups) or tables (the paper's Fig. 5 tables from lengths "
            "derived per pose).",
        ),
        gravity: bool = typer.Option(
            False, "--gravity", help="Also fit a gravity sag coefficient (--method markers)."
        ),
        force: bool = typer.Option(False, "--force", help=FORCE_HELP),
        as_json: bool = typer.Option(False, "--json", help=JSON_HELP),
    ) -> None:
        # lazy: start-up: loaded only when this command runs
        from armctl.analysis.calibrate import calibrate as run_calibrate
        from armctl.log.heap import keep_freed_memory

        keep_freed_memory()
        rep = run_calibrate(
            source,
            out,
            arm_path=arm,
            plot=plot,
            window_s=window_s,
            lengths_csv=lengths_csv,
            force=force,
            gravity=gravity,
            method=method,
        )
        emit(rep, as_json, lambda con: _calib_human(rep, con))
        if rep.get("refused"):  # a held-out group worse than the base arm: nothing written
            raise typer.Exit(1)

    @app.command(
        "import-markers", help=IMPORT_HELP, short_help="Add a tracker's marker CSV to a log."
    )
    def import_markers(
        log: Path = typer.Argument(..., help="Run log (MCAP); only read."),
        csv_file: Path = typer.Argument(..., help="Marker CSV (time_s,marker,x_mm,y_mm,z_mm)."),
        out: Path = typer.Option(None, "-o", "--out", help="New log [default: LOG-markers.mcap]."),
        align: str = typer.Option("capture", "--align", help="CSV time 0 = capture | start."),
        offset_s: float = typer.Option(0.0, "--offset-s", help="Added to every CSV time (s)."),
        force: bool = typer.Option(False, "--force", help=FORCE_HELP),
        as_json: bool = typer.Option(False, "--json", help=JSON_HELP),
    ) -> None:
        # lazy: start-up: loaded only when this command runs
        from armctl.analysis.markers import import_markers as run_import

        dest = out if out is not None else log.with_name(f"{log.stem}-markers.mcap")
        rep = run_import(log, csv_file, dest, align_to=align, offset_s=offset_s, force=force)
        emit(
            rep,
            as_json,
            lambda con: con.print(
                f"{rep['frames']} marker frame(s) ({', '.join(rep['markers'])}) added -> "
                f"{rep['out']}"
                + (
                    f"; {rep['frames_dropped_outside_log']} outside the log dropped"
                    if rep["frames_dropped_outside_log"]
                    else ""
                )
            ),
        )
