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

Tables are read per-sample ones first, the biggest first (:func:`read_order`); Parquet and
CSV tables are written as soon as each is read, on writer threads while the next ones are
read (:data:`WRITERS` big tables waiting at most, and :data:`SMALL_WRITERS` small ones
beside them, besides the one being read); a .mat file holds every table of its log and is
written once. The source's sha256 is hashed on a thread of its own
(:class:`armctl.export.meta.Hashes` from the command's start).
"""

from __future__ import annotations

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
    """The order the tables are read in: per-sample (fixed-layout) tables first, the biggest
    first, then the JSON topics, the longest first. A big table's write (GIL-free: pyarrow,
    zstd) then runs beside the reading of the rest, and the write left when the last table
    is read is a small one. The files and the result keep the plan's order."""
    binary = sorted((p for p in plans if p.row_bytes), key=lambda p: -p.row_bytes * p.count)
    return binary + sorted((p for p in plans if not p.row_bytes), key=lambda p: -p.count)


WRITERS = 2  # writes of big tables pending at once (each one in memory)
SMALL_TABLE_BYTES = 8 << 20  # a table under this is handed over beside them, up to
SMALL_WRITERS = 2  # this many more writes (the step and capture tables: main never waits)


class _Task(threading.Thread):
    """``fn(*args)`` on a thread of its own; :meth:`result` waits for it and raises what it
    raised (a thread, not concurrent.futures: its import, with logging's, is 10 ms of an
    export's start-up)."""

    def __init__(
        self,
        fn: Callable[..., Any],
        *args: Any,
        ended: threading.Condition | None = None,
        start: bool = True,
    ) -> None:
        super().__init__(name=getattr(fn, "__name__", "task"), daemon=True)
        self.fn, self.args, self.ended = fn, args, ended
        self.value: Any = None
        self.error: BaseException | None = None
        self.finished = False  # set (then ``ended`` notified) when fn has returned or raised
        if start:
            self.start()

    def run(self) -> None:
        try:
            self.value = self.fn(*self.args)
        except BaseException as e:  # noqa: BLE001 - raised again by result()
            self.error = e
        finally:
            self.args = ()  # the table goes as soon as it is written
            if self.ended is None:
                self.finished = True
            else:
                with self.ended:
                    self.finished = True
                    self.ended.notify_all()

    def result(self) -> Any:
        self.join()
        if self.error is not None:
            raise self.error
        return self.value


def _export_log(job: ExportJob, j: LogJob, window: tb.Window, tick: Progress) -> dict[str, Any]:
    t0 = tb.run_start_ns(j.log)
    infos = {p.name: _table_info(p, None) for p in j.plans}
    mat_tables: dict[str, dict] = {}
    rows: dict[str, int] = {}
    meta: dict[str, Any] = {}
    writing: list[_Task] = []  # in the order handed over (the biggest table first)
    ended = threading.Condition()

    def written(at_most: int) -> None:
        """Every finished write taken (its error raised here, before any more work is handed
        out); then wait until at most ``at_most`` writes are pending."""
        while True:
            for w in [w for w in writing if w.finished]:
                writing.remove(w)
                w.result()
                tick(1, 0)
            if len(writing) <= at_most:
                return
            with ended:
                ended.wait_for(lambda: any(w.finished for w in writing))

    # the source's sha256 (needed by the first file's metadata) on a thread of its own, the
    # writes on threads of their own: each table is handed to a writer as soon as it is read,
    # while the next ones are read here (hashing, zstd and the Parquet/CSV writers release
    # the GIL; the reads hold it most of the time, so one reader: two readers side by side
    # took as long, and the biggest table's write began later). At most WRITERS big tables
    # wait to be written, SMALL_WRITERS small ones beside them. Every path out waits for the
    # writes (no file is left half-written by a thread cut off at exit).
    sha = _Task(job.hashes.get if job.hashes else sha256_file, Path(j.log.path))
    try:
        for p in read_order(j.plans):
            cols = tb.read_tables(j.log, [p], window)[p.name]
            rows[p.name] = len(cols["log_time_ns"])
            infos[p.name] = _table_info(p, cols)
            if not meta:
                meta = export_meta(j.log, infos, t0, sha.result())
            if job.fmt == "mat":
                mat_tables[p.name] = cols
                tick(1, 0)
                continue
            small = sum(c.nbytes for c in cols.values()) < SMALL_TABLE_BYTES
            written(WRITERS + (SMALL_WRITERS if small else 0) - 1)
            kv = _key_values(meta, p.name) if job.fmt == "parquet" else {}
            # listed before it starts: a Ctrl-C between the two cannot leave a write unwaited
            w = _Task(_write_table, job, j.files[p.name], cols, kv, ended=ended, start=False)
            writing.append(w)
            w.start()
            del cols
        written(0)
    finally:
        for w in [sha, *writing]:
            if w.ident is not None:  # started
                w.join()
    if not meta:  # a log of no topic
        meta = export_meta(j.log, infos, t0, sha.result())
    meta["tables"] = infos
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
