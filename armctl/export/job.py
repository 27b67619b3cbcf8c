"""The whole export of one log or a folder of logs (``armctl export``, ``armctl runs --export``).

    job = plan_export([Path("runs/a.mcap")], Path("out"), "parquet", force=False)  # checks
    result = run_export(job, Window(start_s=5.0), progress=None)                 # writes

:func:`plan_export` opens every log (summary only), names every table and checks every output
file (no replacing without ``force``, writable folders, .mat size from the fixed layouts)
before anything is read or written. Layout of the output ``OUT``:

- one log: ``OUT/<table>.parquet`` | ``OUT/<table>.csv`` + ``OUT/meta.json`` | ``OUT`` is the
  ``.mat`` file;
- a folder: ``OUT/run=<name>/<table>.parquet`` (hive partitioning: DuckDB and polars read
  every run at once with a glob, ``run`` becomes a column) | ``OUT/run=<name>/<table>.csv`` +
  ``meta.json`` | ``OUT/<name>.mat``.

Tables are taken per-sample ones first, the biggest first (:func:`read_order`), by
:data:`WORKERS` threads that each read a table and write it (Parquet, CSV) before taking the
next: two tables in memory at most, besides the log's; a .mat file holds every table of its
log and is written once they are read. The source's sha256 is hashed on a thread of its own
(:class:`armctl.export.meta.Hashes` from the command's start).
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from armctl.digest import sha256_file
from armctl.errors import InputError
from armctl.export import tables as tb
from armctl.export.meta import Hashes, export_meta
from armctl.export.names import run_name
from armctl.log.reader import open_log
from armctl.outputs import check_output

FORMATS = ("parquet", "csv", "mat")
SUFFIX = {"parquet": ".parquet", "csv": ".csv"}
Progress = Callable[[int, int], None]


@dataclass
class LogJob:
    log: Any
    run: str
    plans: list[tb.TablePlan]
    files: dict[str, Path]  # table name -> output file (.mat: one file for every table)
    meta_file: Path | None = None


@dataclass
class ExportJob:
    fmt: str
    out: Path
    force: bool
    logs: list[LogJob]
    folder: bool
    skipped: list[str] = field(default_factory=list)  # folder inputs that are not logs
    hashes: Hashes | None = None  # sources already being hashed (else hashed per log)

    @property
    def n_tables(self) -> int:
        return sum(len(j.plans) for j in self.logs)


def find_logs(path: Path) -> tuple[list[Path], bool]:
    """(logs, is_folder): a folder's ``*.mcap`` files (not its subfolders), sorted by name."""
    if path.is_dir():
        logs = sorted(p for p in path.glob("*.mcap") if p.is_file())
        if not logs:
            raise InputError("no .mcap logs in this folder", file=str(path))
        return logs, True
    if not path.exists():
        raise InputError("no such file or folder", file=str(path))
    return [path], False


def _files(fmt: str, out: Path, folder: bool, run: str, names: list[str]) -> tuple[dict, Any]:
    if fmt == "mat":
        target = out / f"{run}.mat" if folder else out
        return dict.fromkeys(names, target), None
    base = out / f"run={run}" if folder else out
    files = {n: base / f"{n}{SUFFIX[fmt]}" for n in names}
    return files, (base / "meta.json" if fmt == "csv" else None)


def _check_outputs(job: ExportJob) -> None:
    out = job.out
    if job.fmt == "mat" and not job.folder:
        check_output(out, "-o", force=job.force, suffix=".mat")
    elif out.exists() and not out.is_dir():
        raise InputError("is a file; the export writes a folder here", file=str(out), field="-o")
    seen: set[Path] = set()
    for j in job.logs:
        for p in [*j.files.values(), *([j.meta_file] if j.meta_file else [])]:
            if p not in seen:
                seen.add(p)
                check_output(p, "-o", force=job.force)
        if job.fmt == "mat":
            # lazy: the .mat writer, only for --format mat
            from armctl.export.mat_out import check_size

            for plan in j.plans:
                check_size(plan.name, plan.row_bytes * plan.count, str(j.log.path))


