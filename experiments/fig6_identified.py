"""Fig. 6 redone with the identified model next to the paper's model (fake rig).

1. protocols/identification.yaml on the fake rig; ``armctl calibrate`` (the marker fit, with
   its held-out validation) identifies the arm from its log;
2. protocols/s-motion.yaml on the fake rig (the same true arm, a run the fit never saw);
3. the location error of each capture (the predicted tip at the capture's mean measured
   pressures against the mean tip marker, as ``armctl analyze``) with the paper's model (the
   built-in arm) and with the identified arm, per level: mean and SD over the repetitions,
   next to the paper's Fig. 6 figures and the measurement floor (the fake rig's true arm at
   the same measured pressures against the same markers: the noise no model can beat).

Writes experiments/out/fig6_identified.{png,md,json} and fig6_identified_arm.yaml.
``--quick``: both protocols ten times faster (fewer marker samples per capture).
"""

from __future__ import annotations

import json

import numpy as np
from _common import PAPER, PROTOCOLS, md_table, parser, run_fake, sample_sd, setup_path


def main() -> None:
    ap = parser(__doc__)
    a = ap.parse_args()
    setup_path()
    from armctl.analysis.calibrate import calibrate
    from armctl.analysis.identify_data import captures_from_log
    from armctl.analysis.identify_fit import tip_errors
    from armctl.model import load_arm
    from armctl.sim.truearm import load_true_arm

    out = a.out
    out.mkdir(parents=True, exist_ok=True)
    ts = a.time_scale or (0.01 if a.quick else 0.03)
    ident, smo = out / "fig6_identified_ident.mcap", out / "fig6_identified_s.mcap"
    run_fake(PROTOCOLS / "identification.yaml", ident, ts)
    run_fake(PROTOCOLS / "s-motion.yaml", smo, ts)
    arm_out = out / "fig6_identified_arm.yaml"
    rep = calibrate(ident, arm_out, method="markers", force=True)
    print(
        f"identified from {rep['captures']} captures in {rep['fit_seconds']:.1f} s; held-out "
        f"check: {'worse groups ' + str(rep['worse_groups']) if rep['worse_groups'] else 'passed'}"
    )
    paper_arm, arm = load_arm(), load_arm(arm_out)
    caps, _ = captures_from_log(smo, paper_arm)
    cmd = caps.commanded_kpa if caps.commanded_kpa is not None else caps.pressures_kpa
    level = np.round(cmd.max(axis=1))
    e_paper, e_id = tip_errors(paper_arm, caps), tip_errors(arm, caps)
    true_tip = load_true_arm().positions(caps.pressures_kpa)[:, -1]
    e_floor = np.linalg.norm(true_tip - caps.mean_markers()[:, -1], axis=-1)
    rows, res = [], []
    for lv in sorted(set(level[level > 0])):
        sel = level == lv
        r = {
            "level_kpa": float(lv),
            "n": int(sel.sum()),
            "paper_model_mean_mm": float(e_paper[sel].mean()),
            "paper_model_sd_mm": sample_sd(e_paper[sel].tolist()),
            "identified_mean_mm": float(e_id[sel].mean()),
            "identified_sd_mm": sample_sd(e_id[sel].tolist()),
            "floor_mean_mm": float(e_floor[sel].mean()),
        }
        res.append(r)
        rows.append([f"{lv:g}", r["n"], *list(r.values())[2:]])
    table = md_table(
        ["level kPa", "n", "paper's model mean", "SD", "identified mean", "SD", "floor"], rows
    )
    note = (
        f"Paper (Fig. 6, its model on its arm): below {PAPER['fig6_below_mm_to_70']} mm up to "
        f"70 kPa, {PAPER['fig6_80_mean_mm']} mm (SD {PAPER['fig6_80_sd_mm']}) at 80 kPa.\n"
    )
    (out / "fig6_identified.md").write_text(
        "# Fig. 6 with the identified model (fake rig, location error in mm)\n\n" + table + "\n"
        + note
    )  # fmt: skip
    (out / "fig6_identified.json").write_text(json.dumps({"levels": res, "calibrate": {
        k: rep[k] for k in ("captures", "fit_seconds", "worse_groups", "held_parameters")
    }}, indent=1))  # fmt: skip
    print(table + note)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x = np.arange(len(res))
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for off, key, lab in ((-0.2, "paper_model", "paper's model (built-in arm)"),
                          (0.2, "identified", "identified from markers")):  # fmt: skip
        ax.bar(x + off, [r[f"{key}_mean_mm"] for r in res], 0.4, label=lab,
               yerr=[r[f"{key}_sd_mm"] or 0.0 for r in res], capsize=3)  # fmt: skip
    ax.axhline(PAPER["fig6_below_mm_to_70"], color="k", ls=":", lw=1,
               label=f"paper: below {PAPER['fig6_below_mm_to_70']} mm to 70 kPa")  # fmt: skip
    ax.set_xticks(x, [f"{r['level_kpa']:g}" for r in res])
    ax.set_xlabel("pressure level (kPa), S-motion")
    ax.set_ylabel("location error (mm)")
    ax.set_yscale("log")
    ax.set_title("Fig. 6 redone: the paper's model against the identified model (fake rig)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "fig6_identified.png", dpi=100)
    print(f"-> {out / 'fig6_identified.png'}")


if __name__ == "__main__":
    main()
