"""``armctl goto X Y Z``: closed-loop tip positioning with measured markers (docs/control.md).

Thin layer over :func:`armctl.control.run.prepare` / ``run_prepared``; heavy imports happen
inside the command.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import typer

from armctl.cli.common import JSON_HELP, emit
from armctl.cli.live_option import live_at_option, live_option, start_live_server
from armctl.cli.progress import quiet_option, showing

GOTO_HELP = """Put the tip at X Y Z (mm) with measured markers in the loop.

Starts open loop from IK, then iterates: wait for the regulators to settle and fresh tip
measurements, correct the pressures through the model's Jacobian refined from every observed
move (Broyden), each correction damped and inside every limit. It is a run: one MCAP log with
everything a run logs plus /control/target and /control/error, vented on every exit.
Negative coordinates are typed as values: armctl goto -20 10 150.

Exit codes: 0 within the tolerance (or an unreachable target's nearest point, with
"reachable": false), 1 the loop gave up (iteration limit, error no longer shrinking, timeout,
the tracker lost the tip) or any run fault, 2 invalid input, 130/143 interrupted.
"""


def _human(obj: dict[str, Any]):
    def show(con) -> None:  # con prints text as it is (no markup: armctl.cli.common.console)
        fe, oe = obj.get("final_error_mm"), obj.get("open_loop_error_mm")
        state = "converged" if obj["converged"] else (obj.get("stopped") or "stopped")
        if not obj["reachable"]:
            state += " (target NOT reachable: nearest point found)"
        con.print(f"goto {obj['target_mm']} mm: {state}, exit {obj['exit_code']}")
        if fe is not None:
            con.print(f"  error {fe:.3f} mm after {obj['iterations']} corrections "
                      f"(open loop {oe:.3f} mm)")
            con.print("  tip_mm " + " ".join(f"{v:.3f}" for v in obj["tip_mm"]))
            con.print("  pressures_kpa " + " ".join(f"{v:.2f}" for v in obj["pressures_kpa"]))
        if not obj["ok"]:
            con.print(f"  {obj['reason']}", style="red")
        if obj.get("learned"):
            con.print(f"  learned arm: {obj['learned']['path']}")
        con.print(f"  log: {obj['log']}")

    return show


def register(app: typer.Typer) -> None:
    @app.command(
        "goto",
        help=GOTO_HELP,
        short_help="Put the tip at X Y Z with markers in the loop.",
        context_settings={"ignore_unknown_options": True},
    )
    def goto(
        x: float = typer.Argument(..., metavar="X", help="Target x, mm."),
        y: float = typer.Argument(..., metavar="Y", help="Target y, mm."),
        z: float = typer.Argument(..., metavar="Z", help="Target z, mm."),
        tolerance_mm: float = typer.Option(0.5, "--tolerance-mm", help="Stop within this, mm."),
        max_iterations: int = typer.Option(15, "--max-iterations", help="Corrections at most."),
        tracker: str = typer.Option(
            "fake", "--tracker", help="Marker tracker: fake, stereo (needs --stereo, --cameras)."
        ),
        true_arm: Path = typer.Option(
            None, "--true-arm", help="True-arm file of the fake rig [default: built-in]."
        ),
        stereo: Path = typer.Option(
            None, "--stereo", help="stereo.yaml (armctl stereo calibrate) for --tracker stereo."
        ),
        cameras: str = typer.Option(
            None, "--cameras", help="The stereo tracker's cameras: fake, basler."
        ),
        camera_config: Path = typer.Option(None, "--camera-config", help="Camera config YAML."),
        camera_opt: list[str] = typer.Option(
            None, "--camera-opt", help="Camera option KEY=VALUE (repeatable)."
        ),
        backend: str = typer.Option("fake", "--backend", help="Pressure backend: fake, itv0030."),
        port: str = typer.Option(None, "--port", help="Serial port (itv0030 backend)."),
        backend_opt: list[str] = typer.Option(
            None, "--backend-opt", help="Backend option KEY=VALUE (repeatable)."
        ),
        rig: Path = typer.Option(None, "--rig", help="Rig file [default: built-in]."),
        arm: Path = typer.Option(None, "--arm", help="Arm file [default: built-in]."),
        rate: float = typer.Option(100.0, "--rate", help="Sample rate, Hz."),
        timeout_s: float = typer.Option(60.0, "--timeout-s", help="Give up after this, s."),
        hold_s: float = typer.Option(0.0, "--hold-s", help="Hold the reached point this long."),
        max_pressure_kpa: float = typer.Option(
            None, "--max-pressure-kpa", help="Command at most this [default: calibrated max]."
        ),
        max_step_kpa: float = typer.Option(
            2.0, "--max-step-kpa", help="Per-sample change (held to the rig's slew limit)."
        ),
        time_scale: float = typer.Option(
            1.0, "--time-scale", help="Below 1 speeds the fake rig up (fake backend only)."
        ),
        out: Path = typer.Option(
            None, "--out", help="MCAP log to write [default: runs/<UTC time>-goto.mcap]."
        ),
        learn: Path = typer.Option(
            None, "--learn", help="Write the arm file corrected by what the loop observed."
        ),
        force: bool = typer.Option(False, "--force", help="Replace an existing --out/--learn."),
        live: bool = live_option(),
        live_at: str = live_at_option(),
        quiet: bool = quiet_option(),
        as_json: bool = typer.Option(False, "--json", help=JSON_HELP),
    ) -> None:
        # lazy: start-up: loaded only when this command runs
        from armctl.control.run import GotoOptions, prepare, run_prepared
        from armctl.keyvalue import parse_key_values

        opts = GotoOptions(
            tolerance_mm=tolerance_mm, max_iterations=max_iterations, tracker=tracker,
            true_arm=true_arm, stereo=stereo, cameras=cameras, camera_config=camera_config,
            camera_opts=parse_key_values(camera_opt, "--camera-opt"), backend=backend, port=port,
            backend_opts=parse_key_values(backend_opt, "--backend-opt"),
            rig=rig, arm=arm, rate_hz=rate,
            out=out, force=force, timeout_s=timeout_s, hold_s=hold_s,
            max_pressure_kpa=max_pressure_kpa, max_step_kpa=max_step_kpa,
            time_scale=time_scale, learn=learn, command_line=["armctl", *sys.argv[1:]],
        )
        prep = prepare([x, y, z], opts)
        server = start_live_server(live, live_at, release=prep.observers)  # stopped by the run
        if showing(quiet):  # the bar's end is the timeout: ETA is an upper bound
            # lazy: start-up: loaded only when this command runs
            from armctl.cli.run_cmds import _RichProgress

            with _RichProgress(prep.schedule.max_samples, prep.loop.label) as bar:
                prep.opts.progress = bar
                res = run_prepared(prep, live=server)
        else:
            res = run_prepared(prep, live=server)
        obj = res.to_dict()
        obj["live"] = server.describe() if server is not None else None  # where it was served
        if not obj["ok"]:
            obj["error"] = obj["reason"]
        if as_json:
            emit(obj, True)
        else:
            # lazy: start-up: loaded only when this command runs
            from armctl.cli.common import console

            _human(obj)(console(stderr=not obj["ok"]))
        if res.exit_code != 0:
            raise typer.Exit(res.exit_code)
