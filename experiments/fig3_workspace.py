"""Fig. 3: workspace of one segment and of the two-segment arm.

Two views: the kinematic model's workspace (the paper's simulation: the pressure box sampled,
armctl.model.workspace) and the workspace MEASURED on the fake rig (protocols/workspace-sweep
.yaml with the fake tracker: tip markers at every capture). Writes
experiments/out/fig3_workspace.{png,md,json}.

    python experiments/fig3_workspace.py [--quick]
"""

from __future__ import annotations

import json
import time

import numpy as np
from _common import PAPER, PROTOCOLS, md_table, parser, reduced_protocol, run_fake, setup_path


def _plot(clouds: dict[str, np.ndarray], path) -> None:  # noqa: ANN001
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from armctl.model.workspace import cloud_3d

    fig = plt.figure(figsize=(14, 4.8), dpi=100)
    for k, (title, pts) in enumerate(clouds.items()):
        ax = fig.add_subplot(1, len(clouds), k + 1, projection="3d")
        cloud_3d(fig, ax, pts, title)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def main() -> int:
    args = parser(__doc__).parse_args()
    setup_path()
    from armctl.analysis.location_error import trial_windows
    from armctl.analysis.logdata import load_run
    from armctl.model import load_arm
    from armctl.model import workspace as ws

    t0 = time.perf_counter()
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    arm = load_arm(None)
    n = 3000 if args.quick else 30000
    rng = np.random.default_rng(0)
    lo, hi = arm.pressure_range_kpa()
    p1 = np.zeros((n, 6))
    p1[:, :3] = lo[:3] + (hi[:3] - lo[:3]) * rng.random((n, 3))
    # segment 1's end frame point (where the paper's Fig. 3(a) single segment ends)
    single_end = np.asarray(arm.forward_pressures(p1).frames)[:, 0, :3, 3]
    _, double, m2 = ws.compute(arm, samples=n, seed=1)
    m1 = ws.metrics(single_end)

    proto = PROTOCOLS / "workspace-sweep.yaml"
    if args.quick:
        proto = reduced_protocol(
            proto,
            out,
            {
                "levels_kpa: [20, 40, 60, 80]": "levels_kpa: [40, 80]",
                "levels_kpa: [40, 60, 80]": "levels_kpa: [80]",
            },
        )
    log = out / "fig3_workspace_sweep.mcap"
    run_fake(proto, log, args.time_scale or 0.02)
    data, _ = load_run(log)
    wins = trial_windows(data.steps, data.captures, data.rate_hz, int(data.command.sample[-1]) + 1)
    tip = data.markers["tip"]
    measured, groups = [], []
    for w in wins:
        a, b = np.searchsorted(tip.sample, w.start), np.searchsorted(tip.sample, w.end)
        if b <= a:  # a short window between two tracker samples: take the nearest one
            a = int(np.clip(np.searchsorted(tip.sample, w.start), 1, len(tip.sample)) - 1)
            b = a + 1
        measured.append(tip.values[a:b].mean(axis=0))
        groups.append(str(w.tags.get("sweep")))
    measured = np.array(measured)
    assert len(measured) == len(data.captures), "one measured tip per capture of the log"
    mm = ws.metrics(measured)
    _plot(
        {
            "model: segment 1 alone (end of s1)": single_end,
            "model: two segments (tip)": double,
            f"fake rig: measured tips ({len(measured)} of {len(data.captures)} captures)": measured,
        },
        out / "fig3_workspace.png",
    )
    rows = [
        [
            "model, segment 1 alone",
            *[float(v) for v in m1["size_mm"]],
            m1["outer_reach_radius_mm"],
            m1["hollow"]["radius_mm"] * 2,
        ],
        [
            "model, two segments",
            *[float(v) for v in m2["size_mm"]],
            m2["outer_reach_radius_mm"],
            m2["hollow"]["radius_mm"] * 2,
        ],
        [
            "fake rig, measured tips",
            *[float(v) for v in mm["size_mm"]],
            mm["outer_reach_radius_mm"],
            mm["hollow"]["radius_mm"] * 2,
        ],
    ]
    table = md_table(
        ["cloud", "dx mm", "dy mm", "dz mm", "outer reach mm", "hollow diameter mm"], rows
    )
    sx, sy, sz = PAPER["single_segment_size_mm"]
    cmp = [
        f"- one segment: model extent {m1['size_mm'][0]:.0f} x {m1['size_mm'][1]:.0f} x "
        f"{m1['size_mm'][2]:.0f} mm (paper: about {sx:g} x {sy:g} x {sz:g} mm, part of a "
        "sphere surface with thickness from elongation)",
        f"- two segments: model extent {m2['size_mm'][0]:.0f} x {m2['size_mm'][1]:.0f} mm "
        f"across, hollow {m2['hollow']['radius_mm'] * 2:.0f} mm (paper: about "
        f"{PAPER['two_segment_diameter_mm']:g} mm across, hollow about "
        f"{PAPER['two_segment_hollow_mm']:g} mm)",
        "- the scale differs from the paper on purpose: the paper gives no chamber offset d and "
        "its figure's scale does not follow from its own chamber lengths (docs/rig.md); "
        "the built-in arm assumes d = 12 mm and was NOT tuned to Fig. 3. The shape (a curved "
        "shell for one segment, a hollow around the axis for two) is what compares.",
        f"- the measured cloud is the sweep's {len(measured)} capture points (single chambers, "
        "adjacent pairs, cross-segment pairs), seen through the true arm's ballooning and "
        "marker noise.",
    ]
    lines = ["# Fig. 3: workspace", "", table, "", "## Compared with the paper", "", *cmp, ""]
    (out / "fig3_workspace.md").write_text("\n".join(lines))
    (out / "fig3_workspace.json").write_text(
        json.dumps({"model_single_segment": m1, "model_two_segments": m2, "measured": mm}, indent=1)
    )
    print("\n".join(lines))
    print(f"fig3 done in {time.perf_counter() - t0:.1f} s -> {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
