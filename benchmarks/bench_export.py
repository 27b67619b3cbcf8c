"""Export and catalogue speed (issue 21), whole commands as subprocesses (start-up included).

The log: bench_speed.py's one-hour 100 Hz run (about 360 000 samples; every topic a run
writes: pressures, steps, captures, predictions, backbone, /tf, markers). Timed, best and
median of ``--repeat`` runs (the target is judged on both):

    armctl export LOG -o OUT --topics /pressure/command,/pressure/measured,/protocol/step,
        /protocol/capture (the per-sample tables and the steps)         samples/s
    armctl export LOG -o OUT --format parquet|mat|csv --force --json    samples/s, rows/s
    the per-sample Parquet export / the same command on the captures alone (its fixed cost:
        start-up, imports, the log's summary and sha256), alternated        ratio
    armctl export --help                                                s
    armctl runs DIR --json on 200 logs: cold (no index), warm (fresh index)   s

samples/s is the run's samples (``/pressure/measured`` messages) over the whole command's
wall time, and over its CPU time (every thread; on a shared machine the steadier figure).
The commands run with their bytecode cached, as an installed package has it (an environment
that sets ``PYTHONDONTWRITEBYTECODE`` makes every command compile armctl's modules first,
about 0.06 s more: ``--no-pyc`` keeps it); a small export in each format, not timed, first.

Targets: Parquet >= 1 M samples/s, .mat and CSV >= 300 k samples/s (read on the per-sample
tables and the steps; every topic adds the JSON 3D topics, backbone and /tf, whose decoding
takes most of that line's time); runs <= 2 s cold, <= 0.3 s warm. The 200 logs of the
catalogue are copies of one short run log (a catalogue reads only summaries, so their length
does not matter; each copy is its own file).

    .venv/bin/python benchmarks/bench_export.py [--minutes 60] [--repeat 5]
    .venv/bin/python benchmarks/bench_export.py --quick     # the demo run's log, 20 logs
    .venv/bin/python benchmarks/bench_export.py --log LOG --before 92fc37c --pairs 20

``--as-run``: the log re-chunked first as a run's close leaves it (``armctl.log.compact``: a
run's chunks are cut every second, so its writer re-chunks the finished log; the quiet topics,
steps and captures among them, then sit in one chunk or two instead of bench_speed.py's one
per megabyte of the busiest topic); with ``--log``, a copy of it.

``--before REV|DIR`` (a git revision, extracted as ``bench_speed.py`` does, or a folder holding
a tree) then times the per-sample exports of each format in ``--pairs`` alternating pairs,
that tree's command then this tree's, and prints the best and median of both and their
ratio: on a shared VM whose speed changes from minute to minute (up to 2x here) a best of
consecutive runs measures the minute; alternating pairs compare the code.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
sys.path.insert(0, str(ROOT))

from bench_speed import _tree, run_log  # noqa: E402 - the log maker, shared

PER_SAMPLE = "/pressure/command,/pressure/measured,/protocol/step,/protocol/capture"


def _cpu_children() -> float:
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


ENV = dict(os.environ)  # the commands' environment (see --no-pyc)


def _armctl(*args: str, tree: Path = ROOT) -> tuple[float, float, dict]:
    """(wall s, CPU s of the process and its threads, the --json result) of one command, run
    with ``tree``'s armctl (this one by default)."""
    c, t = _cpu_children(), time.perf_counter()
    p = subprocess.run(
        [sys.executable, "-m", "armctl", *args, "--json"],
        capture_output=True, text=True, env={**ENV, "PYTHONPATH": str(tree)}, cwd=tree,
    )  # fmt: skip
    dt, cpu = time.perf_counter() - t, _cpu_children() - c
    if p.returncode != 0:
        raise SystemExit(f"armctl {' '.join(args)} failed ({p.returncode}): {p.stderr.strip()}")
    return dt, cpu, json.loads(p.stdout)


def _samples(log: Path) -> int:
    topics = _armctl("info", str(log))[2]["topics"]
    return next(t["count"] for t in topics if t["topic"] == "/pressure/measured")


def _best(repeat: int, *args: str) -> tuple[float, float, dict, float]:
    """The fastest wall time of ``repeat`` runs, the least CPU time (its own run), the
    fastest run's result and the median wall time."""
    runs = [_armctl(*args) for _ in range(repeat)]
    best = min(runs, key=lambda r: r[0])
    return best[0], min(r[1] for r in runs), best[2], statistics.median(r[0] for r in runs)


