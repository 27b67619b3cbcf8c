"""Fig. 5: pressure-length identification on the fake rig, and the fitted calibration.

Runs protocols/identification.yaml (segment 1 and segment 2 separately, chamber c1 at
40-80 kPa, five repetitions) on the fake rig with the fake tracker, derives the three chamber
lengths of the actuated segment from the segment-end markers (inverse kinematics per segment),
fits the monotone calibration with ``armctl calibrate`` and writes
experiments/out/fig5_identification.{png,md,json} and fig5_calibrated_arm.yaml (an arm file
that works with predict, run --arm and replay --predict-only).

    python experiments/fig5_identification.py [--quick]
"""

from __future__ import annotations

import json
import time

import numpy as np
from _common import PAPER, PROTOCOLS, md_table, parser, reduced_protocol, run_fake, setup_path


def main() -> int:
    args = parser(__doc__).parse_args()
    setup_path()
    from armctl.analysis.calibrate import calibrate
    from armctl.analysis.calibration_fit import read_lengths_csv
    from armctl.model import load_arm

    t0 = time.perf_counter()
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    proto = PROTOCOLS / "identification.yaml"
    if args.quick:
        proto = reduced_protocol(
            proto,
            out,
            {
                "repetitions: 5": "repetitions: 1",
                "levels_kpa: [40, 50, 60, 70, 80]": "levels_kpa: [40, 60, 80]",
            },
        )
    log = out / "fig5_identification.mcap"
    run_fake(proto, log, args.time_scale or 0.02)
    arm_out = out / "fig5_calibrated_arm.yaml"
    lengths = out / "fig5_lengths.csv"
    rep = calibrate(
        log, arm_out, plot=out / "fig5_identification.png", lengths_csv=lengths, force=True
    )
    rec = read_lengths_csv(lengths)
    model = load_arm(None)
    rows = []
    for seg in (1, 2):
        m = (rec.segment == seg) & (rec.chamber > 0)
        for lv in sorted(set(rec.pressure_kpa[m].tolist())):
            k = m & (rec.pressure_kpa == lv)
            act = rec.lengths_mm[k, rec.chamber[k][0] - 1]
            rest = rep["segments"][seg - 1]["rest_mm"]
            cal = model.config.segments[seg - 1].calibration.actuated
            built_in = float(np.interp(lv, cal.pressure_kpa, cal.length_mm))
            rows.append(
                [
                    seg,
                    f"{lv:g}",
                    int(k.sum()),
                    float(act.mean()),
                    # sample SD; undefined ('-') for one trial, never 0
                    float(act.std(ddof=1)) if k.sum() > 1 else None,
                    float((act.mean() - rest) / rest * 100),
                    built_in,
                ]
            )
    table = md_table(
        ["segment", "kPa", "n", "length mm", "SD mm", "elongation %", "built-in model mm"], rows
    )
    by = {(r[0], r[1]): r for r in rows}
    cmp = []
    for seg, key in ((1, "s1"), (2, "s2")):
        r = by.get((seg, "80"))
        if r:
            cmp.append(
                f"- segment {seg} at 80 kPa: {r[3]:.1f} mm, {r[5]:.1f} % elongation "
                f"(paper: {PAPER[f'len80_{key}_mm']} mm, {PAPER[f'elong80_{key}_pct']} %)"
            )
        r40, r80 = by.get((seg, "40")), by.get((seg, "80"))
        if r40 and r80:
            cmp.append(
                f"- segment {seg}: {r40[5] / r80[5] * 100:.0f} % of the 80 kPa "
                "elongation is reached by 40 kPa (paper: slow rise to 50 kPa, fast after)"
            )
    cmp.append(
        "- the fake rig's true arm is built on the built-in arm, whose curves pass through "
        "the paper's 80 kPa points by construction; differences come from the true arm's "
        "ballooning, the marker offset and noise, and the regulators settling within "
        "2 kPa. Segment 2 elongating more than segment 1 is the paper's finding, built in."
    )
    for s in rep["segments"]:
        cmp.append(
            f"- fit residual RMS, segment {s['segment']}: actuated "
            f"{s['actuated']['residual_rms_mm']:.2f} mm, passive "
            f"{s['passive']['residual_rms_mm']:.2f} mm"
        )
    lines = [
        "# Fig. 5: pressure-length identification (fake rig)",
        "",
        table,
        "",
        "## Compared with the paper",
        "",
        *cmp,
        "",
        f"Calibrated arm: {arm_out}",
        "",
    ]
    (out / "fig5_identification.md").write_text("\n".join(lines))
    (out / "fig5_identification.json").write_text(
        json.dumps({"calibration": rep, "table": rows}, indent=1, default=str)
    )
    print("\n".join(lines))
    print(f"fig5 done in {time.perf_counter() - t0:.1f} s -> {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
