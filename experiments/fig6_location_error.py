"""Fig. 6: kinematic-model location error vs pressure, S motion, on the fake rig.

Runs protocols/s-motion.yaml (40-80 kPa, five repetitions) on the fake rig with the fake
tracker (the simulated true arm of armctl/data/true_arm.yaml), analyses the log with
``armctl analyze`` and writes experiments/out/fig6_location_error.{png,md,json}.
Optionally (--arm FILE) also re-predicts the same log with another arm (e.g. the one
fig5_identification.py calibrated) and reports its error.

    python experiments/fig6_location_error.py [--quick] [--arm FILE]
"""

from __future__ import annotations

import json
import time

from _common import PAPER, PROTOCOLS, md_table, parser, reduced_protocol, run_fake, setup_path


def main() -> int:
    ap = parser(__doc__)
    ap.add_argument("--arm", default=None, help="also re-predict with this arm file")
    args = ap.parse_args()
    setup_path()
    from armctl.analysis.analyze import analyze_log

    t0 = time.perf_counter()
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    proto = PROTOCOLS / "s-motion.yaml"
    if args.quick:
        proto = reduced_protocol(proto, out, {"repetitions: 5": "repetitions: 2"})
    ts = args.time_scale or (0.02 if not args.quick else 0.02)
    log = out / "fig6_s_motion.mcap"
    run_fake(proto, log, ts)
    rep = analyze_log(log, plot=out / "fig6_location_error.png", force=True)
    rows = []
    for lv in rep["levels"]:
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
    by = {lv["level_kpa"]: lv for lv in rep["levels"]}
    low = [lv for k, lv in by.items() if k <= 70]
    worst_low = max(low, key=lambda lv: lv["mean_mm"]) if low else None
    sd_low = max(low, key=lambda lv: lv["sd_mm"]) if low else None
    lines = ["# Fig. 6: location error (fake rig, simulated true arm)", "", table]
    cmp = []
    if worst_low:
        cmp.append(
            f"- up to 70 kPa: largest mean error {worst_low['mean_mm']:.2f} mm at "
            f"{worst_low['level_kpa']:g} kPa (paper: below {PAPER['fig6_below_mm_to_70']}"
            f" mm; 'less than {PAPER['fig6_low_pressure_mm']} mm' at low pressure)"
        )
        cmp.append(
            f"- up to 70 kPa: largest SD {sd_low['sd_mm']:.2f} mm at "
            f"{sd_low['level_kpa']:g} kPa (paper: {PAPER['fig6_max_sd_to_70'][1]} mm at "
            f"{PAPER['fig6_max_sd_to_70'][0]:g} kPa)"
        )
    if 80.0 in by:
        cmp.append(
            f"- 80 kPa: {by[80.0]['mean_mm']:.2f} mm, SD {by[80.0]['sd_mm']:.2f} mm "
            f"(paper: {PAPER['fig6_80_mean_mm']} mm, SD {PAPER['fig6_80_sd_mm']} mm)"
        )
    cmp.append(
        "- the trend (small to 70 kPa, a steep rise at 80 kPa) comes from the true arm's "
        "ballooning, whose parameters were FITTED to the paper's curve "
        "(armctl/data/true_arm.yaml): a reproduction of the shape, not evidence."
    )
    result = {"levels": rep["levels"], "n_trials": rep["n_trials"], "log": str(log)}
    if args.arm:
        from armctl.analysis.logdata import sha256_of
        from armctl.model import load_arm
        from armctl.replay.predict_only import predict_only

        re_log = out / "fig6_s_motion_repredicted.mcap"
        predict_only(
            log, re_log, load_arm(args.arm), source_sha256=sha256_of(log), force=True
        )
        rep2 = analyze_log(re_log)
        rows2 = [
            [f"{lv['level_kpa']:g}", lv["n"], lv["mean_mm"], lv["sd_mm"], lv["max_mm"]]
            for lv in rep2["levels"]
        ]
        lines += [
            "",
            f"## Re-predicted with {args.arm}",
            "",
            md_table(["level kPa", "n", "mean error mm", "SD mm", "max mm"], rows2),
        ]
        result["repredicted"] = rep2["levels"]
    lines += ["", "## Compared with the paper", "", *cmp, ""]
    (out / "fig6_location_error.md").write_text("\n".join(lines))
    (out / "fig6_location_error.json").write_text(json.dumps(result, indent=1))
    print("\n".join(lines))
    print(f"fig6 done in {time.perf_counter() - t0:.1f} s -> {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
