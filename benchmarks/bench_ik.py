"""IK figures: speed of the easy case, false "unreachable" counts, the min-pressure objective.

    python benchmarks/bench_ik.py [--json] [--targets N] [--min-pressure N] [--quick]

For the built-in arm and a calibrated arm (tests/data/calibrated_arm.yaml: `armctl calibrate`
output from protocols/identification.yaml on the fake rig), over N random reachable targets
(the tips of uniform random pressures in the calibrated range, seeded):

* time per solve (wall clock: median, p95, max; and the median of the thread's CPU time,
  which other processes on a shared machine do not inflate; default objective, tolerance
  1e-3 mm), the per-arm start table and workspace cloud built beforehand (their build times
  printed apart);
* how many targets come back "unreachable" (wanted: 0), and how many the first round alone
  (4 nearest table samples, no retry) would have missed: what the retry round rescues;
* for the first M targets, the min-pressure objective: median time and the total pressure
  against the default objective's.

Pinned to one core, BLAS/OpenMP pools at one thread. `--quick`: 200 targets, 5 min-pressure.
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

CALIBRATED = Path(__file__).resolve().parent.parent / "tests" / "data" / "calibrated_arm.yaml"
IDENTIFIED = Path(__file__).resolve().parent.parent / "tests" / "data" / "identified_arm.yaml"


def pin_one_core() -> str:
    try:
        cpu = sorted(os.sched_getaffinity(0))[0]
        os.sched_setaffinity(0, {cpu})
        return f"cpu {cpu}"
    except (AttributeError, OSError):
        return "not pinned"


def bench_arm(arm, n: int, n_min: int, seed: int = 7) -> dict:
    from armctl.model.ik import _cloud, _table

    t0 = time.perf_counter()
    _table(arm)
    t_table = time.perf_counter() - t0
    t0 = time.perf_counter()
    _cloud(arm)
    t_cloud = time.perf_counter() - t0
    lo, hi = arm.pressure_range_kpa()
    p = lo + (hi - lo) * np.random.default_rng(seed).random((n, arm.n_chambers))
    targets = arm.tips_from_pressures(p)
    times, cpu, missed, first_missed = [], [], 0, 0
    for t in targets:
        c0, t0 = time.thread_time(), time.perf_counter()
        r = arm.reach(t)
        times.append(time.perf_counter() - t0)
        cpu.append(time.thread_time() - c0)
        missed += not r.reachable
        first_missed += not arm.reach(t, retry_starts=0).reachable
    ms = np.array(times) * 1e3
    mp_times, saved = [], []
    for t in targets[:n_min]:
        default = arm.reach(t)
        t0 = time.perf_counter()
        least = arm.reach(t, objective="min-pressure")
        mp_times.append(time.perf_counter() - t0)
        if least.reachable:
            saved.append(1.0 - least.total_pressure_kpa / default.total_pressure_kpa)
    return {
        "targets": n,
        "table_build_ms": t_table * 1e3,
        "cloud_build_ms": t_cloud * 1e3,
        "median_ms": float(np.median(ms)),
        "p95_ms": float(np.percentile(ms, 95)),
        "max_ms": float(ms.max()),
        "cpu_median_ms": float(np.median(cpu) * 1e3),
        "unreachable": int(missed),
        "first_round_only_unreachable": int(first_missed),
        "min_pressure_targets": len(mp_times),
        "min_pressure_median_ms": float(np.median(mp_times) * 1e3) if mp_times else None,
        "min_pressure_total_saved_median": float(np.median(saved)) if saved else None,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--targets", type=int, default=2000)
    ap.add_argument("--min-pressure", type=int, default=50)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--quick", action="store_true", help="a few seconds: 200 targets, 5 min-p.")
    a = ap.parse_args()
    if a.quick:
        a.targets, a.min_pressure = 200, 5
    pinned = pin_one_core()
    from armctl.model import load_arm

    arms = {
        "built-in": load_arm(),
        "calibrated": load_arm(CALIBRATED),
        "identified": load_arm(IDENTIFIED),  # every model term (armctl calibrate on markers)
    }
    out = {
        "pinned": pinned,
        "arms": {k: bench_arm(v, a.targets, a.min_pressure) for k, v in arms.items()},
    }
    if a.json:
        print(json.dumps(out))
        return
    print(f"pinned: {pinned}; random reachable targets (tips of random pressures), tol 1e-3 mm")
    for name, r in out["arms"].items():
        print(
            f"{name:>10}: {r['unreachable']} of {r['targets']} unreachable (wanted 0; the first"
            f" round alone: {r['first_round_only_unreachable']}); per solve median"
            f" {r['median_ms']:.3f} ms (wanted <= 0.2; CPU time {r['cpu_median_ms']:.3f} ms),"
            f" p95 {r['p95_ms']:.3f} ms,"
            f" max {r['max_ms']:.1f} ms; table {r['table_build_ms']:.0f} ms,"
            f" cloud {r['cloud_build_ms']:.0f} ms once per arm"
        )
        if r["min_pressure_targets"]:
            print(
                f"{'':>10}  min-pressure on {r['min_pressure_targets']}: median"
                f" {r['min_pressure_median_ms']:.1f} ms, total pressure"
                f" {100 * r['min_pressure_total_saved_median']:.0f} % below the default's"
                " (median)"
            )


if __name__ == "__main__":
    main()
