"""``armctl runs [DIR]``: a folder of run logs as a table, filtered with SQL, exported.

Thin layer over :mod:`armctl.catalogue`; the index beside the logs makes a second listing
cheap. ``--export OUT --format F`` exports the logs listed (:mod:`armctl.export`). A plain
command line is read without typer (:mod:`armctl.cli.fast_args`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from armctl.cli import collector
from armctl.cli import fast_args as fa
from armctl.cli.common import FORCE_HELP, JSON_HELP, emit, styled
from armctl.cli.progress import quiet_option

_OPTIONS = {
    "--where": ("where", str, None),
    "--sort": ("sort", str, None),
    "--export": ("export", Path, None),
    "--format": ("fmt", str, "parquet"),
}
_FLAGS = {"-q": "quiet", "--quiet": "quiet", "--force": "force", "--json": "as_json"}

RUNS_HELP = """List the run logs (*.mcap) of a folder: name, start, duration, protocol, arm,
rig, backend, exit code, samples, topics, lab metadata and the log's state (complete,
truncated, damaged, unreadable). Only each log's summary and metadata are read; an index
(DIR/.armctl-runs.sqlite, keyed by path, size and mtime) caches them.

--where is an SQL expression over the fields (e.g. "protocol = 's-motion' and exit_code = 0");
--sort names a field (-field: descending). The fields are listed by --json and in
docs/analysis.md.
"""

SHOWN = (
    "name", "start_utc", "duration_s", "protocol", "arm", "rig", "backend", "exit_code", "samples"
)  # fmt: skip


def list_runs(folder: Path, where: str | None, sort: str | None) -> dict[str, Any]:
    """The ``armctl runs --json`` object."""
    import time  # lazy: start-up: loaded only when this command runs

    from armctl.catalogue import index, query  # lazy: start-up: loaded only when this command runs
    from armctl.catalogue.fields import FIELDS
    from armctl.errors import InputError

    if not folder.is_dir():
        raise InputError("not a folder", file=str(folder))
    probe = index.empty()  # a bad --where or --sort is refused before the index is written
    try:
        query.select(probe, None, where, sort)
    finally:
        probe.close()
    started = time.perf_counter()
    logs = sorted(p for p in folder.glob("*.mcap") if p.is_file())
    db, where_index, read = index.refresh(folder, logs)
    try:
        rows = query.select(db, where_index, where, sort)
    finally:
        db.close()
    return {
        "ok": True,
        "folder": str(folder),
        "index": None if where_index is None else str(where_index),
        "logs_read": read,
        "count": len(rows),
        "fields": [{"name": n, "type": t, "meaning": m} for n, t, m in FIELDS],
        "runs": rows,
        "elapsed_s": round(time.perf_counter() - started, 3),
    }


def _human(res: dict[str, Any], con: Any) -> None:
    from rich.table import Table  # lazy: start-up: loaded only when this command runs

    table = Table(*SHOWN, "topics", "lab", "state", box=None, pad_edge=False)
    for r in res["runs"]:
        cells = ["-" if r[k] is None else str(r[k]) for k in SHOWN]
        topics = str(len(r["topics"].split(","))) if r["topics"] else "-"
        lab = "-" if r["lab"] in (None, "{}") else r["lab"]
        table.add_row(*cells, topics, lab, r["state"])
    con.print(table)
    for r in res["runs"]:
        if r["state"] != "complete":
            con.print(styled((f"{r['name']}: {r['state']}", "yellow"), f" ({r['error']})"))
    con.print(f"{res['count']} run(s) in {res['folder']}")


def runs_main(
    folder: Path,
    where: str | None,
    sort: str | None,
    export: Path | None,
    fmt: str,
    quiet: bool,
    force: bool,
    as_json: bool,
) -> None:
    """The command, however its line was read (typer or :func:`fast_args`)."""
    collector.settled()  # one log's summary after another: collected as usual
    res = list_runs(folder, where, sort)
    if export is not None:
        # lazy: start-up: loaded only when this command runs
        from armctl.cli.export_cmd import export_logs
        from armctl.errors import InputError

        paths = [Path(r["path"]) for r in res["runs"] if r["state"] != "unreadable"]
        if not paths:
            raise InputError("no readable log is listed: nothing to export", field="--export")
        res["export"] = export_logs(paths, export, fmt, force=force, quiet=quiet, folder=True)
    emit(res, as_json, lambda con: _human(res, con))
    if export is not None and not as_json:
        ex = res["export"]
        con_line = f"exported {len(ex['runs'])} run(s), {ex['rows']} rows -> {ex['out']}"
        # lazy: start-up: loaded only when this command runs
        from armctl.cli.common import console

        console().print(con_line)


def fast_args(args: list[str]) -> dict[str, Any] | None:
    """A plain ``armctl runs`` line's arguments, or None to let typer read it."""
    return fa.parse(args, "runs", _OPTIONS, _FLAGS, [("folder", Path("runs"))])


def fast_main(opts: dict[str, Any]) -> None:
    runs_main(**opts)


def register(app: Any) -> None:
    import typer  # lazy: typer only to build the CLI (a plain runs line never loads it)

    @app.command("runs", help=RUNS_HELP, short_help="List a folder of run logs; filter; export.")
    def runs_cmd(
        folder: Path = typer.Argument(Path("runs"), help="Folder of logs."),
        where: str = typer.Option(None, "--where", help="SQL expression over the fields."),
        sort: str = typer.Option(None, "--sort", help="Sort by FIELD (-FIELD: descending)."),
        export: Path = typer.Option(None, "--export", help="Export the runs listed to OUT."),
        fmt: str = typer.Option("parquet", "--format", help="Export format: parquet, csv, mat."),
        quiet: bool = quiet_option(),
        force: bool = typer.Option(False, "--force", help=FORCE_HELP),
        as_json: bool = typer.Option(False, "--json", help=JSON_HELP),
    ) -> None:
        runs_main(folder, where, sort, export, fmt, quiet, force, as_json)
