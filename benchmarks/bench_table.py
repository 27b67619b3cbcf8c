"""Reading the per-sample pressure topics as columns: log format 2 (binary CDR records,
``Log.table``) against format 1 (JSON) of the same samples, in one run (issue 20).

Writes ``--minutes`` of a 100 Hz six-chamber run's two pressure topics both ways (the same
values), then times, best of ``--repeat``, in this process:

    open_log(f2).table("/pressure/measured")        the columnar read, no parser
    open_log(f1).table("/pressure/measured")        format 1 through orjson (same columns)
    load_run(f2) pressures                          both topics as analysis gets them

and prints samples/s, the ratios and both files' sizes.

    .venv/bin/python benchmarks/bench_table.py [--minutes 60] [--repeat 3]
    .venv/bin/python benchmarks/bench_table.py --quick
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def write_logs(d: Path, n: int) -> tuple[Path, Path]:
    from armctl.log import cdr, topics
    from armctl.log.writer import LogWriter

    rng = np.random.default_rng(0)
    kpa = np.round(rng.uniform(0, 80, (n, 6)), 9)
    meas = kpa + rng.normal(0, 0.2, kpa.shape)
    t = 10**12 + np.arange(n, dtype=np.int64) * 10_000_000
    f2, f1 = d / "format2.mcap", d / "format1.mcap"
    w2, w1 = LogWriter(f2), LogWriter(f1)
    lc, lm = topics.pressure_command(6), topics.pressure_measured(6)
    w2.register_layout("/pressure/command", lc)
    w2.register_layout("/pressure/measured", lm)
    w1.register("/pressure/command", "armctl.PressureCommand")
    w1.register("/pressure/measured", "armctl.PressureMeasured")
    zeros = [0] * 6
    for i in range(n):
        ti = int(t[i])
        w2.write_encoded("/pressure/command", lc.packer.pack(cdr.HEADER, i, ti, 0, *kpa[i]), ti)
        m = lm.packer.pack(cdr.HEADER, i, ti, 0, *meas[i], *zeros, 0, 1)
        w2.write_encoded("/pressure/measured", m, ti)
        w1.write("/pressure/command", {"sample": i, "t_mono_ns": ti, "step_index": 0,
                                       "kpa": kpa[i]}, ti)  # fmt: skip
        w1.write("/pressure/measured", {"sample": i, "t_mono_ns": ti, "kpa": meas[i],
                                        "lateness_ns": 0, "faults": [], "retries": 0,
                                        "confirmed": True}, ti)  # fmt: skip
    for w in (w1, w2):
        w.metadata("run", {"rate_hz": "100.0", "n_channels": "6"})
        w.close({"exit_code": "0", "reason": "done"})
    return f1, f2


CPU_S = [0.0]  # the last best()'s least CPU seconds (a loaded machine stretches the wall)


def best(fn, repeat: int) -> float:  # noqa: ANN001
    """The least wall-clock seconds of ``repeat`` calls (the least CPU seconds in CPU_S)."""
    out, cpu = [], []
    for _ in range(repeat):
        t, c = time.perf_counter(), time.process_time()
        fn()
        out.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
    CPU_S[0] = min(cpu)
    return min(out)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=60.0)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="a 30 s log, one run each")
    args = ap.parse_args()
    if args.quick:
        args.minutes, args.repeat = 0.5, 1
    from armctl.analysis.logdata import load_run
    from armctl.log.reader import open_log

    n = int(args.minutes * 60 * 100)
    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        f1, f2 = write_logs(Path(tmp), n)
        s1, s2 = f1.stat().st_size, f2.stat().st_size
        took = time.perf_counter() - t
        print(f"logs: {n} samples written in {took:.1f} s; format 2 {s2 / 1e6:.1f} MB, "
              f"format 1 {s1 / 1e6:.1f} MB ({s2 / s1:.2f}x)")  # fmt: skip
        a = open_log(f2).table("/pressure/measured")
        b = open_log(f1).table("/pressure/measured")
        assert len(a) == len(b) == n and np.array_equal(a["sample"], b["sample"])
        np.testing.assert_allclose(a["kpa"], b["kpa"], rtol=1e-15)
        t2 = best(lambda: open_log(f2).table("/pressure/measured"), args.repeat)
        c2 = CPU_S[0]
        t1 = best(lambda: open_log(f1).table("/pressure/measured"), args.repeat)
        tl = best(lambda: load_run(f2, want_state=False, want_markers=False), args.repeat)
        print(f"format 2 table()            {n / t2:>12,.0f} samples/s ({t2:.3f} s; by CPU time "
              f"{n / c2:,.0f})")  # fmt: skip
        print(f"format 1 table() (orjson)   {n / t1:>12,.0f} samples/s ({t1:.3f} s)  "
              f"format 2 is {t1 / t2:.1f}x faster")  # fmt: skip
        print(f"format 2 load_run pressures {2 * n / tl:>12,.0f} samples/s (both topics, "
              f"{tl:.3f} s: table() of each, sorted by sample)")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