def _alternate(before: Path, log: Path, tmp: Path, pairs: int) -> None:
    """The per-sample exports of each format, ``pairs`` times: ``before``'s command, then
    this tree's; best and median wall and CPU of both, and after / before."""
    for fmt in ("parquet", "mat", "csv"):
        out = tmp / ("alt.mat" if fmt == "mat" else f"alt-{fmt}")
        line = ("export", str(log), "-o", str(out), "--format", fmt, "--force",
                "--topics", PER_SAMPLE)  # fmt: skip
        got: dict[str, list[tuple[float, float]]] = {"before": [], "now": []}
        samples = 0
        for _ in range(pairs):
            for name, tree in (("before", before), ("now", ROOT)):
                dt, cpu, res = _armctl(*line, tree=tree)
                got[name].append((dt, cpu))
                samples = res["samples"]
        stats = {}
        for name, runs in got.items():
            walls, cpus = sorted(r[0] for r in runs), sorted(r[1] for r in runs)
            stats[name] = (walls[0], walls[len(walls) // 2], cpus[0], cpus[len(cpus) // 2])
        b, n = stats["before"], stats["now"]
        print(
            f"alternating {fmt:<7} {pairs} pairs: before best {b[0]:.3f} s, median {b[1]:.3f} s "
            f"(CPU {b[2]:.2f} / {b[3]:.2f} s); now best {n[0]:.3f} s, median {n[1]:.3f} s "
            f"(CPU {n[2]:.2f} / {n[3]:.2f} s); now / before: best {n[0] / b[0]:.2f}, median "
            f"{n[1] / b[1]:.2f}; {samples / n[0] / 1e3:.0f} k samples/s by now's best"
        )


def _startup_ratio(log: Path, out: Path, repeat: int, samples: int) -> None:
    """The per-sample Parquet export against the same command on the log's smallest table
    (``/protocol/capture``: the start-up, the imports, the log's summary and its sha256, next
    to nothing read), alternated ``repeat`` times: a ratio measured in one run, which the VM's
    speed of the minute moves far less than either time."""
    small, full = [], []
    for _ in range(repeat):
        small.append(_armctl("export", str(log), "-o", str(out), "--force", "--topics",
                             "/protocol/capture")[0])  # fmt: skip
        full.append(_armctl("export", str(log), "-o", str(out), "--force", "--topics",
                            PER_SAMPLE)[0])  # fmt: skip
    s, e = statistics.median(small), statistics.median(full)
    need = samples / 1e6
    print(
        f"fixed cost: the captures alone (--topics /protocol/capture) median {s:.3f} s of "
        f"{repeat}; the per-sample Parquet export alternated with it median {e:.3f} s = "
        f"{e / s:.2f}x; 1 M samples/s here needs {need:.3f} s, a fixed cost of "
        f"{need / (e / s):.3f} s at this ratio"
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=60.0, help="log length [60]")
    ap.add_argument("--repeat", type=int, default=5, help="runs per command: best and median [5]")
    ap.add_argument("--logs", type=int, default=200, help="logs in the catalogue folder [200]")
    ap.add_argument("--log", type=Path, default=None, help="use this log (an earlier run's)")
    ap.add_argument("--quick", action="store_true", help="the demo's log, 20 logs, one run each")
    ap.add_argument("--as-run", action="store_true", help="re-chunk the log as a run's close does")
    ap.add_argument("--before", default=None, help="a git revision or a tree: alternate with it")
    ap.add_argument("--pairs", type=int, default=10, help="alternating pairs with --before [10]")
    ap.add_argument(
        "--no-pyc",
        action="store_true",
        help="keep PYTHONDONTWRITEBYTECODE if set: every command compiles armctl's modules",
    )
    args = ap.parse_args()
    if not args.no_pyc:  # bytecode cached, as an installed package has it
        ENV.pop("PYTHONDONTWRITEBYTECODE", None)
    if args.quick:
        args.repeat, args.logs = 1, 20
    with tempfile.TemporaryDirectory() as tmpname:
        tmp = Path(tmpname)
        log = tmp / "hour.mcap"
        t = time.perf_counter()
        if args.log is not None:
            log = args.log
            n = _samples(log)
        elif args.quick:  # the demo protocol on the fake rig (one repetition of the big log is
            # 10 minutes long): the same commands, a few seconds
            subprocess.run(
                [sys.executable, "-m", "armctl", "run", str(ROOT / "protocols" / "demo.yaml"),
                 "--time-scale", "0.1", "--out", str(log), "--json", "-q"],
                check=True, capture_output=True,
            )  # fmt: skip
            n = _samples(log)
        else:
            n = run_log(log, args.minutes)
        if args.as_run:
            from armctl.log.compact import compact

            if log.parent != tmp:  # --log: a copy, the file itself stays as it is
                shutil.copyfile(log, tmp / "as-run.mcap")
                log = tmp / "as-run.mcap"
            compact(log, 1 << 20, always=True)  # the writer's chunk size
        size = log.stat().st_size
        with open(log, "rb") as f:  # the layout, as mcap's own reader sees it
            from mcap.reader import make_reader

            chunks = len(make_reader(f).get_summary().chunk_indexes)
        print(
            f"log: {n} samples, {size / 1e6:.0f} MB, {chunks} chunks"
            f"{' (re-chunked as a run leaves it)' if args.as_run else ''}, "
            f"written in {time.perf_counter() - t:.0f} s"
        )
        print(f"machine: load average {os.getloadavg()[0]:.2f} (2 cores shared)")
        pyc = "PYTHONDONTWRITEBYTECODE" not in ENV
        print(
            "bytecode: "
            + ("cached, as an installed package has it" if pyc else "compiled by every command")
        )
        # a small export in each format first (not timed): bytecode written, log in the cache
        for fmt in ("parquet", "mat", "csv"):
            warm = tmp / ("warm.mat" if fmt == "mat" else f"warm-{fmt}")
            _armctl("export", str(log), "-o", str(warm), "--format", fmt, "--topics",
                    "/protocol/capture", "--force")  # fmt: skip
        print(
            "whole commands; samples/s = the run's samples / the command's wall time "
            "(and / its CPU time, every thread); the target reads the wall figure"
        )
        if args.before is not None:
            _alternate(_tree(args.before, tmp), log, tmp, args.pairs)
        for fmt in ("parquet", "mat", "csv"):
            out = tmp / ("x.mat" if fmt == "mat" else f"out-{fmt}")
            cases = (("per-sample + steps", ("--topics", PER_SAMPLE)), ("every topic", ()))
            for label, extra in cases:
                dt, cpu, res, med = _best(
                    args.repeat, "export", str(log), "-o", str(out), "--format", fmt,
                    "--force", *extra,
                )  # fmt: skip
                target = 1e6 if fmt == "parquet" else 3e5
                rate, rate_med = res["samples"] / dt, res["samples"] / med
                print(
                    f"export {fmt:<7} {label:<19} {dt:6.2f} s wall {cpu:6.2f} s CPU  "
                    f"{rate / 1e3:6.0f} k samples/s ({res['samples'] / cpu / 1e3:6.0f} k by CPU), "
                    f"{res['rows'] / dt / 1e3:6.0f} k rows/s ({res['rows']} rows); target "
                    f"{target / 1e3:.0f} k: {'met' if rate >= target else 'NOT met'}; median of "
                    f"{args.repeat} {med:.2f} s, {rate_med / 1e3:.0f} k: "
                    f"{'met' if rate_med >= target else 'NOT met'}"
                )
        _startup_ratio(log, tmp / "ratio-parquet", max(3, args.repeat), n)
        helps = []
        for _ in range(max(2, args.repeat)):
            c, t = _cpu_children(), time.perf_counter()
            subprocess.run([sys.executable, "-m", "armctl", "export", "--help"],
                           capture_output=True, check=True, env=ENV)  # fmt: skip
            helps.append((time.perf_counter() - t, _cpu_children() - c))
        print(f"armctl export --help: {min(helps)[0]:.2f} s wall, {min(helps)[1]:.2f} s CPU")
        folder = tmp / "lab"
        folder.mkdir()
        small = log
        if not args.quick:
            small = tmp / "small.mcap"
            run_log(small, 0.05)
        for i in range(args.logs):
            shutil.copyfile(small, folder / f"run-{i:03d}.mcap")
        cold, cold_cpu, res = _armctl("runs", str(folder))
        warm, warm_cpu, res2, _ = _best(max(2, args.repeat), "runs", str(folder))
        assert res["count"] == res2["count"] == args.logs, (res["count"], res2["count"])
        print(
            f"runs on {args.logs} logs: cold {cold:.2f} s ({cold_cpu:.2f} s CPU; target 2 s: "
            f"{'met' if cold <= 2 else 'NOT met'}), warm {warm:.2f} s ({warm_cpu:.2f} s CPU; "
            f"target 0.3 s: {'met' if warm <= 0.3 else 'NOT met'}); logs read "
            f"{res['logs_read']} then {res2['logs_read']}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
