"""Fig. 6 redone closed loop: open-loop against closed-loop tip error per pressure level.

The paper's Fig. 6 configuration (protocols/s-motion.yaml: s1c1, s2c2 and s2c3 at 40, 50, 60,
70 and 80 kPa): at each level the target is the tip the MODEL predicts for that configuration,
i.e. where an open-loop user expects the tip. Each target is one ``goto`` run on the fake rig
with the fake tracker (the simulated true arm: ballooning, marker offset, Table I noise):
iteration 0 is the open-loop start (IK started at the S-motion pressures, so it commands
them: the paper's situation), the last is where the
closed loop ends. Errors are the tracker's averaged measurement against the target.
Writes experiments/out/fig6_closed_loop.{png,md,json}.

    python experiments/fig6_closed_loop.py [--quick] [--repetitions 3]
"""

from __future__ import annotations

import json
import time

import numpy as np
from _common import md_table, parser, sample_sd, setup_path

LEVELS_KPA = (40.0, 50.0, 60.0, 70.0, 80.0)
S_CHAMBERS = (0, 4, 5)  # s1c1, s2c2, s2c3


def main() -> int:
    ap = parser(__doc__)
    ap.add_argument("--repetitions", type=int, default=3)
    args = ap.parse_args()
    setup_path()
    from armctl.control import goto
    from armctl.model import load_arm

    t0 = time.perf_counter()
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    reps = 1 if args.quick else args.repetitions
    ts = args.time_scale or 0.25
    arm = load_arm()
    rows, result = [], []
    for level in LEVELS_KPA:
        p = np.zeros(arm.n_chambers)
        p[list(S_CHAMBERS)] = level
        target = arm.tips_from_pressures(p)
        runs = []
        for r in range(reps):
            log = out / f"fig6_closed_loop_{level:g}_{r}.mcap"
            res = goto(target, arm=arm, out=log, force=True, time_scale=ts, rate_hz=200.0,
                       install_signals=False, ik_start_kpa=p)  # open loop = the S pressures
            d = res.to_dict()
            runs.append({k: d[k] for k in ("exit_code", "stopped", "converged", "reachable",
                                            "open_loop_error_mm", "final_error_mm",
                                            "iterations", "time_to_converge_s")})
            log.unlink(missing_ok=True)
        # a run that never measured the tip has no error (None): left out of the figures
        ol = [x["open_loop_error_mm"] for x in runs if x["open_loop_error_mm"] is not None]
        cl = [x["final_error_mm"] for x in runs if x["final_error_mm"] is not None]
        it = [x["iterations"] for x in runs]
        conv = sum(x["converged"] for x in runs)
        result.append({"level_kpa": level, "target_mm": target.tolist(), "runs": runs})
        stops = sorted({x["stopped"] for x in runs})
        ol_mean = float(np.mean(ol)) if ol else None
        cl_mean = float(np.mean(cl)) if cl else None
        # sample SD as analyze reports it: undefined (None, '-') for one run
        rows.append([f"{level:g}", len(runs), ol_mean, sample_sd(ol),
                     cl_mean, float(np.max(cl)) if cl else None, float(np.median(it)),
                     f"{conv}/{len(runs)}", ", ".join(stops)])
        print(f"{level:g} kPa: open loop {_mm(ol_mean)} mm, closed loop {_mm(cl_mean)} mm "
              f"({conv}/{len(runs)} converged)", flush=True)
    table = md_table(["level kPa", "n", "open-loop mean mm", "open-loop SD mm",
                      "closed-loop mean mm", "closed-loop max mm", "iterations (median)",
                      "converged", "stopped"], rows)
    lines = [
        "# Fig. 6 closed loop (fake rig, simulated true arm)", "",
        "Target: the model's tip for the S-motion configuration at each level; tolerance "
        "0.5 mm; errors measured by the fake tracker (averaged markers). \"nearest\": the "
        "target is outside what the simulated arm can reach (its ballooning bends it less than "
        "the model predicts), the loop stops at the nearest point it found.", "", table,
    ]
    _plot(rows, out / "fig6_closed_loop.png")
    (out / "fig6_closed_loop.md").write_text("\n".join(lines))
    (out / "fig6_closed_loop.json").write_text(json.dumps(result, indent=1))
    print("\n".join(lines))
    print(f"fig6 closed loop done in {time.perf_counter() - t0:.1f} s -> {out}")
    return 0


def _mm(v: float | None) -> str:
    return "-" if v is None else f"{v:.2f}"


def _plot(rows: list[list], path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    lv = [float(r[0]) for r in rows]
    fig, ax = plt.subplots(figsize=(6, 4), dpi=100)
    nan = float("nan")  # a level without a figure is a gap; no bar where the SD is undefined
    ax.errorbar(lv, [nan if r[2] is None else r[2] for r in rows],
                yerr=[0.0 if r[3] is None else r[3] for r in rows], marker="o", capsize=3,
                label="open loop (model IK)")
    ax.plot(lv, [nan if r[4] is None else r[4] for r in rows], marker="s",
            label="closed loop (goto, mean)")
    ax.axhline(1.0, color="grey", ls="--", lw=0.8, label="1 mm")
    ax.set_yscale("log")
    ax.set_xlabel("pressure level kPa (s1c1, s2c2, s2c3)")
    ax.set_ylabel("tip error mm")
    ax.set_title("Fig. 6 redone closed loop (fake rig)")
    ax.grid(True, which="both", lw=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


if __name__ == "__main__":
    raise SystemExit(main())
