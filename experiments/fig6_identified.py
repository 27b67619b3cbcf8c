"""Fig. 6 redone with the identified model next to the paper's model and the closed loop.

1. protocols/identification.yaml on the fake rig; ``armctl calibrate`` (the marker fit, with
   its held-out validation) identifies the arm from its log;
2. protocols/s-motion.yaml on the fake rig (the same true arm, a run the fit never saw);
3. the location error of each capture (the predicted tip at the capture's mean measured
   pressures against the mean tip marker, as ``armctl analyze``) with the paper's model (the
   built-in arm) and with the identified arm, per level: mean and SD over the repetitions,
   next to the paper's Fig. 6 figures and the measurement floor (the fake rig's true arm at
   the same measured pressures against the same markers: the noise no model can beat);
4. the closed loop at each level, as experiments/fig6_closed_loop.py runs it (``armctl
   goto`` on the fake rig with the fake tracker, the library's :func:`armctl.control.goto`):
   the target is the tip the identified arm predicts at the mean measured pressures of the
   level's S-motion captures (a tip the arm reached with those commands), the loop starts
   open loop at the level's commanded pressures (IK started there) and corrects from the
   tracker; its error is the tracker's averaged tip against the target when the loop stops
   (tolerance 0.5 mm).

Writes experiments/out/fig6_identified.{png,md,json} and fig6_identified_arm.yaml.
``--quick``: both protocols ten times faster (fewer marker samples per capture), the closed
loop's fake rig faster too.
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
    goto_ts = 0.1 if a.quick else 0.25
    for lv in sorted(set(level[level > 0])):
        sel = level == lv
        target = arm.tips_from_pressures(caps.pressures_kpa[sel].mean(axis=0))
        r = {
            "level_kpa": float(lv),
            "n": int(sel.sum()),
            "paper_model_mean_mm": float(e_paper[sel].mean()),
            "paper_model_sd_mm": sample_sd(e_paper[sel].tolist()),
            "identified_mean_mm": float(e_id[sel].mean()),
            "identified_sd_mm": sample_sd(e_id[sel].tolist()),
            "floor_mean_mm": float(e_floor[sel].mean()),
            **_closed_loop(target, arm, cmd[sel][0], out / f"goto_{lv:g}.mcap", goto_ts),
        }
        res.append(r)
        rows.append([f"{lv:g}", r["n"], *list(r.values())[2:8], r["closed_loop_stopped"]])
    table = md_table(
        ["level kPa", "n", "paper's model mean", "SD", "identified mean", "SD", "floor",
         "closed loop", "stopped"], rows,
    )  # fmt: skip
    note = (
        f"Paper (Fig. 6, its model on its arm): below {PAPER['fig6_below_mm_to_70']} mm up to "
        f"70 kPa, {PAPER['fig6_80_mean_mm']} mm (SD {PAPER['fig6_80_sd_mm']}) at 80 kPa.\n"
        "Closed loop: goto (the identified arm's IK, the fake tracker, tolerance 0.5 mm) to the "
        "identified arm's tip at the level's mean measured S-motion pressures, started open "
        "loop at its commanded pressures; its "
        "error is the tracker's averaged tip against that target when the loop stops.\n"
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
    for off, key, lab in ((-0.27, "paper_model", "paper's model (built-in arm)"),
                          (0.0, "identified", "identified from markers")):  # fmt: skip
        ax.bar(x + off, [r[f"{key}_mean_mm"] for r in res], 0.27, label=lab,
               yerr=[r[f"{key}_sd_mm"] or 0.0 for r in res], capsize=3)  # fmt: skip
    nan = float("nan")  # a loop that never measured the tip has no bar
    ax.bar(x + 0.27, [nan if r["closed_loop_mm"] is None else r["closed_loop_mm"] for r in res],
           0.27, label="closed loop (goto, identified arm)")  # fmt: skip
    ax.axhline(PAPER["fig6_below_mm_to_70"], color="k", ls=":", lw=1,
               label=f"paper: below {PAPER['fig6_below_mm_to_70']} mm to 70 kPa")  # fmt: skip
    ax.set_xticks(x, [f"{r['level_kpa']:g}" for r in res])
    ax.set_xlabel("pressure level (kPa), S-motion")
    ax.set_ylabel("tip error (mm): location (models), to the target (loop)")
    ax.set_yscale("log")
    ax.set_title("Fig. 6 redone: paper's model, identified model, closed loop (fake rig)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "fig6_identified.png", dpi=100)
    print(f"-> {out / 'fig6_identified.png'}")


def _closed_loop(target_mm, arm, p_kpa, log, time_scale: float) -> dict:
    """One goto to ``target_mm`` with ``arm``'s IK, started open loop at the commanded
    pressures ``p_kpa`` (its log is not kept): the error when the loop stops, its iterations
    and why it stopped."""
    from armctl.control import goto

    res = goto(target_mm, arm=arm, out=log, force=True,
               time_scale=time_scale, rate_hz=200.0, install_signals=False,
               ik_start_kpa=p_kpa).to_dict()  # fmt: skip
    log.unlink(missing_ok=True)
    return {
        "closed_loop_mm": res["final_error_mm"],
        "closed_loop_open_loop_mm": res["open_loop_error_mm"],
        "closed_loop_iterations": res["iterations"],
        "closed_loop_stopped": res["stopped"],
    }


if __name__ == "__main__":
    main()
