"""``armctl run PROTOCOL``: validate, run on a backend (default the fake rig), log to MCAP.

Thin layer over :func:`armctl.runner.execute.prepare_run` / ``start_prepared``; heavy
imports happen inside the command. docs/running.md is the long form.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import typer

from armctl.cli.common import (
    FORCE_HELP,
    JSON_HELP,
    emit,
    finish_run,
    print_warnings,
    styled,
)
from armctl.cli.live_option import live_at_option, live_option, start_live_server
from armctl.cli.progress import quiet_option
from armctl.keyvalue import parse_key_values

RUN_HELP = """Run a pressure protocol and log everything to one MCAP file.

Everything (protocol, limits, arm, rig, backend options, cameras, output path) is checked
before anything moves: invalid input exits 2 and writes no log. On every exit (end, fault,
interlock, Ctrl-C, SIGTERM, SIGHUP) every chamber is commanded to 0 kPa and the log is
finished with the exit status.

Exit codes: 0 done, 1 aborted (fault, interlock), 2 invalid input, 129 SIGHUP,
130 SIGINT, 143 SIGTERM.
"""


def _fmt_ms(ns: int | None) -> str:
    return "-" if ns is None else f"{ns / 1e6:.3f} ms"


def _print_summary(summary: dict[str, Any], con: Any) -> None:
    from rich.table import Table  # lazy: start-up: loaded only when this command runs

    name = summary.get("name") or summary.get("protocol") or "protocol"
    total = summary.get("total_duration_s", summary.get("max_duration_s"))
    head = ""
    if total is not None:
        head += f"  total {float(total):.2f} s"
    if summary.get("min_duration_s") is not None:
        head += f" (at least {float(summary['min_duration_s']):.2f} s)"
    if summary.get("n_samples") is not None:
        head += f", {summary['n_samples']} samples"
    if summary.get("rate_hz") is not None:
        head += f" at {float(summary['rate_hz']):g} Hz"
    if summary.get("time_scale") not in (None, 1, 1.0):
        head += f" (time scale {float(summary['time_scale']):g})"
    con.print(styled((str(name), "bold"), head))
    if summary.get("description"):
        con.print(str(summary["description"]))
    steps = summary.get("steps") or []
    if steps:
        t = Table(show_edge=False, pad_edge=False)
        for col in ("#", "kind", "label", "line", "start s", "duration s"):
            t.add_column(col, justify="right" if col in ("#", "line") else "left")
        rate = float(summary.get("rate_hz") or 1.0)
        for s in steps:
            start = s.get("start_sample")
            t.add_row(
                str(s.get("index", "")),
                str(s.get("kind", "")),
                str(s.get("label", "")),
                "" if s.get("line") is None else str(s["line"]),
                "" if start is None else f"{start / rate:.2f}",
                f"{float(s.get('duration_s', 0.0)):.2f}",
            )
        con.print(t)
    env = summary.get("envelope_kpa")
    if isinstance(env, dict) and env:
        limits = (summary.get("limits") or {}).get("max_pressure_kpa") or []
        t = Table(title="pressure envelope (kPa)", show_edge=False, pad_edge=False)
        for col in ("chamber", "min", "max", "limit"):
            t.add_column(col, justify="left" if col == "chamber" else "right")
        for i, (chamber, v) in enumerate(env.items()):
            lim = f"{float(limits[i]):g}" if i < len(limits) else ""
            t.add_row(str(chamber), f"{float(v['min']):g}", f"{float(v['max']):g}", lim)
        con.print(t)
    caps = summary.get("captures")
    if caps:
        con.print(f"{len(caps)} capture mark(s)")
    cams = summary.get("cameras") or {}
    if cams.get("backend", "none") != "none":
        where = cams.get("config") or "built-in pair left/right"
        opts = " ".join(f"{k}={v}" for k, v in (cams.get("options") or {}).items())
        con.print(f"cameras: {cams['backend']} ({where})" + (f", {opts}" if opts else ""))
    print_warnings(con, summary.get("warnings"))


def _print_result(res: dict[str, Any], con: Any) -> None:
    late = res["lateness_ns"]
    ok = res["exit_code"] == 0
    status = ("done", "green") if ok else (str(res["reason"]), "red")
    lines: list[Any] = [
        styled("run ", status, f" (exit {res['exit_code']})"),
        f"  {res['samples']} samples, {res['missed']} missed, "
        + (f"{res['unconfirmed']} unconfirmed, " if res.get("unconfirmed") else "")
        + f"{res['duration_s']:.2f} s; "
        f"lateness p50 {_fmt_ms(late['p50'])}, p99 {_fmt_ms(late['p99'])}, "
        f"max {_fmt_ms(late['max'])}",
    ]
    if not res["vented"] and not res.get("extra", {}).get("nothing_commanded"):
        lines.append(styled(("  vent NOT confirmed by the backend: check the rig", "red bold")))
    lines += [f"  note: {n}" for n in res.get("extra", {}).get("notes", [])]
    lines.append(f"  log: {res['out']}")
    for line in lines:
        con.print(line, soft_wrap=True)


class _RichProgress:
    """Step label, bar, elapsed and ETA on stderr, refreshed from the log thread."""

    def __init__(self, total: int, name: str) -> None:
        from rich.console import Console  # lazy: start-up: loaded only when this command runs
        from rich.progress import BarColumn, Progress, TextColumn

        self.progress = Progress(
            TextColumn("{task.description}", style="bold", markup=False),
            BarColumn(),
            TextColumn("{task.percentage:>3.0f}%"),
            TextColumn("{task.fields[times]}"),
            console=Console(stderr=True, markup=False),
            auto_refresh=False,
            transient=False,
        )
        self.task = self.progress.add_task(name, total=max(1, total), times="")

    def __enter__(self) -> _RichProgress:
        self.progress.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.progress.stop()

    def __call__(self, info: Any) -> None:
        self.progress.update(
            self.task,
            completed=info.position,
            total=max(1, info.total),
            description=(info.step_label or "")[:40],
            times=f"{info.elapsed_s:6.1f} s, ETA <= {info.eta_s:.1f} s",
        )
        self.progress.refresh()


def register(app: typer.Typer) -> None:
    @app.command(
        "run", help=RUN_HELP, short_help="Run a protocol and log everything to one MCAP file."
    )
    def run(
        protocol: Path = typer.Argument(..., help="Protocol YAML file (see docs/protocols.md)."),
        out: Path = typer.Option(
            None, "--out", help="MCAP log to write [default: runs/<UTC time>-<name>.mcap]."
        ),
        backend: str = typer.Option("fake", "--backend", help="Pressure backend: fake, itv0030."),
        port: str = typer.Option(
            None, "--port", help="Serial port or pyserial URL (itv0030 backend)."
        ),
        backend_opt: list[str] = typer.Option(
            None, "--backend-opt", help="Backend option KEY=VALUE (repeatable; docs/hardware.md)."
        ),
        rig: Path = typer.Option(
            None, "--rig", help="Rig file [default: the protocol's, or built-in]."
        ),
        arm: Path = typer.Option(
            None, "--arm", help="Arm file [default: the protocol's, or built-in]."
        ),
        rate: float = typer.Option(
            None, "--rate", help="Sample rate in Hz [default: the protocol's]."
        ),
        time_scale: float = typer.Option(
            1.0,
            "--time-scale",
            help="Multiply every duration (0.1 = ten times faster; below 1: fake backend only).",
        ),
        dry_run: bool = typer.Option(
            False,
            "--dry-run",
            help="Print steps, duration and pressure envelope; touch no hardware.",
        ),
        cameras: str = typer.Option(
            None,
            "--cameras",
            help="Cameras: none, fake, basler [default: the protocol's cameras: block, else none].",
        ),
        camera_config: Path = typer.Option(
            None, "--camera-config", help="Camera config YAML [default: the protocol's]."
        ),
        camera_opt: list[str] = typer.Option(
            None,
            "--camera-opt",
            help="Camera option KEY=VALUE (repeatable; over the protocol's options).",
        ),
        tracker: str = typer.Option(
            None,
            "--tracker",
            help="Marker tracker: none, fake, stereo (needs --stereo) [default: fake on the "
            "fake backend].",
        ),
        stereo: Path = typer.Option(
            None,
            "--stereo",
            help="stereo.yaml (armctl stereo calibrate): log its camera calibrations; the "
            "stereo tracker measures with it.",
        ),
        true_arm: Path = typer.Option(
            None, "--true-arm", help="True-arm file for the fake tracker [default: built-in]."
        ),
        no_predict: bool = typer.Option(
            False, "--no-predict", help="Do not log tip/backbone predictions."
        ),
        realtime: bool = typer.Option(
            False,
            "--realtime",
            help="Ask for real-time priority (SCHED_FIFO) for the loop; needs root or "
            "CAP_SYS_NICE, a note if refused.",
        ),
        live: bool = live_option(),
        live_at: str = live_at_option(),
        quiet: bool = quiet_option(),
        force: bool = typer.Option(False, "--force", help=FORCE_HELP),
        as_json: bool = typer.Option(False, "--json", help=JSON_HELP),
    ) -> None:
        # lazy: start-up: loaded only when this command runs
        from armctl.runner.execute import RunOptions, check_run, prepare_run, start_prepared

        opts = RunOptions(
            out=out,
            backend=backend,
            port=port,
            backend_opts=parse_key_values(backend_opt, "--backend-opt"),
            rig=rig,
            arm=arm,
            rate_hz=rate,
            time_scale=time_scale,
            cameras=cameras,
            camera_config=camera_config,
            camera_opts=parse_key_values(camera_opt, "--camera-opt"),
            tracker=tracker,
            true_arm=true_arm,
            stereo=stereo,
            predict=not no_predict,
            realtime=realtime,
            force=force,
            command_line=["armctl", *sys.argv[1:]],
        )
        if dry_run:
            # lazy: start-up: loaded only when this command runs
            from armctl.protocol.summary import summarize

            if live or live_at is not None:
                # lazy: start-up: loaded only when this command runs
                from armctl.errors import InputError

                raise InputError("does not apply to --dry-run (nothing runs)", field="--live")

            checked = check_run(protocol, opts)  # every option, as the run checks them
            summary = summarize(checked.compiled)
            summary["cameras"] = checked.cameras.meta()
            emit(summary, as_json, lambda con: _print_summary(summary, con))
            return

        prep = prepare_run(protocol, opts)
        if prep.compiled.warnings:  # the dry run's warnings, before anything moves
            # lazy: start-up: loaded only when this command runs
            from armctl.cli.common import console

            print_warnings(console(stderr=True), prep.compiled.warnings)
        server = start_live_server(live, live_at, release=prep.observers)  # stopped by the run
        show = not quiet and sys.stderr.isatty()
        if show:
            sch = prep.compiled.schedule
            with _RichProgress(sch.max_samples, sch.name) as bar:
                opts.progress = bar
                result = start_prepared(prep, live=server)
        else:
            result = start_prepared(prep, live=server)
        res = result.to_dict()
        res["live"] = server.describe() if server is not None else None  # where it was served
        finish_run(res, as_json, _print_result)
