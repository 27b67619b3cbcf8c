"""Runner timing: deadline lateness and missed samples, measured in one run each.

    .venv/bin/python benchmarks/bench_runner.py                # 60 s at 100 Hz and at 1 kHz (fake)
    .venv/bin/python benchmarks/bench_runner.py --seconds 10   # shorter
    .venv/bin/python benchmarks/bench_runner.py --json         # one JSON object
    .venv/bin/python benchmarks/bench_runner.py --quick        # a smoke run: 1 s per case

Each case runs the real run loop (run_schedule) with the real monotonic clock, logging to an
MCAP file with predictions on (the default prediction cap applies), on the fake rig; and, if
the serial board emulator is available, at 100 Hz on the ``itv0030`` backend over a pty.
Targets (issue 3): none missed at 100 Hz, <= 0.1 % missed at 1 kHz, p99 lateness <= 0.5 ms.
At 500 Hz and above a run takes SCHED_FIFO by itself when permitted: those rates also run a
``-normal`` case at normal priority (as where it is not permitted); each case prints the
scheduling the run reports.
Figures depend on the machine's load: the load average is printed with them.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

TARGET_P99_NS = 500_000
TARGET_MISSED = {100.0: 0.0, 1000.0: 0.001}


def make_schedule(rate_hz: float, seconds: float):
    """Ramps between pressure patterns (0..60 kPa), one every 0.5 s, for ``seconds``."""
    from armctl.protocol.schedule import Schedule, Segment

    rng = np.random.default_rng(0)
    n_seg = max(1, int(round(seconds / 0.5)))
    per = max(1, int(round(rate_hz * seconds / n_seg)))
    segs = []
    prev = np.zeros(6)
    for i in range(n_seg):
        end = np.round(rng.uniform(0, 60, 6), 1) if i < n_seg - 1 else np.zeros(6)
        segs.append(
            Segment(i, "ramp", f"ramp {i + 1}/{n_seg}", prev, end, per, capture=(i % 4 == 3))
        )
        prev = end
    return Schedule("bench", float(rate_hz), 6, tuple(segs), np.full(6, 100.0))


def run_case(
    name: str, rate_hz: float, seconds: float, backend, out_dir: Path, realtime: bool = False,
    auto_realtime: bool = True,
) -> dict:
    from armctl.log.writer import LogWriter
    from armctl.model import load_arm
    from armctl.runner.engine import run_schedule

    sch = make_schedule(rate_hz, seconds)
    path = out_dir / f"{name}.mcap"
    load0 = os.getloadavg()[0]
    t = time.perf_counter()
    auto = {} if auto_realtime else {"auto_realtime_hz": None}
    res = run_schedule(
        sch, backend, arm=load_arm(None), log=LogWriter(path), run_dir=out_dir, realtime=realtime,
        **auto,
    )
    wall = time.perf_counter() - t
    total = res.samples + res.missed
    missed_frac = res.missed / total if total else 0.0
    target_missed = TARGET_MISSED.get(rate_hz, 0.001)
    out = {
        "case": name,
        "rate_hz": rate_hz,
        "seconds": seconds,
        "exit_code": res.exit_code,
        "reason": res.reason,
        "samples": res.samples,
        "missed": res.missed,
        "missed_fraction": missed_frac,
        "lateness_p50_ms": (res.lateness_p50_ns or 0) / 1e6,
        "lateness_p99_ms": (res.lateness_p99_ns or 0) / 1e6,
        "lateness_max_ms": (res.lateness_max_ns or 0) / 1e6,
        "predictions_dropped": res.predictions_dropped,
        "realtime": realtime,
        "scheduling": res.extra.get("scheduling", {}).get("policy", "?"),
        "notes": res.extra.get("notes", []),
        "wall_s": round(wall, 3),
        "log_bytes": path.stat().st_size,
        "loadavg_1min_before": round(load0, 2),
        "loadavg_1min_after": round(os.getloadavg()[0], 2),
        "target_p99_ms": TARGET_P99_NS / 1e6,
        "target_missed_fraction": target_missed,
        "p99_ratio_to_target": (res.lateness_p99_ns or 0) / TARGET_P99_NS,
        "meets_missed_target": missed_frac <= target_missed,
        "meets_p99_target": (res.lateness_p99_ns or 0) <= TARGET_P99_NS,
    }
    path.unlink(missing_ok=True)
    return out


def start_emulator() -> tuple[subprocess.Popen, str] | None:
    try:
        import armctl.cli.emulate  # noqa: F401
    except ImportError:
        return None
    proc = subprocess.Popen(
        [sys.executable, "-m", "armctl.cli.emulate", "--pty"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    line = proc.stdout.readline().strip()
    if not line:
        proc.kill()
        return None
    return proc, line


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="length of each case (60)")
    ap.add_argument("--rates", default="100,1000", help="fake-backend rates in Hz (100,1000)")
    ap.add_argument("--no-serial", action="store_true", help="skip the itv0030-over-pty case")
    ap.add_argument("--json", action="store_true", help="one JSON object on stdout")
    ap.add_argument(
        "--realtime",
        action="store_true",
        help="also run the fake cases with the loop thread at SCHED_FIFO (needs root/CAP_SYS_NICE)",
    )
    ap.add_argument("--quick", action="store_true", help="a few seconds: 1 s per case")
    args = ap.parse_args()
    if args.quick:
        args.seconds = 1.0

    from armctl.hal.registry import create_backend

    results = []
    with tempfile.TemporaryDirectory(prefix="bench_runner_") as tmp:
        out_dir = Path(tmp)
        for rate in (float(r) for r in args.rates.split(",") if r.strip()):
            name = f"fake-{rate:g}Hz"
            variants = [("", False, True)]
            if rate >= 500:
                variants.append(("-normal", False, False))
            if args.realtime:
                variants.append(("-realtime", True, True))
            for suffix, rt, auto in variants:
                back = create_backend("fake")
                results.append(run_case(name + suffix, rate, args.seconds, back, out_dir,
                                        realtime=rt, auto_realtime=auto))
                if not args.json:
                    _print(results[-1])
        if not args.no_serial:
            emu = start_emulator()
            if emu is None:
                results.append({"case": "itv0030-100Hz-pty", "skipped": "no emulator"})
            else:
                proc, port = emu
                try:
                    back = create_backend("itv0030", port=port)
                    results.append(
                        run_case("itv0030-100Hz-pty", 100.0, args.seconds, back, out_dir)
                    )
                finally:
                    proc.terminate()
                    try:
                        proc.wait(timeout=5)
                    except subprocess.TimeoutExpired:
                        proc.kill()
            if not args.json:
                _print(results[-1])
    summary = {
        "benchmark": "runner",
        "cpu_count": os.cpu_count(),
        "python": sys.version.split()[0],
        "note": "shared machine: figures are noisy; load averages are recorded per case",
        "results": results,
    }
    if args.json:
        print(json.dumps(summary))
    failed = [r["case"] for r in results if r.get("exit_code", 0) != 0]
    if failed:  # a run that did not finish gives no figures to report
        print(f"runs failed: {', '.join(failed)}", file=sys.stderr)
        return 1
    return 0


def _print(r: dict) -> None:
    if "skipped" in r:
        print(f"{r['case']:>20}: skipped ({r['skipped']})")
        return
    print(
        f"{r['case']:>20} ({r.get('scheduling', '?')}): {r['samples']} samples, "
        f"missed {r['missed']} "
        f"({100 * r['missed_fraction']:.3f} %, target <= {100 * r['target_missed_fraction']:.1f} %"
        f" -> {'ok' if r['meets_missed_target'] else 'MISSED'}); lateness p50 "
        f"{r['lateness_p50_ms']:.3f} ms, p99 {r['lateness_p99_ms']:.3f} ms "
        f"({r['p99_ratio_to_target']:.2f} x target 0.5 ms), max {r['lateness_max_ms']:.3f} ms; "
        f"predictions dropped {r['predictions_dropped']}; exit {r['exit_code']} ({r['reason']}); "
        f"load {r['loadavg_1min_before']} -> {r['loadavg_1min_after']}"
        + (f"; notes: {'; '.join(r['notes'])}" if r.get("notes") else ""),
        flush=True,
    )


if __name__ == "__main__":
    sys.exit(main())
