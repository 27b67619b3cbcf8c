"""Stereo-vision benchmarks (issue 13): accuracy against the paper's Table I, calibration
reprojection RMS, tracking throughput; all on rendered 1600 x 1200 frames whose truth is known.

    .venv/bin/python benchmarks/bench_vision.py [--views 14] [--scenes 40] [--pairs 60] [--json]
    .venv/bin/python benchmarks/bench_vision.py --quick     # a smoke run at 800 x 600

1. Calibration: board views at known poses rendered through the paper's pair (lens
   distortion, blur 0.7 px, noise 2 grey levels, vignetting), calibrated by
   ``armctl.vision.calibrate`` (OpenCV + joint refinement): reprojection RMS px, focal and
   baseline errors. Target RMS <= 0.2 px.
2. Table I form (``stereo check``) on held-out board views with that calibration.
3. 3D marker error: marker scenes of the simulated true arm (base, s1_end, tip) at random
   pressures, measured with that calibration (registered to the arm by one board view),
   against the truth: mean, SD, max, min (mm). Target mean <= 0.3 mm, max <= 0.6 mm (half of
   Table I: mean 0.6381, SD 0.2484, max 1.1573, min 0.2891 mm).
4. Throughput: frame pairs/s of ``MarkerTracker.process`` (detection, matching,
   triangulation, naming) on in-memory 1600 x 1200 frames, one thread and two threads; and
   as ``armctl track`` runs it: TIFF files read and detected on two threads, matched and
   named in order. Target >= 30 pairs/s.

Figures depend on the machine and on what else runs on it: report them as measured.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--views", type=int, default=14)
    ap.add_argument("--scenes", type=int, default=40)
    ap.add_argument("--pairs", type=int, default=60)
    ap.add_argument("--json", action="store_true")
    ap.add_argument(
        "--quick", action="store_true",
        help="a few seconds: 800 x 600 frames, 5 views (2 held out), 3 scenes, 4 pairs",
    )  # fmt: skip
    args = ap.parse_args()
    W, H = (800, 600) if args.quick else (1600, 1200)
    n_held = 2 if args.quick else 4
    if args.quick:
        args.views, args.scenes, args.pairs = 5, 3, 4

    from armctl.cameras.encode import encode_tiff
    from armctl.cameras.fake import rig_camera
    from armctl.sim.truearm import load_true_arm
    from armctl.vision.blobs import MarkerFile
    from armctl.vision.board import BoardSpec
    from armctl.vision.calibrate import calibrate_stereo, detect_views, register_arm
    from armctl.vision.camera import relative_pose
    from armctl.vision.check import PAPER_TABLE_I, stereo_check
    from armctl.vision.render import (
        REGISTRATION_BOARD,
        board_poses,
        pose_matrix,
        render_board,
        render_markers,
    )
    from armctl.vision.track import MarkerTracker, arm_reach_mm, detect_pair
    from armctl.vision.triangulate import Stereo

    out: dict = {"resolution": [W, H]}
    cams = [rig_camera(i, 2, W, H) for i in range(2)]
    spec = BoardSpec()
    t0 = time.perf_counter()
    poses = board_poses(cams[0], spec, args.views + n_held, seed=11)

    def views_of(items):  # noqa: ANN001
        pairs = []
        for name, (R, t) in items:
            imgs = [
                render_board(c, spec, R, t, rng=np.random.default_rng([k, len(pairs)]))
                for k, c in enumerate(cams)
            ]
            pairs.append((name, imgs))
        return detect_views(spec, pairs)

    cal_views = views_of([(f"v{i}", p) for i, p in enumerate(poses[: args.views])])
    held = views_of([(f"h{i}", p) for i, p in enumerate(poses[args.views :])])
    T_reg = pose_matrix(REGISTRATION_BOARD)
    reg = views_of([("reg", (T_reg[:3, :3], T_reg[:3, 3]))])[0]
    t1 = time.perf_counter()
    sf, _ = calibrate_stereo(spec, cal_views, names=("left", "right"))
    t2 = time.perf_counter()
    sf.arm_from_camera0 = register_arm(sf, reg, T_reg).ravel().tolist()
    _, T = relative_pose(*cams)
    focal_err = [abs(c.K[0] / m.K[0, 0] - 1) * 100 for c, m in zip(sf.cameras, cams, strict=True)]
    out["calibration"] = {
        "views": len(cal_views),
        "rms_px": sf.rms_px,
        "per_camera_rms_px": [c.rms_px for c in sf.cameras],
        "baseline_mm": sf.baseline_mm,
        "baseline_error_pct": abs(sf.baseline_mm / np.linalg.norm(T) - 1) * 100,
        "focal_error_pct": focal_err,
        "render_s": t1 - t0,
        "calibrate_s": t2 - t1,
        "target_rms_px": 0.2,
    }
    out["table_i"] = {**stereo_check(sf, held), "paper": PAPER_TABLE_I}
    out["table_i"].pop("paper_table_i", None)

    # 3D marker error on rendered arm scenes
    true_arm = load_true_arm()
    st = Stereo.from_file(sf)
    rng = np.random.default_rng(5)
    errs, frames = [], []
    for k in range(args.scenes):
        p = np.zeros(6)
        p[rng.integers(0, 3)] = rng.uniform(0, 70)
        p[3 + rng.integers(0, 3)] = rng.uniform(0, 70)
        pts = np.vstack([np.zeros(3), true_arm.positions(p)])
        imgs = [
            render_markers(c, pts, index=k, rng=np.random.default_rng([k, i]))
            for i, c in enumerate(cams)
        ]
        frames.append(imgs)
        tr = MarkerTracker(st, reach_mm=arm_reach_mm(true_arm.arm))
        r = tr.process(*imgs)
        errs.append(np.linalg.norm(r.position_mm - pts, axis=1))
    e = np.concatenate(errs)
    seen = np.isfinite(e)
    out["marker_error"] = {
        "markers": int(e.size),
        "seen": int(seen.sum()),
        "mean_mm": float(np.mean(e[seen])),
        "sd_mm": float(np.std(e[seen], ddof=1)),
        "max_mm": float(np.max(e[seen])),
        "min_mm": float(np.min(e[seen])),
        "target": {"mean_mm": 0.3, "max_mm": 0.6},
        "paper": PAPER_TABLE_I,
    }

    # throughput
    pairs = [frames[i % len(frames)] for i in range(args.pairs)]
    tr = MarkerTracker(st)
    t = time.perf_counter()
    for a, b in pairs:
        tr.process(a, b)
    one = len(pairs) / (time.perf_counter() - t)

    def job(ab):  # noqa: ANN001
        return MarkerTracker(st).process(*ab)

    with ThreadPoolExecutor(2) as ex:
        t = time.perf_counter()
        list(ex.map(job, pairs))
        two = len(pairs) / (time.perf_counter() - t)
    with tempfile.TemporaryDirectory() as d:
        files = []
        for i, (a, b) in enumerate(frames[:10]):
            fa, fb = Path(d) / f"a{i}.tiff", Path(d) / f"b{i}.tiff"
            fa.write_bytes(encode_tiff(a))  # as the cameras write them (uncompressed)
            fb.write_bytes(encode_tiff(b))
            files.append((fa, fb))

        work = [files[i % len(files)] for i in range(args.pairs)]
        mf = MarkerFile()
        tr = MarkerTracker(st)
        with ThreadPoolExecutor(2) as ex:  # as armctl track does it
            t = time.perf_counter()
            for det in ex.map(lambda ab: detect_pair(list(ab), mf), work):
                tr.from_blobs(*det)
            two_files = len(work) / (time.perf_counter() - t)
    out["throughput_pairs_per_s"] = {
        "one_thread": one,
        "two_threads": two,
        "two_threads_from_tiff": two_files,
        "target": 30,
    }
    if args.json:
        print(json.dumps(out, indent=1, default=float))
    else:
        c, ti, me, th = (
            out["calibration"],
            out["table_i"],
            out["marker_error"],
            out["throughput_pairs_per_s"],
        )
        print(
            f"calibration ({c['views']} views, {W}x{H}): RMS {c['rms_px']:.3f} px "
            f"(target <= 0.2), baseline {c['baseline_mm']:.3f} mm "
            f"({c['baseline_error_pct']:.3f} %), "
            f"focal errors {', '.join(f'{v:.3f} %' for v in c['focal_error_pct'])}"
        )
        print(
            f"Table I form, {ti['n_pairs']} corner pairs of {ti['n_views']} held-out views: "
            f"mean {ti['mean_mm']:.4f} SD {ti['sd_mm']:.4f} max {ti['max_mm']:.4f} min "
            f"{ti['min_mm']:.4f} mm (paper: 0.6381 / 0.2484 / 1.1573 / 0.2891)"
        )
        print(
            f"3D marker error, {me['seen']}/{me['markers']} markers: mean {me['mean_mm']:.3f} "
            f"SD {me['sd_mm']:.3f} max {me['max_mm']:.3f} min {me['min_mm']:.4f} mm "
            "(target mean <= 0.3, max <= 0.6)"
        )
        print(
            f"throughput at {W}x{H}: {th['one_thread']:.1f} pairs/s (1 thread), "
            f"{th['two_threads']:.1f} (2 threads), {th['two_threads_from_tiff']:.1f} "
            "(2 threads, reading TIFF files); target >= 30"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
