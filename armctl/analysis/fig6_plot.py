"""The Fig. 6-like plot of ``armctl analyze --plot``, and when the paper's values apply.

Mean location error per level with +-1 SD error bars (sample SD over the group's trials; no bar
where n = 1, the SD being undefined), one series per commanded chamber set (and per direction,
``(up)`` / ``(down)``, in a hysteresis sweep), the y axis from 0. The trial count of each point
is written under the level on the x axis (``40`` / ``n=5``), where labels cannot overlap the
data or each other; series at the same level are spread a little apart so that their bars do
not cover each other. The legend sits below the axes, off the bars.

``--paper`` overlays the paper's reported values only when the log has an S-motion series:
one chamber of segment 1 and the other two of segment 2 pressurised together (the paper's
"S" motion, protocols/s-motion.yaml: s1c1 + s2c2 + s2c3) at one level of 40-80 kPa. Otherwise
:func:`paper_comparable` says why not, and ``analyze`` warns.
"""

from __future__ import annotations

import re
import textwrap
from pathlib import Path
from typing import Any

from armctl.outputs import save_figure

# The paper's Fig. 6 as its text reports it (S motion, five repetitions): the mean stays
# below 5.8 mm up to 70 kPa (largest SD 0.59 mm at 60 kPa); 39.5 mm, SD 3.32 mm at 80 kPa.
PAPER_FIG6 = {"below_mm_to_70": 5.8, "sd_60_mm": 0.59, "mean_80_mm": 39.5, "sd_80_mm": 3.32}

PAPER_LEVELS_KPA = (40.0, 80.0)  # the levels of the paper's Fig. 6
_CHAMBER = re.compile(r"s(\d+)c(\d+)")


def is_s_motion(chambers: list[str]) -> bool:
    """One chamber of segment 1 and the other two of segment 2, nothing else."""
    parsed = [_CHAMBER.fullmatch(str(c)) for c in chambers]
    if len(parsed) != 3 or not all(parsed):
        return False
    pairs = [(int(m.group(1)), int(m.group(2))) for m in parsed if m]
    s1 = {c for s, c in pairs if s == 1}
    s2 = {c for s, c in pairs if s == 2}
    return len(s1) == 1 and len(s2) == 2 and not (s1 & s2) and (s1 | s2) == {1, 2, 3}


def paper_comparable(groups: list[dict[str, Any]]) -> tuple[bool, str | None]:
    """(the paper's Fig. 6 applies, why not). It applies to S-motion groups (see the module
    doc) whose chambers share the point's level."""
    s_groups = [
        g
        for g in groups
        if is_s_motion(g["chambers"])
        and len({v for v in (g.get("levels_kpa") or [g["level_kpa"]]) if v is not None}) <= 1
        and PAPER_LEVELS_KPA[0] <= g["level_kpa"] <= PAPER_LEVELS_KPA[1]
    ]
    if s_groups:
        return True, None
    have = sorted({"+".join(g["chambers"]) or "no chamber" for g in groups})
    shown = ", ".join(have[:4]) + (f" and {len(have) - 4} more" if len(have) > 4 else "")
    return False, (
        "--paper: the paper's values are not drawn: its Fig. 6 is the S motion (one chamber "
        "of segment 1 and the other two of segment 2 at one level of 40-80 kPa, e.g. "
        f"s1c1+s2c2+s2c3 as in protocols/s-motion.yaml), and this log commanded {shown}"
    )


def _series(groups: list[dict[str, Any]]) -> dict[str, list[dict[str, Any]]]:
    out: dict[str, list[dict[str, Any]]] = {}
    for g in groups:
        what = "+".join(g["chambers"]) or "no chamber"
        levels = [v for v in (g.get("levels_kpa") or []) if v is not None]
        if len(set(levels)) > 1:  # a chamber set at different levels: a series of its own
            what = " + ".join(f"{c} {v:g}" for c, v in zip(g["chambers"], levels, strict=False))
            what += " kPa"
        name = (f"{g['sweep']}: " if g["sweep"] else "") + what
        if g.get("direction"):  # a hysteresis sweep: going up and going down, two series
            name += f" ({g['direction']})"
        out.setdefault(name, []).append(g)
    return out


def _n_text(ns: list[int]) -> str:
    lo, hi = min(ns), max(ns)
    return f"n={lo}" if lo == hi else f"n={lo}-{hi}"


def plot_groups(
    groups: list[dict[str, Any]],
    path: str | Path,
    title: str,
    *,
    paper: bool = False,
    force: bool = False,
) -> None:
    """Write the plot (see the module doc). ``paper``: overlay the paper's values (the caller
    checks :func:`paper_comparable` first)."""
    save_figure(fig6_figure(groups, title, paper=paper), path, force=force)


