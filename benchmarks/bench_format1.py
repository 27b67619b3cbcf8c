"""Reading an old (format 1, all JSON) log's per-sample topics as columns (issue 20).

Format-1 logs are read through the one general path: orjson decodes each topic's messages
(``Log.read_json``), then each field becomes one numpy column (armctl.log.json_columns). This
times, best of ``--repeat``, by CPU time in this process, per topic:

    log.read_json([topic])      the orjson decode alone
    log.table(topic)            decode + columns (what every command gets)

and prints rows/s and the share of the decode; then ``load_run`` (what analyze and calibrate
read) and, unless --no-analyze, the whole ``armctl analyze`` command (a subprocess, wall
time). The log is the one benchmarks/bench_speed.py writes as format 1 (its ``run_log``), or
``--log`` an existing format-1 log.

    .venv/bin/python benchmarks/bench_format1.py [--minutes 60] [--repeat 2] [--log F]
    .venv/bin/python benchmarks/bench_format1.py --quick
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

PER_SAMPLE = (
    "armctl.PressureCommand",
    "armctl.PressureMeasured",
    "armctl.ArmState",
    "foxglove.PoseInFrame",
    "armctl.Markers",
)


def _cpu(fn, repeat: int) -> float:  # noqa: ANN001 - a thunk
    best = float("inf")
    for _ in range(repeat):
        t = time.process_time()
        fn()
        best = min(best, time.process_time() - t)
    return best


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=60.0, help="log length [60]")
    ap.add_argument("--repeat", type=int, default=2, help="runs per figure, best kept [2]")
    ap.add_argument("--log", type=Path, default=None, help="time this format-1 log instead")
    ap.add_argument("--no-analyze", action="store_true", help="skip the armctl analyze run")
    ap.add_argument("--quick", action="store_true", help="a few seconds: a short log, one run")
    args = ap.parse_args()
    if args.quick:
        args.repeat = 1

    from armctl.analysis.logdata import load_run
    from armctl.log.reader import open_log

    with tempfile.TemporaryDirectory() as d:
        log = args.log
        if log is None:
            from bench_speed import run_log

            log = Path(d) / "format1.mcap"
            t = time.perf_counter()
            n = run_log(log, 0.5 if args.quick else args.minutes, fmt=1, short=args.quick)
            print(f"format-1 log: {n} samples, {log.stat().st_size / 1e6:.1f} MB, "
                  f"written in {time.perf_counter() - t:.0f} s")  # fmt: skip
        lg = open_log(log)
        if lg.format != 1:
            print(f"{log} is a format {lg.format} log, not format 1", file=sys.stderr)
            return 2
        total = 0.0
        print(f"{'topic':28s} {'rows':>9s} {'decode s':>9s} {'table s':>9s} "
              f"{'rows/s':>12s} {'decode share':>12s}")  # fmt: skip
        for topic, info in sorted(lg.topics().items()):
            if info.schema_name not in PER_SAMPLE:
                continue
            rows = len(open_log(log).table(topic))
            dec = _cpu(lambda topic=topic: open_log(log).read_json([topic]), args.repeat)
            tab = _cpu(lambda topic=topic: open_log(log).table(topic), args.repeat)
            total += tab
            print(f"{topic:28s} {rows:9d} {dec:9.3f} {tab:9.3f} "
                  f"{rows / max(tab, 1e-9):12,.0f} {dec / max(tab, 1e-9):12.0%}")  # fmt: skip
        print(f"every per-sample table: {total:.2f} s CPU")
        samples = int(lg.topics()["/pressure/measured"].count)
        cpu = _cpu(lambda: load_run(log), args.repeat)
        print(f"load_run: {cpu:.2f} s CPU, {samples / max(cpu, 1e-9):,.0f} samples/s")
        if not args.no_analyze:
            cmd = [sys.executable, "-m", "armctl", "analyze", str(log), "--json"]
            best = float("inf")
            for _ in range(args.repeat):
                t = time.perf_counter()
                r = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
                best = min(best, time.perf_counter() - t)
                if r.returncode != 0:
                    print(f"analyze exited {r.returncode}: {r.stderr.strip()[-300:]}")
                    return 1
            print(f"armctl analyze (whole command, wall): {best:.2f} s, "
                  f"{samples / best:,.0f} samples/s")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