def plan_export(
    inputs: list[Path],
    out: Path,
    fmt: str,
    *,
    force: bool = False,
    topics: list[str] | None = None,
    folder: bool | None = None,
    hashes: Hashes | None = None,
) -> ExportJob:
    """Open the logs, plan their tables, check every output (see the module doc); ``hashes``:
    the sources' sha256, already being computed."""
    fmt = fmt.lower()
    if fmt not in FORMATS:
        raise InputError(f"unknown format {fmt!r} (one of {', '.join(FORMATS)})", field="--format")
    if fmt == "parquet":
        from armctl.export.parquet_out import require  # lazy: pyarrow, only when needed

        require()
    folder = len(inputs) != 1 if folder is None else folder
    job = ExportJob(fmt, out, force, [], folder, hashes=hashes)
    used: set[str] = set()
    for path in inputs:
        try:
            log = open_log(path)
        except InputError as e:
            if not folder:
                raise
            job.skipped.append(str(e))
            continue
        names = log.topics()
        want = topics if not folder or topics is None else [t for t in topics if t in names]
        plans = tb.plan_tables(log, want)
        run = run_name(path.stem)
        k = 2
        while run in used:
            run, k = f"{run_name(path.stem)}_{k}", k + 1
        used.add(run)
        files, meta_file = _files(fmt, out, folder, run, [p.name for p in plans])
        job.logs.append(LogJob(log, run, plans, files, meta_file))
    if not job.logs:
        raise InputError("none of the files is a readable log: " + "; ".join(job.skipped))
    if folder and topics is not None:
        have = {p.topic for j in job.logs for p in j.plans}
        missing = [t for t in topics if t not in have]
        if missing:
            raise InputError(f"no log has topic {', '.join(missing)}", field="--topics")
    _check_outputs(job)
    return job


def _table_info(plan: tb.TablePlan, cols: dict | None) -> dict[str, Any]:
    info: dict[str, Any] = {"topic": plan.topic, "schema": plan.schema}
    if cols is not None:
        info["rows"] = len(next(iter(cols.values())))
        info["columns"] = list(cols)
    return info


def _write_table(job: ExportJob, path: Path, cols: dict, kv: dict[str, str]) -> None:
    """One Parquet (``kv``: its key-value metadata) or CSV table, on a writer thread."""
    if job.fmt == "parquet":
        from armctl.export import parquet_out  # lazy: pyarrow, only for --format parquet

        parquet_out.write(path, cols, kv, force=job.force)
    else:
        from armctl.export import csv_out  # lazy: pyarrow, only for --format csv

        csv_out.write(path, cols, force=job.force)


def _key_values(meta: dict[str, Any], table: str) -> dict[str, str]:
    from armctl.export import parquet_out  # lazy: pyarrow, only for --format parquet

    return parquet_out.key_values(meta, table)


def read_order(plans: list[tb.TablePlan]) -> list[tb.TablePlan]:
    """The order the tables are taken in: per-sample (fixed-layout) tables first, the biggest
    first, then the JSON topics, the longest first. The two biggest are then read side by side
    (zstd and numpy's copies release the GIL) from the start, and what is left when the last
    table is read is a small one. The files and the result keep the plan's order."""
    binary = sorted((p for p in plans if p.row_bytes), key=lambda p: -p.row_bytes * p.count)
    return binary + sorted((p for p in plans if not p.row_bytes), key=lambda p: -p.count)


WORKERS = 2  # tables read and written at once, each by a thread of its own (and in memory)


class _Task(threading.Thread):
    """``fn(*args)`` on a thread of its own; :meth:`result` waits for it and raises what it
    raised (a thread, not concurrent.futures: its import, with logging's, is 10 ms of an
    export's start-up)."""

    def __init__(self, fn: Callable[..., Any], *args: Any) -> None:
        super().__init__(name=getattr(fn, "__name__", "task"), daemon=True)
        self.fn, self.args = fn, args
        self.value: Any = None
        self.error: BaseException | None = None
        self.start()

    def run(self) -> None:
        try:
            self.value = self.fn(*self.args)
        except BaseException as e:  # noqa: BLE001 - raised again by result()
            self.error = e
        finally:
            self.args = ()

    def result(self) -> Any:
        self.join()
        if self.error is not None:
            raise self.error
        return self.value


