"""``armctl export LOG.mcap|DIR -o OUT``: a run log's topics as Parquet, .mat or CSV tables.

Thin layer over :mod:`armctl.export.job`; pyarrow and scipy are imported only when a table is
written, so ``armctl --help`` does not load them. A plain command line is read without typer
(:func:`fast_args`, :mod:`armctl.cli.fast_args`): an export's start-up is numpy and pyarrow.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from armctl.cli import collector
from armctl.cli import fast_args as fa
from armctl.cli.common import FORCE_HELP, JSON_HELP, emit, styled
from armctl.cli.progress import CountBar, quiet_option, showing

_OPTIONS = {
    "-o": ("out", Path, None),
    "--out": ("out", Path, None),
    "--format": ("fmt", str, "parquet"),
    "--topics": ("topics", str, None),
    "--start": ("start", float, None),
    "--end": ("end", float, None),
}
_FLAGS = {"-q": "quiet", "--quiet": "quiet", "--force": "force", "--json": "as_json"}

EXPORT_HELP = """Export a run log (or every .mcap log in a folder) as tables: one per topic,
named after it (/pressure/measured -> pressure_measured), each with log_time_ns (int64) and
t_s (seconds from the run's start); chamber columns by chamber and unit (s1c1_kpa, ...),
markers wide (tip_position_x_mm, ...), protocol steps with their end times.

Formats: parquet (needs pyarrow: pip install 'armctl[export]'; OUT/<table>.parquet, a folder
gives OUT/run=<name>/<table>.parquet for DuckDB/polars globs), mat (OUT.mat, one struct per
table plus meta; a folder gives OUT/<name>.mat), csv (OUT/<table>.csv and OUT/meta.json).
The run's metadata and the log's sha256 go with every export. See docs/analysis.md.
"""


def _split_topics(text: str | None) -> list[str] | None:
    if text is None:
        return None
    from armctl.errors import InputError  # lazy: start-up: loaded only when this command runs

    topics = [t.strip() for t in text.split(",") if t.strip()]
    if not topics:
        raise InputError("expected a comma-separated list of topics", field="--topics")
    return topics


def export_logs(
    inputs: list[Path],
    out: Path,
    fmt: str,
    *,
    force: bool,
    topics: list[str] | None = None,
    start: float | None = None,
    end: float | None = None,
    quiet: bool = False,
    folder: bool | None = None,
    hashes: Any = None,
) -> dict[str, Any]:
    """Plan (every check), then export with a progress bar when stderr is a terminal;
    ``hashes``: the sources' sha256 already being computed (:class:`armctl.export.meta.Hashes`)."""
    from armctl.errors import InputError  # lazy: start-up: loaded only when this command runs
    from armctl.export.job import plan_export, run_export
    from armctl.export.tables import Window

    for flag, v in (("--start", start), ("--end", end)):
        if v is not None and not 0 <= v < math.inf:  # NaN fails it too
            raise InputError(
                f"must be a finite number of seconds >= 0 from the run's start, not {v}",
                field=flag,
            )
    if start is not None and end is not None and end < start:
        raise InputError(f"must not be before --start ({start})", field="--end")
    job = plan_export(inputs, out, fmt, force=force, topics=topics, folder=folder, hashes=hashes)
    collector.settled()  # numpy, pyarrow, the logs' summaries: no collection scans them again
    window = Window(start, end)
    if showing(quiet) and job.n_tables > 1:
        with CountBar(job.n_tables, "export", "tables") as bar:
            return run_export(job, window, bar)
    return run_export(job, window)


def _human(res: dict[str, Any], con: Any) -> None:
    for r in res["runs"]:
        state = "  (truncated log: what it holds)" if r["truncated"] else ""
        con.print(styled((r["source"], "bold"), f" -> {len(r['files'])} file(s){state}"))
        for t in r["tables"]:
            con.print(f"  {t['name']:<28} {t['rows']:>9} rows  {t['file']}")
        for w in r["warnings"]:
            con.print(styled(("warning:", "yellow"), f" {w}"))
    for s in res["skipped"]:
        con.print(styled(("skipped:", "yellow"), f" {s}"))
    con.print(
        f"{res['rows']} rows ({res['samples']} samples) as {res['format']} in "
        f"{res['elapsed_s']:.2f} s -> {res['out']}"
    )


def export_main(
    source: Path,
    out: Path,
    fmt: str,
    topics: str | None,
    start: float | None,
    end: float | None,
    quiet: bool,
    force: bool,
    as_json: bool,
) -> None:
    """The command, however its line was read (typer or :func:`fast_args`). A log's sha256
    is computed from the start, beside the imports (numpy, pyarrow) and the checks."""
    # lazy: start-up: loaded only when this command runs (the hashing before numpy and pyarrow)
    from armctl.export.meta import Hashes

    hashes = Hashes([source]) if source.is_file() else None
    from armctl.export.job import find_logs  # lazy: start-up: numpy, the log reader

    logs, folder = find_logs(source)
    res = export_logs(
        logs,
        out,
        fmt,
        force=force,
        topics=_split_topics(topics),
        start=start,
        end=end,
        quiet=quiet,
        folder=folder,
        hashes=hashes,
    )
    emit(res, as_json, lambda con: _human(res, con))


def fast_args(args: list[str]) -> dict[str, Any] | None:
    """A plain ``armctl export`` line's arguments, or None to let typer read it."""
    return fa.parse(args, "export", _OPTIONS, _FLAGS, [("source", None)], ("source", "out"))


def fast_main(opts: dict[str, Any]) -> None:
    export_main(**opts)


def register(app: Any) -> None:
    import typer  # lazy: typer only to build the CLI (a plain export line never loads it)

    @app.command("export", help=EXPORT_HELP, short_help="Export a log's topics as tables.")
    def export_cmd(
        source: Path = typer.Argument(..., help="A run log (.mcap) or a folder of logs."),
        out: Path = typer.Option(..., "-o", "--out", help="Output folder (or FILE.mat)."),
        fmt: str = typer.Option("parquet", "--format", help="parquet, csv or mat."),
        topics: str = typer.Option(
            None, "--topics", help="Only these topics, comma-separated [default: all]."
        ),
        start: float = typer.Option(None, "--start", help="From S seconds after the start."),
        end: float = typer.Option(None, "--end", help="Up to S seconds after the start."),
        quiet: bool = quiet_option(),
        force: bool = typer.Option(False, "--force", help=FORCE_HELP),
        as_json: bool = typer.Option(False, "--json", help=JSON_HELP),
    ) -> None:
        export_main(source, out, fmt, topics, start, end, quiet, force, as_json)
