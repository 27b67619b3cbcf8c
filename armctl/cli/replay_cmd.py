"""``armctl replay LOG.mcap``: re-drive a recorded run, or recompute its predictions.

Thin layer over :mod:`armctl.replay.drive` and :mod:`armctl.replay.predict_only`.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import typer

from armctl.cli.common import FORCE_HELP, JSON_HELP, finish_run, print_warnings, styled
from armctl.cli.live_option import (
    NO_BACKEND_HELP,
    live_at_option,
    live_option,
    play_to_viewer,
    print_playback,
    start_live_server,
)
from armctl.cli.progress import quiet_option
from armctl.cli.replay_fast import predict_only_main, print_predict_only
from armctl.cli.replay_fast import print_skipped as _skipped
from armctl.keyvalue import parse_key_values

REPLAY_HELP = """Replay a run log: send its recorded pressure commands again, with the recorded
timing (absolute deadlines) scaled by --rate, the recorded pressure limit as interlock and the
same safe state as 'armctl run' on every exit. Writes a new log naming its source (path and
SHA-256) and reports the timing error achieved.

With --predict-only --arm FILE: no hardware; every prediction is recomputed from the recorded
pressures with another arm (or calibration) into a new log.

A truncated log replays what it holds and says what was skipped. Exit codes: 0 done,
1 aborted (fault, interlock), 2 invalid input (e.g. not an MCAP file), 130/143 signals.
"""


def _ms(ns: Any) -> str:
    return "-" if ns is None else f"{float(ns) / 1e6:.3f} ms"


def _human(rep: dict[str, Any], con: Any) -> None:
    if rep.get("dry_run"):
        con.print(styled((str(rep["protocol"]), "bold"), " (dry run, nothing moves)"))
        con.print(f"  source {rep['source']} sha256 {rep['source_sha256'][:16]}...")
        con.print(
            f"  {rep['n_samples']} samples at {rep['rate_hz']:g} Hz "
            f"(x{rep['speed']:g}), {rep['duration_s']:.2f} s, {rep['loops']} loop(s), "
            f"{rep['segments']} segments"
        )
        con.print(
            f"  window {rep['window_s'][0]:.3f}-{rep['window_s'][1]:.3f} s of the log; "
            f"peak kPa {', '.join(f'{v:g}' for v in rep['peak_kpa'])}"
        )
        lim = rep["limits"]
        step = lim.get("max_step_kpa")
        con.print(
            f"  peak slew kPa/s {', '.join(f'{v:g}' for v in rep['peak_slew_kpa_s'])} "
            f"(venting{' and set jumps' if step else ''} excepted) at time scale "
            f"{rep['protocol_time_scale']:g}; limit {lim['max_slew_kpa_s']:g} kPa/s "
            f"({lim['max_slew_from']})" + (f", set jumps up to {step:g} kPa" if step else "")
        )
        con.print("  envelope: every replayed sample is inside (pressure, slew, step, range)")
        print_warnings(con, rep.get("warnings"))
        _skipped(rep.get("skipped") or {}, con)
        return
    if rep.get("mode") == "predict-only":
        print_predict_only(rep, con)
        return
    late = rep["lateness_ns"]
    ok = rep["exit_code"] == 0
    status = ("done", "green") if ok else (str(rep["reason"]), "red")
    con.print(styled("replay ", status, f" (exit {rep['exit_code']})"))
    con.print(
        f"  {rep['samples']} samples, {rep['missed']} missed, {rep['duration_s']:.2f} s "
        f"at x{rep['speed']:g}; lateness p50 {_ms(late['p50'])}, p99 {_ms(late['p99'])}, "
        f"max {_ms(late['max'])}"
    )
    tm = rep.get("timing") or {}
    if "vs_recorded_ns" in tm:
        v = tm["vs_recorded_ns"]
        con.print(
            f"  vs recorded timing: p50 {_ms(v['p50'])}, p99 {_ms(v['p99'])}, "
            f"max {_ms(v['max'])}, drift {_ms(tm['drift_vs_recorded_ns'])}"
        )
    if not rep.get("vented", True):
        con.print(styled(("  vent NOT confirmed by the backend: check the rig", "red bold")))
    print_warnings(con, rep.get("warnings"))
    _skipped(rep.get("skipped") or {}, con)
    con.print(f"  log: {rep['out']}")


def register(app: typer.Typer) -> None:
    @app.command(
        "replay", help=REPLAY_HELP, short_help="Replay a log's commands, or re-predict it offline."
    )
    def replay(
        log: Path = typer.Argument(..., help="Run log (MCAP) to replay."),
        backend: str = typer.Option("fake", "--backend", help="Pressure backend: fake, itv0030."),
        port: str = typer.Option(None, "--port", help="Serial port or pyserial URL (itv0030)."),
        backend_opt: list[str] = typer.Option(
            None, "--backend-opt", help="Backend option KEY=VALUE (repeatable)."
        ),
        rig: Path = typer.Option(None, "--rig", help="Rig file [default: built-in]."),
        rate: float = typer.Option(1.0, "--rate", help="Speed factor 0.1-10 (2 = twice as fast)."),
        start: float = typer.Option(None, "--start", help="Start at S seconds into the log."),
        end: float = typer.Option(None, "--end", help="Stop at S seconds into the log."),
        loop: int = typer.Option(1, "--loop", help="Replay the window N times."),
        dry_run: bool = typer.Option(False, "--dry-run", help="Plan only; touch no hardware."),
        out: Path = typer.Option(
            None, "--out", help="New log [default: runs/<UTC>-replay-*.mcap]."
        ),
        predict_only: bool = typer.Option(
            False, "--predict-only", help="No hardware: recompute predictions with --arm."
        ),
        arm: Path = typer.Option(
            None, "--arm", help="Arm file for predictions [default: the log's arm]."
        ),
        tracker: str = typer.Option(
            None, "--tracker", help="Marker tracker: none, fake [default: fake on fake backend]."
        ),
        true_arm: Path = typer.Option(None, "--true-arm", help="True-arm file (fake tracker)."),
        no_predict: bool = typer.Option(
            False, "--no-predict", help="Replay without logging tip/backbone predictions."
        ),
        visual_rate: float = typer.Option(
            None, "--visual-rate", help="Predict-only: backbone and /tf rate in Hz [10]."
        ),
        live: bool = live_option(),
        live_at: str = live_at_option(),
        no_backend: bool = typer.Option(False, "--no-backend", help=NO_BACKEND_HELP),
        quiet: bool = quiet_option(),
        force: bool = typer.Option(False, "--force", help=FORCE_HELP),
        as_json: bool = typer.Option(False, "--json", help=JSON_HELP),
    ) -> None:
        from armctl.errors import InputError  # lazy: start-up: loaded only when this command runs

        if no_backend:
            if not live and live_at is None:
                raise InputError("needs --live: it only plays the log to the live viewer",
                                 field="--no-backend")
            flags = (("--backend", backend != "fake"), ("--port", port is not None),
                     ("--backend-opt", bool(backend_opt)), ("--rig", rig is not None),
                     ("--loop", loop != 1), ("--dry-run", dry_run), ("--out", out is not None),
                     ("--predict-only", predict_only), ("--arm", arm is not None),
                     ("--tracker", tracker is not None), ("--true-arm", true_arm is not None),
                     ("--no-predict", no_predict), ("--visual-rate", visual_rate is not None),
                     ("--force", force))  # fmt: skip
            rep = play_to_viewer(log, live_at, rate=rate, start_s=start, end_s=end,
                                 not_applying=[flag for flag, used in flags if used])
            finish_run(rep, as_json, print_playback)
            return
        if (predict_only or dry_run) and (live or live_at is not None):
            mode = "--predict-only" if predict_only else "--dry-run"
            raise InputError(f"does not apply to {mode} (no run to watch)", field="--live")
        if predict_only:
            # no hardware and no timing: refuse what would otherwise be silently ignored
            given = [
                flag
                for flag, used in (
                    ("--rate", rate != 1.0),
                    ("--backend", backend != "fake"),
                    ("--port", port is not None),
                    ("--backend-opt", bool(backend_opt)),
                    ("--start", start is not None),
                    ("--end", end is not None),
                    ("--loop", loop != 1),
                    ("--tracker", tracker is not None),
                    ("--true-arm", true_arm is not None),
                    ("--no-predict", no_predict),
                    ("--dry-run", dry_run),
                )
                if used
            ]
            if given:
                raise InputError(
                    f"{', '.join(given)} {'does' if len(given) == 1 else 'do'} not apply to "
                    "--predict-only (no hardware, no "
                    "timing: every recorded sample is re-predicted)",
                    field=given[0],
                )
            predict_only_main(log, arm, out, visual_rate, force, as_json)
            return
        # lazy: start-up: loaded only when this command runs
        from armctl.replay.drive import replay_log

        bar = None
        if not quiet and not dry_run and sys.stderr.isatty():
            # lazy: start-up: loaded only when this command runs
            from armctl.cli.run_cmds import _RichProgress

            bar = _RichProgress(1, f"replay {log.name}")
            bar.progress.start()
        server = None
        try:
            server = start_live_server(live, live_at)  # stopped by the replay's session
            rep = replay_log(
                log,
                backend=backend,
                port=port,
                backend_opts=parse_key_values(backend_opt, "--backend-opt"),
                rig=rig,
                rate=rate,
                start_s=start,
                end_s=end,
                loop=loop,
                dry_run=dry_run,
                out=out,
                arm=arm,
                tracker=tracker,
                true_arm=true_arm,
                predict=not no_predict,
                command_line=["armctl", *sys.argv[1:]],
                progress=bar,
                force=force,
                live=server,
            )
        finally:
            if bar is not None:
                bar.progress.stop()
            if server is not None:  # also when the replay refused before its session
                server.stop()
        if not (dry_run or predict_only):  # a run's keys: where it was served (or null)
            rep["live"] = server.describe() if server is not None else None
        finish_run(rep, as_json, _human)