def _export_log(job: ExportJob, j: LogJob, window: tb.Window, tick: Progress) -> dict[str, Any]:
    """One log's tables, taken in :func:`read_order` by :data:`WORKERS` threads: each reads a
    table, then writes it (Parquet, CSV; a .mat file holds every table and is written here
    once they are all read) and takes the next. The first error (or Ctrl-C) stops the taking
    and any write not yet begun; the tables being written meanwhile end as whole files, and
    every path out waits for them: no file is left half-written by a thread cut off at exit.
    The source's sha256 (every file's metadata has it) is hashed on a thread of its own from
    the command's start."""
    t0 = tb.run_start_ns(j.log)
    planned = {p.name: _table_info(p, None) for p in j.plans}
    infos = dict(planned)
    mat_tables: dict[str, dict] = {}
    rows: dict[str, int] = {}
    todo = read_order(j.plans)
    taking = threading.Lock()
    done: queue.SimpleQueue[BaseException | None] = queue.SimpleQueue()
    stop = threading.Event()
    sha = _Task(job.hashes.get if job.hashes else sha256_file, Path(j.log.path))
    base: dict[str, Any] = {}  # the metadata every file shares (built once, by the first)

    def shared_meta() -> dict[str, Any]:
        digest = sha.result()
        with taking:
            if not base:
                base.update(export_meta(j.log, planned, t0, digest))
            return base

    def one(p: tb.TablePlan) -> None:
        cols = tb.read_tables(j.log, [p], window)[p.name]
        if stop.is_set():  # an error elsewhere, or Ctrl-C: no file begun after it
            return
        rows[p.name] = len(cols["log_time_ns"])
        infos[p.name] = info = _table_info(p, cols)
        if job.fmt == "mat":
            mat_tables[p.name] = cols
            return
        # each file says what it holds: every table planned, its own rows and columns (the
        # same whichever thread wrote which table first)
        meta = {**shared_meta(), "tables": {**planned, p.name: info}}
        kv = _key_values(meta, p.name) if job.fmt == "parquet" else {}
        _write_table(job, j.files[p.name], cols, kv)

    def worker() -> None:
        while not stop.is_set():
            with taking:
                if not todo:
                    return
                p = todo.pop(0)
            try:
                one(p)
            except BaseException as e:  # noqa: BLE001 - raised again by the command
                stop.set()
                done.put(e)
                return
            done.put(None)

    n = len(todo)
    workers = [_Task(worker) for _ in range(min(WORKERS, n))]
    try:
        for _ in range(n):
            error = done.get()
            if error is not None:
                raise error
            tick(1, 0)
    finally:
        stop.set()
        for w in [sha, *workers]:
            w.join()
    meta = {**(base or export_meta(j.log, planned, t0, sha.result())), "tables": infos}
    meta["warnings"] = list(j.log.warnings)
    if job.fmt == "mat":
        from armctl.export import mat_out  # lazy: scipy, only for --format mat

        target = job.out / f"{j.run}.mat" if job.folder else job.out  # also a log of no topic
        in_order = {p.name: mat_tables[p.name] for p in j.plans}
        mat_out.write(target, in_order, meta, force=job.force)
    elif job.fmt == "csv" and j.meta_file is not None:
        from armctl.export import csv_out  # lazy: pyarrow, only for --format csv

        csv_out.write_meta(j.meta_file, meta, force=job.force)
    files = sorted({str(f) for f in j.files.values()})
    if j.meta_file is not None:
        files.append(str(j.meta_file))
    samples = sum(rows[p.name] for p in j.plans if p.topic == "/pressure/measured")
    return {
        "source": str(j.log.path),
        "run": j.run,
        "truncated": bool(j.log.truncated),
        "source_sha256": meta["source_sha256"],
        "samples": samples,
        "tables": [
            {"name": p.name, "topic": p.topic, "rows": rows[p.name], "file": str(j.files[p.name])}
            for p in j.plans
        ],
        "files": files,
        "warnings": list(j.log.warnings),
    }


def run_export(
    job: ExportJob, window: tb.Window = tb.Window(), progress: Progress | None = None
) -> dict[str, Any]:
    """Read and write everything ``job`` planned; the ``--json`` result."""
    started = time.perf_counter()
    done = 0

    def tick(n: int, _total: int) -> None:
        nonlocal done
        done += n
        if progress is not None:
            progress(done, job.n_tables)

    runs = [_export_log(job, j, window, tick) for j in job.logs]
    return {
        "ok": True,
        "format": job.fmt,
        "out": str(job.out),
        "layout": "hive" if job.folder and job.fmt != "mat" else "flat",
        "runs": runs,
        "samples": sum(r["samples"] for r in runs),
        "rows": sum(t["rows"] for r in runs for t in r["tables"]),
        "skipped": job.skipped,
        "elapsed_s": round(time.perf_counter() - started, 3),
    }