def fig6_figure(groups: list[dict[str, Any]], title: str, *, paper: bool = False) -> Any:
    """The plot's matplotlib figure (drawn, not saved)."""
    import matplotlib  # lazy: matplotlib (~0.5 s), only with --plot

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # lazy: after choosing the Agg backend

    series = _series(groups)
    many = len(series) > 8
    levels = sorted({float(g["level_kpa"]) for g in groups})
    gaps = [b - a for a, b in zip(levels, levels[1:], strict=False)]
    step = min(gaps) if gaps else 10.0
    # series at one level side by side, within a fifth of the closest levels' distance
    per_level: dict[float, list[str]] = {}
    for name, gs in series.items():
        for g in gs:
            per_level.setdefault(float(g["level_kpa"]), []).append(name)
    width = 0.2 * step

    fig, ax = plt.subplots(figsize=(6.4, 4.6), dpi=110, layout="constrained")
    top = 0.0
    drawn_x: list[float] = []
    for name, gs in series.items():
        xs: list[float] = []
        ys: list[float] = []
        es: list[float] = []
        for g in gs:
            lv = float(g["level_kpa"])
            here = per_level[lv]
            k = len(here)
            off = 0.0 if k == 1 or many else width * (here.index(name) / (k - 1) - 0.5)
            xs.append(lv + off)
            ys.append(g["mean_mm"])
            es.append(g["sd_mm"] if g["sd_mm"] is not None else 0.0)
            top = max(top, g["mean_mm"] + es[-1])
        drawn_x += xs
        ax.errorbar(
            xs,
            ys,
            yerr=es,
            marker="o",
            ms=3 if many else 5,
            capsize=3 if many else 4,
            lw=0.8 if many else 1.5,
            label=None if many else name,
        )
    if paper:
        top = max(top, PAPER_FIG6["mean_80_mm"] + PAPER_FIG6["sd_80_mm"])
        drawn_x.append(80.0 + (0.75 * width if 80.0 in per_level else 0.0))
        ax.errorbar(
            [drawn_x[-1]],  # beside the log's 80 kPa
            [PAPER_FIG6["mean_80_mm"]],
            yerr=[PAPER_FIG6["sd_80_mm"]],
            marker="s",
            color="0.4",
            ls="none",
            capsize=4,
            label="paper, 80 kPa (mean, SD)",
        )
        ax.hlines(
            PAPER_FIG6["below_mm_to_70"],
            40,
            70,
            colors="0.4",
            linestyles="--",
            label=f"paper: below {PAPER_FIG6['below_mm_to_70']} mm up to 70 kPa",
        )
    # the trial counts under each level's tick: never over the data, never over each other
    ticks = []
    if paper:  # the paper's levels get a tick too
        levels = sorted({*levels, 40.0, 80.0})
    for lv in levels:
        ns = [g["n"] for g in groups if float(g["level_kpa"]) == lv]
        ticks.append(f"{lv:g}\n{_n_text(ns)}" if ns else f"{lv:g}")
    ax.set_xticks(levels, ticks, fontsize=7 if len(levels) > 8 else 8)
    if len(levels) > 12:
        ax.tick_params(axis="x", labelrotation=90)
    ax.set_ylim(0.0, top * 1.08 if top > 0 else 1.0)
    xs_all = [*drawn_x, *levels]
    if paper:
        xs_all += [40.0, 80.0]
    lo, hi = min(xs_all), max(xs_all)
    margin = max(0.06 * (hi - lo), 0.5 * width, 1.0)
    ax.set_xlim(lo - margin, hi + margin)
    ax.set_xlabel("pressure level (kPa); n = trials per point")
    ax.set_ylabel("location error (mm)")
    fig.suptitle(title, fontsize=10)
    ax.grid(alpha=0.3)
    single = [g for g in groups if g["sd_mm"] is None]
    note = "error bars: \u00b11 SD (sample SD) over the trials of each point"
    if single:
        note += f"; no bar where n=1 ({len(single)} point(s): SD undefined)"
    if many:
        note += f"; {len(series)} chamber sets (no legend)"
    ax.set_title(textwrap.fill(note, 110), fontsize=7, color="0.3")
    handles, labels = ax.get_legend_handles_labels()
    if handles:
        fig.legend(
            handles,
            labels,
            loc="outside lower center",
            ncol=1 if max(len(t) for t in labels) > 40 else 2,
            fontsize=7,
            frameon=False,
        )
    fig.canvas.draw()  # lay out (constrained layout) so that positions can be read
    return fig
