"""Arm-model figures, measured in one run: batch FK, IK, CLI start-up.

    python benchmarks/bench_model.py [--json] [--fk N] [--ik N] [--scipy N] [--quick]

Pinned to one core (os.sched_setaffinity) with BLAS/OpenMP thread pools limited to one
thread (environment before numpy loads, threadpoolctl when installed). Every figure and
ratio printed comes from this run; on a shared machine they are noisy, so the script also
prints a reference timing of a tiny numpy operation to put them in context.
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402


def pin_one_core() -> str:
    try:
        cpu = sorted(os.sched_getaffinity(0))[0]
        os.sched_setaffinity(0, {cpu})
        where = f"cpu {cpu}"
    except (AttributeError, OSError):
        where = "not pinned"
    try:
        from threadpoolctl import threadpool_limits

        threadpool_limits(1)
        where += ", threadpoolctl 1 thread"
    except ImportError:
        where += ", BLAS threads 1 via environment"
    return where


def best_of(fn, repeat: int = 3) -> float:
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def reference_op_us() -> float:
    a = np.ones(4)
    n = 20000
    t0 = time.perf_counter()
    for _ in range(n):
        a * a  # noqa: B018
    return (time.perf_counter() - t0) / n * 1e6


def loop_fk(lengths: np.ndarray, geom) -> np.ndarray:
    """Baseline: one configuration at a time, eq. 2 and eq. 3 as 4x4 numpy matrices."""
    out = np.empty((lengths.shape[0], 3))
    n = geom.n_segments
    for i in range(lengths.shape[0]):
        t = np.eye(4)
        for k in range(n):
            l1, l2, l3 = lengths[i, 3 * k : 3 * k + 3]
            d = geom.offset_mm[k]
            s = math.sqrt(max(l1 * l1 + l2 * l2 + l3 * l3 - l1 * l2 - l1 * l3 - l2 * l3, 0.0))
            length = (l1 + l2 + l3) / 3.0
            theta = 2.0 * s / (3.0 * d)
            phi = math.atan2(l2 + l3 - 2.0 * l1, math.sqrt(3.0) * (l2 - l3))
            cp, sp, ct, st = math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta)
            if theta > 0:
                r = length / theta
                px, pz = r * (1 - ct), r * st
            else:
                px, pz = 0.0, length
            bend = np.array(
                [
                    [cp * cp * ct + sp * sp, cp * sp * (ct - 1), cp * st, cp * px],
                    [cp * sp * (ct - 1), sp * sp * ct + cp * cp, sp * st, sp * px],
                    [-cp * st, -sp * st, ct, pz],
                    [0.0, 0.0, 0.0, 1.0],
                ]
            )
            dead = np.eye(4)
            dead[2, 3] = geom.dead_mm[k]
            t = t @ bend @ dead
        out[i] = t[:3, 3]
    return out


def terms_arm(arm):
    """The arm with every term beyond PCC (docs/model.md): per-chamber curves, ballooning
    d(p) on each segment, marker offsets and gravity sag."""
    import copy

    import yaml

    from armctl.model.arm import arm_from_text

    cfg = arm.config.model_dump(mode="json", exclude_none=True)
    for seg in cfg["segments"]:
        cal = seg.pop("calibration")
        seg["chamber_calibration"] = [copy.deepcopy(cal) for _ in range(3)]
        d = seg["chamber_offset_mm"]
        seg["ballooning"] = {
            "pressure_kpa": [0, 40, 70, 80],
            "offset_mm": [d, d * 1.02, d * 1.06, d * 1.2],
        }
        seg["marker_offset_mm"] = [0.3, 0.2, 2.4]
    cfg["gravity_sag"] = {"per_mm2": 1e-5}
    return arm_from_text(yaml.safe_dump(cfg), "bench terms arm")


def bench_fk(arm, n: int, n_loop: int) -> dict:
    from armctl.model import kinematics as kin

    rng = np.random.default_rng(1)
    lo, hi = arm.pressure_range_kpa()
    p = lo + (hi - lo) * rng.random((n, arm.n_chambers))
    lengths = arm.lengths_from_pressures(p)
    t_len = best_of(lambda: kin.tips_from_lengths(lengths, arm.geometry))
    t_prs = best_of(lambda: arm.tips_from_pressures(p))
    with_terms = terms_arm(arm)
    t_terms = best_of(lambda: with_terms.tips_from_pressures(p))
    t_frames = best_of(lambda: arm.forward_lengths(lengths[: n // 10]), 1) * 10
    sub = lengths[:n_loop]
    t_loop = best_of(lambda: loop_fk(sub, arm.geometry), 1)
    np.testing.assert_allclose(
        loop_fk(sub[:50], arm.geometry), kin.tips_from_lengths(sub[:50], arm.geometry), atol=1e-9
    )
    per_loop = t_loop / n_loop
    return {
        "configs": n,
        "tips_per_s_from_lengths": n / t_len,
        "tips_per_s_from_pressures": n / t_prs,
        "tips_per_s_from_pressures_with_terms": n / t_terms,
        "forward_with_frames_per_s": n / t_frames,
        "loop_configs_measured": n_loop,
        "loop_us_per_config": per_loop * 1e6,
        "loop_extrapolated_s": per_loop * n,
        "ratio_vs_loop": per_loop * n / t_len,
    }


def bench_single(arm) -> dict:
    p = np.array([40.0, 0, 0, 0, 50, 0])
    n = 2000
    arm.forward_pressures(p)
    out = {}
    for name, fn in (
        ("forward_pressures_us", lambda: arm.forward_pressures(p)),
        ("tips_from_pressures_us", lambda: arm.tips_from_pressures(p)),
        ("predict_dict_us", lambda: arm.predict_dict(p)),
    ):
        best = math.inf
        for _ in range(3):
            t0 = time.perf_counter()
            for _ in range(n):
                fn()
            best = min(best, (time.perf_counter() - t0) / n)
        out[name] = best * 1e6
    return out


def bench_ik(arm, n: int, n_scipy: int) -> dict:
    from scipy.optimize import least_squares

    from armctl.model.ik import _table

    rng = np.random.default_rng(2)
    lo, hi = arm.pressure_range_kpa()
    targets = arm.tips_from_pressures(lo + (hi - lo) * rng.random((n, arm.n_chambers)))
    t0 = time.perf_counter()
    _table(arm)  # built once per arm, not counted per target
    t_table = time.perf_counter() - t0
    times, res = [], []
    for t in targets:
        t0 = time.perf_counter()
        r = arm.reach(t)
        times.append(time.perf_counter() - t0)
        res.append(r.residual_mm)
    times = np.array(times)
    res = np.array(res)
    # scipy on the same targets (a subset: it is slow), same start (the nearest table
    # sample), same bounds, the same analytic Jacobian, its default method (trf)
    st, sres = [], []
    for t in targets[:n_scipy]:
        t0 = time.perf_counter()
        x0 = _table(arm).nearest(t, 1)[0]
        sol = least_squares(
            lambda x, t=t: arm.tips_from_pressures(np.clip(x, lo, hi)) - t,
            x0,
            jac=lambda x: arm.jacobian_pressures(np.clip(x, lo, hi))[1],
            bounds=(lo, hi),  # default tolerances (1e-8): enough for 1e-3 mm here
        )
        st.append(time.perf_counter() - t0)
        sres.append(float(np.linalg.norm(sol.fun)))
    st = np.array(st)
    sres = np.array(sres)
    return {
        "targets": n,
        "table_build_s": t_table,
        "median_ms": float(np.median(times) * 1e3),
        "p95_ms": float(np.percentile(times, 95) * 1e3),
        "solved_fraction_1e-3mm": float(np.mean(res <= 1e-3)),
        "max_residual_mm": float(res.max()),
        "scipy_targets": n_scipy,
        "scipy_median_ms": float(np.median(st) * 1e3),
        "scipy_p95_ms": float(np.percentile(st, 95) * 1e3),
        "scipy_solved_fraction_1e-3mm": float(np.mean(sres <= 1e-3)),
        "ratio_scipy_over_ours_median": float(np.median(st) / np.median(times[:n_scipy])),
    }


def bench_startup(runs: int = 7) -> dict:
    py = sys.executable

    def wall(args):
        ts = []
        for _ in range(runs):
            t0 = time.perf_counter()
            subprocess.run([py, *args], check=True, capture_output=True)
            ts.append(time.perf_counter() - t0)
        return statistics.median(ts)

    base = wall(["-c", "pass"])
    pred = wall(["-m", "armctl", "predict", "--pressures", "40,0,0,0,50,0", "--json"])
    imp = wall(["-c", "import numpy"])
    return {
        "python_pass_s": base,
        "python_import_numpy_s": imp,
        "armctl_predict_s": pred,
        "ratio_predict_over_pass": pred / base,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fk", type=int, default=1_000_000)
    ap.add_argument("--loop", type=int, default=5000)
    ap.add_argument("--ik", type=int, default=1000)
    ap.add_argument("--scipy", type=int, default=100)
    ap.add_argument("--json", action="store_true")
    ap.add_argument(
        "--quick", action="store_true", help="a few seconds: 20,000 FK, 30 IK, one start-up each"
    )
    a = ap.parse_args()
    if a.quick:
        a.fk, a.loop, a.ik, a.scipy = 20_000, 200, 30, 5
    pinned = pin_one_core()
    from armctl.model import load_arm

    arm = load_arm()
    out = {"pinned": pinned, "reference_numpy_op_us": reference_op_us()}
    out["fk"] = bench_fk(arm, a.fk, a.loop)
    out["single"] = bench_single(arm)
    out["ik"] = bench_ik(arm, a.ik, a.scipy)
    out["startup"] = bench_startup(1 if a.quick else 7)
    out["reference_numpy_op_us_end"] = reference_op_us()
    if a.json:
        print(json.dumps(out))
        return
    fk, ik, su, sg = out["fk"], out["ik"], out["startup"], out["single"]
    print(
        f"pinned: {pinned}; one tiny numpy op (4 elements) {out['reference_numpy_op_us']:.2f} us"
        f" at start, {out['reference_numpy_op_us_end']:.2f} us at end"
    )
    print(f"FK batch {fk['configs']:.0e} configs (default arm, tips only, best of 3):")
    print(
        f"  from chamber lengths  {fk['tips_per_s_from_lengths'] / 1e6:8.2f} M tips/s"
        "   (target >= 5)"
    )
    print(
        f"  from pressures        {fk['tips_per_s_from_pressures'] / 1e6:8.2f} M tips/s"
        "   (calibration included)"
    )
    print(
        f"  ... with every term   {fk['tips_per_s_from_pressures_with_terms'] / 1e6:8.2f} M tips/s"
        "   (per-chamber curves, ballooning, marker offsets, sag; target >= 4)"
    )
    print(f"  with all frames       {fk['forward_with_frames_per_s'] / 1e6:8.2f} M configs/s")
    print(
        f"  per-config loop of 4x4 numpy products: {fk['loop_us_per_config']:.1f} us/config"
        f" (measured on {fk['loop_configs_measured']}, extrapolated to {fk['configs']:.0e}:"
        f" {fk['loop_extrapolated_s']:.1f} s); batch is {fk['ratio_vs_loop']:.0f}x faster"
    )
    print(
        f"single configuration: forward_pressures {sg['forward_pressures_us']:.1f} us, "
        f"tips_from_pressures {sg['tips_from_pressures_us']:.1f} us, predict_dict "
        f"{sg['predict_dict_us']:.1f} us"
    )
    print(f"IK over {ik['targets']} reachable targets (tips of random pressures):")
    print(
        f"  ours  median {ik['median_ms']:.3f} ms, p95 {ik['p95_ms']:.3f} ms, solved to 1e-3 mm"
        f" {100 * ik['solved_fraction_1e-3mm']:.1f} % (targets <= 1 ms, <= 5 ms, >= 99.5 %);"
        f" start table built once in {ik['table_build_s'] * 1e3:.0f} ms"
    )
    print(
        f"  scipy.optimize.least_squares (first {ik['scipy_targets']} targets, same start,"
        f" bounds and analytic Jacobian, default trf): median {ik['scipy_median_ms']:.2f} ms,"
        f" p95 {ik['scipy_p95_ms']:.2f} ms,"
        f" solved {100 * ik['scipy_solved_fraction_1e-3mm']:.1f} %;"
        f" ratio scipy/ours (median) {ik['ratio_scipy_over_ours_median']:.1f}x"
    )
    print(
        f"start-up (median of {1 if a.quick else 7}): "
        f"python -c pass {su['python_pass_s'] * 1e3:.0f} ms, "
        f"python -c 'import numpy' {su['python_import_numpy_s'] * 1e3:.0f} ms, "
        f"armctl predict {su['armctl_predict_s'] * 1e3:.0f} ms "
        f"({su['ratio_predict_over_pass']:.1f}x python -c pass)"
    )


if __name__ == "__main__":
    main()
