"""Fig. 6: kinematic-model location error vs pressure, S motion, on the fake rig.

Runs protocols/s-motion.yaml (40-80 kPa, five repetitions) on the fake rig with the fake
tracker (the simulated true arm of armctl/data/true_arm.yaml), analyses the log with
``armctl analyze`` and writes experiments/out/fig6_location_error.{png,md,json}.
Optionally (--arm FILE) also re-predicts the same log with another arm (e.g. the one
fig5_identification.py calibrated) and reports its error.

    python experiments/fig6_location_error.py [--quick] [--repetitions N] [--arm FILE]
        [--measure stereo]

``--repetitions N`` runs each level N times instead of the protocol's five (``--quick``: 2);
with N = 1 the SDs are undefined and shown as '-' (``null`` in the JSON).

``--measure stereo`` runs the paper's whole measurement chain instead of the fake tracker:
calibration views of a ChArUco board rendered through the fake stereo pair, ``armctl stereo
calibrate`` (with the registration view), the run with ``--cameras fake`` (frames of the
simulated true arm's markers), ``armctl track``, then ``analyze`` on the tracked log.
"""

from __future__ import annotations

import json
import time

from _common import (
    PAPER,
    PROTOCOLS,
    fmt_mm,
    md_table,
    parser,
    reduced_protocol,
    run_fake,
    setup_path,
)


def main() -> int:
    ap = parser(__doc__)
    ap.add_argument("--arm", default=None, help="also re-predict with this arm file")
    ap.add_argument(
        "--repetitions", type=int, default=None, help="repetitions per level (quick: 2)"
    )
    ap.add_argument(
        "--measure",
        choices=("fake", "stereo"),
        default="fake",
        help="markers from the fake tracker, or measured from the fake cameras' frames",
    )
    args = ap.parse_args()
    setup_path()
    from armctl.analysis.analyze import analyze_log

    t0 = time.perf_counter()
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    proto = PROTOCOLS / "s-motion.yaml"
    reps = args.repetitions if args.repetitions is not None else (2 if args.quick else None)
    if reps is not None:
        if reps < 1:
            raise SystemExit(f"--repetitions must be at least 1, got {reps}")
        proto = reduced_protocol(proto, out, {"repetitions: 5": f"repetitions: {reps}"})
    ts = args.time_scale or (0.02 if not args.quick else 0.02)
    log = out / "fig6_s_motion.mcap"
    stereo_info = None
    if args.measure == "stereo":
        log, stereo_info = _stereo_chain(proto, out, ts, quick=args.quick)
    else:
        run_fake(proto, log, ts)
    rep = analyze_log(log, plot=out / "fig6_location_error.png", paper=True, force=True)
    rows = []
    for lv in rep["groups"]:
        rows.append(
            [
                f"{lv['level_kpa']:g}",
                lv["n"],
                lv["mean_mm"],
                lv["sd_mm"],
                lv["max_mm"],
                lv["repeatability"]["rms_from_mean_mm"],
            ]
        )
    table = md_table(
        ["level kPa", "n", "mean error mm", "SD mm", "max mm", "repeatability RMS mm"], rows
    )
    by = {lv["level_kpa"]: lv for lv in rep["groups"]}
    low = [lv for k, lv in by.items() if k <= 70]
    worst_low = max(low, key=lambda lv: lv["mean_mm"]) if low else None
    # the largest SD among the groups that have one (n = 1: sd_mm is None, undefined)
    with_sd = [lv for lv in low if lv["sd_mm"] is not None]
    sd_low = max(with_sd, key=lambda lv: lv["sd_mm"]) if with_sd else None
    how = "fake tracker" if stereo_info is None else "stereo measurement of the fake frames"
    lines = [f"# Fig. 6: location error (fake rig, simulated true arm, {how})", "", table]
    if stereo_info is not None:
        lines += ["", stereo_info["text"]]
    cmp = []
    if worst_low:
        cmp.append(
            f"- up to 70 kPa: largest mean error {worst_low['mean_mm']:.2f} mm at "
            f"{worst_low['level_kpa']:g} kPa (paper: below {PAPER['fig6_below_mm_to_70']}"
            f" mm; 'less than {PAPER['fig6_low_pressure_mm']} mm' at low pressure)"
        )
        sd_kpa = PAPER["fig6_max_sd_to_70"]
        paper_sd = f"paper: {sd_kpa[1]} mm at {sd_kpa[0]:g} kPa"
        if sd_low is not None:
            cmp.append(
                f"- up to 70 kPa: largest SD {sd_low['sd_mm']:.2f} mm at "
                f"{sd_low['level_kpa']:g} kPa ({paper_sd})"
            )
        else:
            cmp.append(f"- up to 70 kPa: SD undefined (one trial per level; {paper_sd})")
    if 80.0 in by:
        cmp.append(
            f"- 80 kPa: {by[80.0]['mean_mm']:.2f} mm, SD {fmt_mm(by[80.0]['sd_mm'])} mm "
            f"(paper: {PAPER['fig6_80_mean_mm']} mm, SD {PAPER['fig6_80_sd_mm']} mm)"
        )
    cmp.append(
        "- the trend (small to 70 kPa, a steep rise at 80 kPa) comes from the true arm's "
        "ballooning, whose parameters were FITTED to the paper's curve "
        "(armctl/data/true_arm.yaml): a reproduction of the shape, not evidence."
    )
    result = {"levels": rep["groups"], "n_trials": rep["n_trials"], "log": str(log)}
    if stereo_info is not None:
        result["stereo"] = {k: v for k, v in stereo_info.items() if k != "text"}
    if args.arm:
        from armctl.digest import sha256_file
        from armctl.model import load_arm
        from armctl.replay.predict_only import predict_only

        re_log = out / "fig6_s_motion_repredicted.mcap"
        predict_only(log, re_log, load_arm(args.arm), source_sha256=sha256_file(log), force=True)
        rep2 = analyze_log(re_log)
        rows2 = [
            [f"{lv['level_kpa']:g}", lv["n"], lv["mean_mm"], lv["sd_mm"], lv["max_mm"]]
            for lv in rep2["groups"]
        ]
        lines += [
            "",
            f"## Re-predicted with {args.arm}",
            "",
            md_table(["level kPa", "n", "mean error mm", "SD mm", "max mm"], rows2),
        ]
        result["repredicted"] = rep2["groups"]
    lines += ["", "## Compared with the paper", "", *cmp, ""]
    (out / "fig6_location_error.md").write_text("\n".join(lines))
    (out / "fig6_location_error.json").write_text(json.dumps(result, indent=1))
    print("\n".join(lines))
    print(f"fig6 done in {time.perf_counter() - t0:.1f} s -> {out}")
    return 0


