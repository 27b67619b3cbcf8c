"""Model commands: ``armctl predict``, ``reach``, ``workspace`` and ``arm show``.

Only typer is imported at module level; numpy and the model load inside the commands.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from armctl.cli.common import FORCE_HELP, JSON_HELP, emit
from armctl.cli.predict_cmd import _human_predict, _load, predict_cmd
from armctl.errors import InputError

ARM_HELP = "Arm description YAML (default: the built-in two-segment arm of the paper)."

PREDICT_HELP = """Predict the tip position (mm) from chamber pressures or lengths.

Pressures are kPa, lengths mm, segment-major: s1c1,s1c2,s1c3,s2c1,... Pressures go through
the arm's calibration (never extrapolated: outside the table is an error, exit 2), then the
piecewise-constant-curvature model. Example: armctl predict --pressures 40,0,0,0,50,0
"""

REACH_HELP = """Chamber pressures (kPa) that put the tip at X Y Z (mm), within the calibrated range.

Negative coordinates are typed as values: armctl reach -12.5 3 150. A target the arm cannot
reach gets the nearest reachable point found, with "reachable": false; that is an answer,
not an error (exit 0). --objective min-pressure: among the pressures that reach the target,
the least total pressure (e.g. one chamber per segment instead of all six).
"""

WORKSPACE_HELP = """Sample the pressure space and report the tip cloud's extent, outer reach
and the hollow around the axis; optionally plot it (PNG).
"""

SHOW_HELP = "Show an arm description: geometry, calibrated ranges and calibration tables."


def reach_cmd(x: float, y: float, z: float, arm_path: Path | None, tol_mm: float,
              starts: int, objective: str = "any") -> dict[str, Any]:
    import math  # lazy: start-up: loaded only when this command runs

    from armctl.model.ik import OBJECTIVES  # lazy: start-up: loaded only when this command runs

    for name, v in (("X", x), ("Y", y), ("Z", z)):
        if not math.isfinite(v):
            raise InputError(f"{v} is not a finite number", field=name)
    if not (tol_mm > 0 and math.isfinite(tol_mm)):
        raise InputError("must be a positive number (mm)", field="--tol")
    if starts < 1:
        raise InputError("must be at least 1", field="--starts")
    if objective not in OBJECTIVES:
        raise InputError(f"choose one of {', '.join(OBJECTIVES)}", field="--objective")
    arm = _load(arm_path)
    res = arm.reach([x, y, z], tol_mm=tol_mm, starts=starts, objective=objective)
    out = res.to_dict()
    out["chambers"] = arm.chamber_names
    out["arm"] = {"name": arm.config.name, "source": arm.source}
    return out


def _human_reach(obj: dict[str, Any]):
    def show(con) -> None:
        state = "reachable" if obj["reachable"] else "NOT reachable: nearest point found"
        con.print(
            f"target {obj['target_mm']} mm -> {state} (residual {obj['residual_mm']:.3g} mm, "
            f"{obj['iterations']} iterations)"
        )
        con.print(f"objective {obj['objective']}: total pressure "
                  f"{obj['total_pressure_kpa']:.3f} kPa")
        con.print("tip_mm " + " ".join(f"{v:.4f}" for v in obj["tip_mm"]))
        con.print(
            "pressures_kpa "
            + "  ".join(f"{n}={v:.3f}" for n, v in zip(obj["chambers"], obj["pressures_kpa"],
                                                       strict=True))
        )

    return show


def workspace_cmd(samples: int, method: str, seed: int, plot: Path | None,
                  arm_path: Path | None, force: bool = False) -> dict[str, Any]:
    from armctl.model import workspace  # lazy: start-up: loaded only when this command runs
    from armctl.outputs import check_output

    if plot is not None:
        check_output(plot, "--plot", force=force, suffix=".png")
    if samples < 1:
        raise InputError("must be at least 1", field="--samples")
    if samples > 5_000_000:
        raise InputError("at most 5000000 samples", field="--samples")
    if method not in workspace.METHODS:
        raise InputError(f"choose one of {', '.join(workspace.METHODS)}", field="--method")
    arm = _load(arm_path)
    _, tips, info = workspace.compute(arm, samples=samples, method=method, seed=seed)
    if plot is not None:
        workspace.plot(tips, plot, info, title=arm.config.name, force=force)
        info["plot"] = str(plot)
    else:
        info["plot"] = None
    info["arm"] = {"name": arm.config.name, "source": arm.source}
    return info


def _human_workspace(obj: dict[str, Any]):
    def show(con) -> None:
        from rich.table import Table  # lazy: start-up: loaded only when this command runs

        # lazy: start-up: loaded only when this command runs
        from armctl.model.workspace import decimals

        u = obj["uncertainty_mm"]

        def fig(v: float, key: str) -> str:
            d = decimals(u[key])
            shown = round(u[key], d)
            return f"{v:.{d}f}" + (f" (+-{shown:.{d}f})" if shown > 0 else "")

        t = Table("metric", "value", "configuration (kPa)")
        ex = obj["extremes"]

        def conf(name: str) -> str:
            return ",".join(f"{p:.3g}" for p in ex[name]["pressures_kpa"])

        for k in "xyz":
            lo, hi = obj["extent_mm"][k]
            t.add_row(f"extent {k} min mm", fig(lo, f"extent_{k}_min_mm"), conf(f"{k}_min"))
            t.add_row(f"extent {k} max mm", fig(hi, f"extent_{k}_max_mm"), conf(f"{k}_max"))
        for key, label, name in (
            ("outer_reach_radius_mm", "outer reach radius mm (from base)", "outer_reach"),
            ("inner_reach_radius_mm", "inner reach radius mm (from base)", "inner_reach"),
            ("radial_reach_mm", "radial reach mm (from axis)", "radial_reach"),
        ):
            t.add_row(label, fig(obj[key], key), conf(name))
        h = obj["hollow"]
        if h["z_range_mm"] is None:
            t.add_row("hollow around the axis", "none (the tip reaches the axis)", "")
        else:
            t.add_row("hollow around the axis: radius mm",
                      f"{fig(h['radius_mm'], 'hollow_radius_mm')} at z = {h['centre_mm'][2]:.1f}",
                      "")
            t.add_row("hollow from z .. to z mm",
                      f"{h['z_range_mm'][0]:.1f} .. {h['z_range_mm'][1]:.1f} "
                      f"(slices of {h['slice_mm']:.1f} mm)", "")
        smp = obj["sampling"]
        how = (
            f"{smp['corners']} corners, {smp['faces']} on faces, {smp['interior']} inside"
            if "corners" in smp else f"{smp['grid_levels']} levels per chamber"
        )
        t.add_row("tips", f"{obj['count']} ({obj['method']}: {how})", "")
        if obj.get("plot"):
            t.add_row("plot", obj["plot"], "")
        con.print(t)
        if obj["method"] == "random":
            con.print("(+-: how far the figure moves when half the random samples are left out)")

    return show


def arm_show_cmd(arm_path: Path | None) -> dict[str, Any]:
    arm = _load(arm_path)
    out = arm.describe_dict()
    out["config"] = arm.config.model_dump(mode="json")
    return out


def _human_arm(obj: dict[str, Any]):
    def show(con) -> None:
        from rich.table import Table  # lazy: start-up: loaded only when this command runs

        con.print(f"arm {obj['name']} ({obj['source']}): {obj['n_segments']} segments, "
                  f"{obj['n_chambers']} chambers")
        t = Table("segment", "chambers", "d mm", "angles deg", "rest mm", "dead mm",
                  "range kPa")
        for s in obj["segments"]:
            t.add_row(s["name"], ",".join(s["chambers"]), f"{s['chamber_offset_mm']:g}",
                      "/".join(f"{a:g}" for a in s["chamber_angles_deg"]),
                      "/".join(f"{v:g}" for v in s["rest_lengths_mm"]),
                      f"{s['dead_length_mm']:g}",
                      f"{s['pressure_range_kpa'][0]:g}..{s['pressure_range_kpa'][1]:g}")
        con.print(t)
        for s, cfg in zip(obj["segments"], obj["config"]["segments"], strict=True):
            cal = Table(f"{s['name']} kPa", "actuated mm", "passive mm")
            act = cfg["calibration"]["actuated"]
            pas = cfg["calibration"].get("passive")
            pas_map = dict(zip(pas["pressure_kpa"], pas["length_mm"], strict=True)) if pas else {}
            for p, v in zip(act["pressure_kpa"], act["length_mm"], strict=True):
                pv = pas_map.get(p)
                cal.add_row(f"{p:g}", f"{v:g}", "-" if pv is None else f"{pv:g}")
            con.print(cal)

    return show


def register(app: typer.Typer) -> None:
    @app.command(
        "predict",
        help=PREDICT_HELP,
        short_help="Tip position (mm) from chamber pressures or lengths.",
    )
    def predict(
        pressures: str | None = typer.Option(
            None, "--pressures", help="Chamber pressures, kPa, comma-separated, segment-major."
        ),
        lengths: str | None = typer.Option(
            None, "--lengths", help="Chamber lengths, mm, comma-separated, segment-major."
        ),
        arm: Path | None = typer.Option(None, "--arm", help=ARM_HELP),
        as_json: bool = typer.Option(False, "--json", help=JSON_HELP),
    ) -> None:
        obj = predict_cmd(pressures, lengths, arm)
        emit(obj, as_json, _human_predict(obj))

    @app.command(
        "reach",
        help=REACH_HELP,
        short_help="Chamber pressures that put the tip at X Y Z (IK).",
        context_settings={"ignore_unknown_options": True},
    )
    def reach(
        x: float = typer.Argument(..., metavar="X", help="Target x, mm."),
        y: float = typer.Argument(..., metavar="Y", help="Target y, mm."),
        z: float = typer.Argument(..., metavar="Z", help="Target z, mm."),
        arm: Path | None = typer.Option(None, "--arm", help=ARM_HELP),
        tol: float = typer.Option(
            1e-3, "--tol", help="Residual (mm) at or below which the target counts as reached."
        ),
        starts: int = typer.Option(
            4, "--starts", help="Starting points of the first round (nearest table samples)."
        ),
        objective: str = typer.Option(
            "any", "--objective",
            help="any (the first solution found) or min-pressure (the least total pressure).",
        ),
        as_json: bool = typer.Option(False, "--json", help=JSON_HELP),
    ) -> None:
        obj = reach_cmd(x, y, z, arm, tol, starts, objective)
        emit(obj, as_json, _human_reach(obj))

    @app.command(
        "workspace", help=WORKSPACE_HELP, short_help="The tip cloud: extent, outer reach, hollow."
    )
    def workspace(
        samples: int = typer.Option(20000, "--samples", help="Number of pressure samples."),
        method: str = typer.Option("random", "--method", help="random (seeded) or grid."),
        seed: int = typer.Option(0, "--seed", help="Seed of the random sampling."),
        plot: Path | None = typer.Option(None, "--plot", help="Write a PNG plot here."),
        arm: Path | None = typer.Option(None, "--arm", help=ARM_HELP),
        force: bool = typer.Option(False, "--force", help=FORCE_HELP),
        as_json: bool = typer.Option(False, "--json", help=JSON_HELP),
    ) -> None:
        obj = workspace_cmd(samples, method, seed, plot, arm, force)
        emit(obj, as_json, _human_workspace(obj))

    arm_app = typer.Typer(
        help="Inspect arm descriptions.",
        short_help="Inspect arm descriptions.",
        no_args_is_help=True,
    )

    @arm_app.command(
        "show", help=SHOW_HELP, short_help="An arm's geometry, ranges and calibration tables."
    )
    def show(
        arm: Path | None = typer.Option(None, "--arm", help=ARM_HELP),
        as_json: bool = typer.Option(False, "--json", help=JSON_HELP),
    ) -> None:
        obj = arm_show_cmd(arm)
        emit(obj, as_json, _human_arm(obj))

    app.add_typer(arm_app, name="arm")
