"""Identification targets (issue 19), base arm against the identified arm, in one run.

    python benchmarks/bench_identify.py [--true-arm FILE ...] [--random N] [--quick] [--json]

For each true arm (the fake rig's built-in one by default; e.g. tests/data/true_arms/*.yaml):

1. runs protocols/identification.yaml on the fake rig (``armctl run --true-arm``), then
   ``armctl calibrate`` on its log (the fit's seconds are the command's own figure);
2. runs protocols/s-motion.yaml and a protocol of N random combined poses (0-80 kPa on
   several chambers of both segments at once, seeded) with the same true arm; each random
   capture holds 0.5 s of wall time whatever --time-scale (25 tracker samples at 50 Hz, as
   on the rig: a capture of one or two samples measures the tracker's and the pressure
   sensor's noise, up to 3 mm at 80 kPa, not the model);
3. prints, per group of those held-out runs, the tip error of the base arm and of the
   identified arm (mean, p95, max, n; each capture's predicted tip at its mean measured
   pressures against its mean measured tip marker, as ``analyze``), the measurement floor
   (the true arm's own noiseless tip at the same measured pressures against the same mean
   marker: what no model can beat), and the targets: p95 <= 10 mm at 80 kPa (stretch 5.8),
   every group mean <= 3 mm and p95 <= 6 mm, never worse than the base arm, the fit <= 30 s.

``--quick`` (a few seconds, the suite's smoke test): no rig runs; the true arm is sampled
directly at a small pose set (its marker noise included), fitted, and judged on 20 random
combined poses; the same table.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CHAMBERS = [f"s{s}c{c}" for s in (1, 2) for c in (1, 2, 3)]
CAPTURE_WALL_S = 0.5  # a held-out capture's real duration (the rig's 0.5 s: 25 tracker samples)


def random_poses(n: int, seed: int = 7) -> np.ndarray:
    """n combined poses: 2-4 chambers, at least one per segment, 0-80 kPa each."""
    rng = np.random.default_rng(seed)
    out = np.zeros((n, 6))
    for i in range(n):
        k = int(rng.integers(2, 5))
        pick = {int(rng.integers(0, 3)), 3 + int(rng.integers(0, 3))}
        while len(pick) < k:
            pick.add(int(rng.integers(0, 6)))
        for c in pick:
            out[i, c] = float(np.round(rng.uniform(20, 80)))
        if rng.random() < 0.3:  # some at the top, where the paper's model collapses
            out[i, sorted(pick)[0]] = 80.0
    return out


def random_protocol(poses: np.ndarray, capture_s: float = 0.5) -> str:
    """The random poses as a protocol; ``capture_s``: each capture's duration in protocol
    time (the full run scales it by 1 / --time-scale so a capture holds 0.5 s of tracker
    samples, 25 at 50 Hz, as on the rig: a 1-sample capture measures the tracker's noise)."""
    lines = [
        "name: random-combined",
        "description: random combined poses (bench_identify.py)",
        "rate_hz: 100",
        "limits: {max_pressure_kpa: 100, max_slew_kpa_s: 50}",
        "steps:",
        "  - {kind: vent}",
        "  - {kind: hold, duration_s: 1.0}",
    ]
    for i, p in enumerate(poses):
        tgt = ", ".join(f"{CHAMBERS[c]}: {p[c]:g}" for c in range(6) if p[c] > 0)
        lines += [
            f"  - {{kind: ramp, target_kpa: {{{tgt}}}, duration_s: 2.0}}",
            "  - {kind: hold, settle: {tol_kpa: 2.0, settle_s: 0.5, timeout_s: 5.0}}",
            f"  - {{kind: capture, label: pose {i}, tags: {{pose: {i}}}, "
            f"duration_s: {capture_s:g}}}",
            "  - {kind: vent, duration_s: 1.5}",
            "  - {kind: hold, duration_s: 1.5}",
        ]
    return "\n".join(lines) + "\n"


def armctl(*args: str) -> dict:
    cmd = [sys.executable, "-m", "armctl", *args, "--json"]
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    if r.returncode not in (0, 1):
        raise SystemExit(f"{' '.join(cmd)} failed ({r.returncode}):\n{r.stderr[-2000:]}")
    return json.loads(r.stdout)


def evaluate(base, arm, caps, true_arm=None) -> list[dict]:
    """Per group: base and identified arm's tip errors; with the true arm, the measurement
    floor (its noiseless tip at the measured pressures against the measured mean tip: what
    the marker and pressure noise of the group's samples alone cost)."""
    from armctl.analysis.identify_fit import group_stats, tip_errors

    if caps.n == 0:
        return []
    b = group_stats(tip_errors(base, caps), caps.groups)
    a = group_stats(tip_errors(arm, caps), caps.groups)
    floor = None
    if true_arm is not None:
        tru = true_arm.positions(caps.pressures_kpa)[:, -1]
        err = np.linalg.norm(tru - caps.mean_markers()[:, -1], axis=-1)
        floor = group_stats(err, caps.groups)
    pmax = {}
    cmd = caps.pressures_kpa if caps.commanded_kpa is None else caps.commanded_kpa
    for g, p in zip(caps.groups, cmd.max(axis=1), strict=True):
        pmax[g] = max(pmax.get(g, 0.0), float(p))
    return [
        {
            "group": g,
            "base": b[g],
            "identified": a[g],
            "floor_mm": None if floor is None else floor[g]["mean_mm"],
            "max_kpa": pmax[g],
        }
        for g in b
    ]


def summary(rows: list[dict], fit_s: float) -> dict:
    at80 = [r for r in rows if r["max_kpa"] >= 79.0]
    per_cap_80 = [r["identified"]["p95_mm"] for r in at80]
    worse = [r["group"] for r in rows if r["identified"]["mean_mm"] > r["base"]["mean_mm"]]
    return {
        "groups": len(rows),
        "p95_at_80kpa_mm_worst_group": max(per_cap_80) if per_cap_80 else None,
        "worst_group_mean_mm": max(r["identified"]["mean_mm"] for r in rows),
        "worst_group_p95_mm": max(r["identified"]["p95_mm"] for r in rows),
        "groups_worse_than_base": worse,
        "worst_group_floor_mm": max((r["floor_mm"] or 0.0) for r in rows),
        "fit_s": fit_s,
        "targets": {
            "80kPa_p95<=10": bool(per_cap_80) and max(per_cap_80) <= 10.0,
            "80kPa_p95<=5.8 (stretch)": bool(per_cap_80) and max(per_cap_80) <= 5.8,
            "every_group_mean<=3": max(r["identified"]["mean_mm"] for r in rows) <= 3.0,
            "every_group_p95<=6": max(r["identified"]["p95_mm"] for r in rows) <= 6.0,
            "never_worse": not worse,
            "fit<=30s": fit_s <= 30.0,
        },
    }


def run_full(
    true_arm: str | None, n_random: int, tmp: Path, time_scale: float, gravity: bool = False
) -> dict:
    from armctl.analysis.identify_data import captures_from_log
    from armctl.model import load_arm
    from armctl.sim.truearm import load_true_arm

    ta = ["--true-arm", true_arm] if true_arm else []
    logs = {}
    proto = tmp / "random.yaml"
    proto.write_text(random_protocol(random_poses(n_random), CAPTURE_WALL_S / time_scale))
    for name, pr in (
        ("identification", ROOT / "protocols/identification.yaml"),
        ("s-motion", ROOT / "protocols/s-motion.yaml"),
        ("random", proto),
    ):
        out = tmp / f"{name}.mcap"
        armctl("run", str(pr), "--out", str(out), "--time-scale", str(time_scale), "--force", *ta)
        logs[name] = out
    t0 = time.perf_counter()
    extra = ["--gravity"] if gravity else []
    rep = armctl(
        "calibrate", str(logs["identification"]), "-o", str(tmp / "arm.yaml"), "--force", *extra
    )
    wall = time.perf_counter() - t0
    base = load_arm()
    arm = load_arm(tmp / "arm.yaml")
    rows = []
    for name in ("s-motion", "random"):
        caps, _ = captures_from_log(logs[name], base)
        rows += evaluate(base, arm, caps, load_true_arm(true_arm or None))
    return {
        "true_arm": true_arm or "built-in",
        "fit_s": rep["fit_seconds"],
        "calibrate_wall_s": wall,
        "calibrate_refused": rep.get("refused"),
        "calibrate_worse_groups": rep.get("worse_groups"),
        "rows": rows,
        "summary": summary(rows, rep["fit_seconds"]),
    }


def run_quick(true_arm: str | None) -> dict:
    from armctl.analysis.identify import identify
    from armctl.analysis.identify_data import Captures
    from armctl.model import load_arm
    from armctl.sim.truearm import load_true_arm

    ta = load_true_arm(true_arm)
    rng = np.random.default_rng(3)
    train = []
    for c in range(6):
        for lv in (20, 50, 70, 80):
            p = np.zeros(6)
            p[c] = lv
            train.append((p, f"{CHAMBERS[c]} {lv} kPa"))
    for p in random_poses(16, seed=11):
        train.append((p, "mixed " + "+".join(CHAMBERS[c] for c in range(6) if p[c] > 0)))

    def caps_of(items: list, n_samples: int = 4) -> Captures:
        ps = np.array([p for p, _ in items])
        m = ta.measure(np.repeat(ps, n_samples, axis=0), rng).reshape(len(ps), n_samples, -1, 3)
        return Captures(
            ps,
            [g for _, g in items],
            [g for _, g in items],
            np.repeat(np.arange(len(ps)), n_samples),
            m.reshape(-1, m.shape[2], 3),
            list(ta.names),
        )

    base = load_arm()
    caps = caps_of(train)
    t0 = time.perf_counter()
    rep = identify(caps, base, k=3)
    fit_s = time.perf_counter() - t0
    arm = rep["_fit"].arm
    test = [(p, f"random {i}") for i, p in enumerate(random_poses(20, seed=5))]
    rows = evaluate(base, arm, caps_of(test, 3), ta)
    return {
        "true_arm": true_arm or "built-in",
        "fit_s": rep["fit_seconds"],
        "calibrate_wall_s": fit_s,
        "calibrate_refused": bool(rep["worse_groups"]),
        "calibrate_worse_groups": rep["worse_groups"],
        "rows": rows,
        "summary": summary(rows, rep["fit_seconds"]),
    }


def print_result(res: dict) -> None:
    check = (
        "REFUSED " + str(res["calibrate_worse_groups"]) if res["calibrate_refused"] else "passed"
    )
    print(
        f"true arm {res['true_arm']}: fit {res['fit_s']:.1f} s (calibrate "
        f"{res['calibrate_wall_s']:.1f} s with its validation); calibrate's own held-out "
        f"check: {check}"
    )
    print(
        f"  {'group':44s} {'n':>3s}  {'base mean/p95/max mm':>22s}  {'identified':>22s}"
        f"  {'floor':>6s}"
    )
    for r in res["rows"]:
        b, a = r["base"], r["identified"]
        fl = r["floor_mm"]
        print(
            f"  {r['group'][:44]:44s} {b['n']:3d}  {b['mean_mm']:6.2f} {b['p95_mm']:6.2f} "
            f"{b['max_mm']:7.2f}   {a['mean_mm']:6.2f} {a['p95_mm']:6.2f} {a['max_mm']:7.2f}"
            f"  {fl if fl is None else round(fl, 2)!s:>6s}"
        )
    s = res["summary"]
    print(
        f"  worst group: mean {s['worst_group_mean_mm']:.2f} mm, p95 {s['worst_group_p95_mm']:.2f}"
        f" mm; worst 80 kPa group p95 {s['p95_at_80kpa_mm_worst_group'] or float('nan'):.2f} mm;"
        f" groups worse than the base arm: {len(s['groups_worse_than_base'])}"
    )
    print("  targets: " + ", ".join(f"{k} {'yes' if v else 'NO'}" for k, v in s["targets"].items()))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--true-arm", action="append", default=None)
    ap.add_argument("--random", type=int, default=30, help="random combined poses (full run)")
    ap.add_argument("--time-scale", type=float, default=0.05)
    ap.add_argument("--gravity", action="store_true", help="calibrate --gravity")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    arms = a.true_arm or [None]
    out = []
    for t in arms:
        if a.quick:
            res = run_quick(t)
        else:
            with tempfile.TemporaryDirectory() as d:
                res = run_full(t, a.random, Path(d), a.time_scale, a.gravity)
        out.append(res)
        if not a.json:
            print_result(res)
    if a.json:
        print(json.dumps(out))


if __name__ == "__main__":
    main()