def _stereo_chain(proto, out, ts, quick: bool):  # noqa: ANN001, ANN202
    """Calibrate the fake pair from rendered board views, run with fake cameras, track."""
    from armctl.cameras.fake import rig_camera
    from armctl.vision.board import BoardSpec
    from armctl.vision.calibrate import calibrate_stereo, detect_views, register_arm
    from armctl.vision.render import REGISTRATION_BOARD, board_view_images, pose_matrix
    from armctl.vision.stereo_file import stereo_yaml
    from armctl.vision.track import track_log

    w, h = (800, 600) if quick else (1600, 1200)
    cams = [rig_camera(i, 2, w, h) for i in range(2)]
    spec = BoardSpec()
    views = detect_views(spec, list(board_view_images(cams, spec, 8 if quick else 14, seed=3)))
    reg = [v for v in views if v.name == "zreg"][0]
    sf, _ = calibrate_stereo(
        spec,
        [v for v in views if v is not reg],
        names=("left", "right"),
        serials=("FAKE-0000", "FAKE-0001"),
    )
    sf.arm_from_camera0 = register_arm(sf, reg, pose_matrix(REGISTRATION_BOARD)).ravel().tolist()
    stereo = out / "fig6_stereo.yaml"
    stereo.write_text(stereo_yaml(sf))
    raw = out / "fig6_s_motion_frames.mcap"
    import shutil

    shutil.rmtree(raw.with_suffix(""), ignore_errors=True)
    opts = {"width": str(w), "height": str(h), "image_format": "png" if quick else "tiff"}
    run_fake(proto, raw, ts, cameras="fake", camera_opts=opts)
    tracked = out / "fig6_s_motion.mcap"
    tracked.unlink(missing_ok=True)
    res = track_log(raw, stereo, tracked)
    text = (
        f"Markers measured from {res['tracked']} of {res['pairs']} frame pairs "
        f"({w}x{h}) with a calibration from {len(sf.views)} rendered board views (RMS "
        f"{sf.rms_px:.3f} px, baseline {sf.baseline_mm:.3f} mm); markers seen: "
        + ", ".join(f"{k} {v}" for k, v in res["seen"].items())
        + f"; mean reprojection residual {res['residual_px_mean'] or float('nan'):.3f} px."
    )
    return tracked, {
        "text": text,
        "rms_px": sf.rms_px,
        "baseline_mm": sf.baseline_mm,
        "pairs": res["pairs"],
        "seen": res["seen"],
    }


if __name__ == "__main__":
    raise SystemExit(main())
