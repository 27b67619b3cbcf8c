"""Closed-loop goto on the fake rig: final error, open-loop error, iterations and time to converge.

Targets: the true arm's noiseless tip marker (armctl/data/true_arm.yaml: ballooning, marker
offset) at seeded uniform random pressures over the calibrated box, so every target is one the
simulated arm really reaches. Each target is one real ``goto`` run (runner, log, safe state)
with the fake tracker (Table I noise) on the fake rig, sped up by ``--time-scale`` (regulators,
tracker and timeouts together; times are reported in experiment seconds).

Reported per target, then as median / p95 / max:

* final error, measured: the tracker's averaged tip at the reported point against the target
  (what the loop judges its tolerance on);
* final error, true: the true arm's noiseless tip at the mean measured pressures of the
  reported point (what the benchmark's target, p95 <= 1 mm, is about);
* open-loop error: the measured error after the open-loop start from IK (iteration 0);
* iterations (corrections) and time to converge (experiment s) of the converged runs;
* missed samples of the pressure loop per run (what the tracker costs the loop).

``--tracker stereo`` closes the loop on markers measured from the fake cameras' frames
(``armctl goto --tracker stereo``) with a stereo file calibrated here from rendered board
views (``--width``/``--height``, default 800x600), or ``--stereo FILE``; ``--tracker both``
runs every target with each tracker and prints both summaries. The stereo tracker runs at
wall-clock speed, so compare the two at ``--time-scale 1 --rate 100``.

    .venv/bin/python benchmarks/bench_control.py [--n 200] [--seed 0] [--time-scale 0.25]
    .venv/bin/python benchmarks/bench_control.py --n 15 --tracker both --time-scale 1 --rate 100
    .venv/bin/python benchmarks/bench_control.py --quick     # a smoke run: 2 targets
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def stats(values) -> dict[str, float | None]:
    v = np.asarray([x for x in values if x is not None], dtype=float)
    if not v.size:
        return {"n": 0, "median": None, "p95": None, "max": None}
    return {"n": int(v.size), "median": float(np.median(v)),
            "p95": float(np.percentile(v, 95)), "max": float(v.max())}


def make_stereo(folder: Path, width: int, height: int) -> Path:
    """stereo.yaml for the fake cameras: ``armctl stereo calibrate`` on rendered board views."""
    import cv2

    from armctl.cameras.fake import rig_camera
    from armctl.vision.board import BoardSpec, board_yaml
    from armctl.vision.render import REGISTRATION_BOARD, board_view_images

    spec = BoardSpec()
    (folder / "board.yaml").write_text(board_yaml(spec))
    dirs = [folder / "cam0", folder / "cam1"]
    for d in dirs:
        d.mkdir()
    cams = [rig_camera(i, 2, width, height) for i in range(2)]
    for name, imgs in board_view_images(cams, spec, 8, seed=2):
        for img, d in zip(imgs, dirs, strict=True):
            cv2.imwrite(str(d / f"{name}.png"), img)
    reg = ",".join(f"{v:g}" for v in REGISTRATION_BOARD)
    subprocess.run([sys.executable, "-m", "armctl", "stereo", "calibrate", "--board", "board.yaml",
                    *map(str, dirs), "-o", "stereo.yaml", "--arm-view", "zreg",
                    f"--board-in-arm={reg}"], cwd=folder, check=True, capture_output=True)
    return folder / "stereo.yaml"


def summarize(rows: list[dict], args: argparse.Namespace, tracker: str) -> dict:
    conv = [r for r in rows if r["converged"]]
    codes: dict[str, int] = {}
    for r in rows:
        codes[str(r["exit_code"])] = codes.get(str(r["exit_code"]), 0) + 1
    return {
        "tracker": tracker,
        "targets": len(rows),
        "seed": args.seed,
        "time_scale": args.time_scale,
        "rate_hz": args.rate,
        "tolerance_mm": args.tolerance_mm,
        "converged": len(conv),
        "exit_codes": codes,
        "final_error_measured_mm": stats(r["final_error_mm"] for r in rows),
        "final_error_true_mm": stats(r["true_final_error_mm"] for r in rows),
        "open_loop_error_mm": stats(r["open_loop_error_mm"] for r in rows),
        "iterations_converged": stats(r["iterations"] for r in conv),
        "time_to_converge_s": stats(r["time_to_converge_s"] for r in conv),
        "missed_samples": stats(r["missed_samples"] for r in rows),
        "wall_s_per_target": stats(r["wall_s"] for r in rows),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--time-scale", type=float, default=0.25)
    ap.add_argument("--rate", type=float, default=200.0)
    ap.add_argument("--tolerance-mm", type=float, default=0.5)
    ap.add_argument("--tracker", choices=("fake", "stereo", "both"), default="fake")
    ap.add_argument("--stereo", type=Path, help="stereo.yaml [default: calibrated here]")
    ap.add_argument("--width", type=int, default=800, help="fake camera width (stereo)")
    ap.add_argument("--height", type=int, default=600, help="fake camera height (stereo)")
    ap.add_argument("--json", type=Path, help="also write every target's figures here")
    ap.add_argument("--quick", action="store_true", help="a few seconds: 2 targets, fake tracker")
    args = ap.parse_args()
    if args.quick:
        args.n, args.time_scale, args.tracker = 2, 0.1, "fake"
    trackers = ("fake", "stereo") if args.tracker == "both" else (args.tracker,)

    from armctl.control import goto
    from armctl.model import load_arm
    from armctl.sim.truearm import load_true_arm

    arm = load_arm()
    ta = load_true_arm()
    lo, hi = arm.pressure_range_kpa()
    rng = np.random.default_rng(args.seed)
    pressures = lo + (hi - lo) * rng.random((args.n, arm.n_chambers))
    targets = ta.positions(pressures)[:, -1]
    rows: dict[str, list[dict]] = {k: [] for k in trackers}
    t_all = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        kw: dict[str, dict] = {"fake": {}}
        if "stereo" in trackers:
            stereo = args.stereo or make_stereo(Path(tmp), args.width, args.height)
            cams = {"width": str(args.width), "height": str(args.height)}
            kw["stereo"] = {"tracker": "stereo", "stereo": stereo, "cameras": "fake",
                            "camera_opts": cams}
        for i, target in enumerate(targets):
            for k in trackers:
                t0 = time.perf_counter()
                out = Path(tmp) / f"g{i}-{k}.mcap"
                res = goto(target, arm=arm, out=out, time_scale=args.time_scale,
                           rate_hz=args.rate, tolerance_mm=args.tolerance_mm, **kw[k])
                d = res.to_dict()
                rep = res.report
                true_err = None
                if rep is not None:
                    true_err = float(np.linalg.norm(ta.positions(rep.measured_kpa)[-1] - target))
                rows[k].append({
                    "target_mm": target.tolist(),
                    "pressures_kpa": pressures[i].tolist(),
                    "exit_code": d["exit_code"],
                    "stopped": d["stopped"],
                    "reason": d["reason"],
                    "converged": d["converged"],
                    "final_error_mm": d["final_error_mm"],
                    "true_final_error_mm": true_err,
                    "open_loop_error_mm": d["open_loop_error_mm"],
                    "iterations": d["iterations"],
                    "time_to_converge_s": d["time_to_converge_s"],
                    "missed_samples": d["run"]["missed"],
                    "wall_s": time.perf_counter() - t0,
                })
                out.unlink(missing_ok=True)
                shutil.rmtree(out.with_suffix(""), ignore_errors=True)  # camera frames
            if (i + 1) % 5 == 0:
                print(f"  {i + 1}/{args.n} targets, {time.perf_counter() - t_all:.0f} s",
                      file=sys.stderr, flush=True)
    summaries = [summarize(rows[k], args, k) for k in trackers]
    summary = summaries[0] if len(summaries) == 1 else {"trackers": summaries}
    print(json.dumps(summary, indent=1))
    if args.json:
        per = rows[trackers[0]] if len(trackers) == 1 else rows
        args.json.write_text(json.dumps({"summary": summary, "rows": per}, indent=1))


if __name__ == "__main__":
    main()
