"""``armctl board info|test|flash``: bring-up of the regulator board (docs/board.md)."""

from __future__ import annotations

from pathlib import Path

import typer

from armctl.cli.common import FORCE_HELP, JSON_HELP, emit

PORT_HELP = "Serial port of the board (see 'armctl ports'), or the firmware simulator's pty."


def register(app: typer.Typer) -> None:
    board_app = typer.Typer(
        help="Bring up the regulator board: identify it, test each channel, flash it.",
        short_help="Bring up the regulator board: info, test, flash.",
        no_args_is_help=True,
    )

    @board_app.command("info", short_help="Identify the board, its channels and watchdog.")
    def info(
        port: str = typer.Option(..., "--port", help=PORT_HELP),
        rig: str | None = typer.Option(None, "--rig", help="Rig file (default: built-in)."),
        baud: int | None = typer.Option(None, "--baud", help="Line rate (default: the rig's)."),
        as_json: bool = typer.Option(False, "--json", help=JSON_HELP),
    ) -> None:
        """Identify the board: protocol and board id, channels, full scale per channel,
        watchdog, status flags and the monitor readings.

        JSON: {"ok", "port", "baud", "protocol", "board_id", "board_name", "n_channels",
        "full_scale_kpa", "rig_full_scale_kpa", "full_scale_matches_rig", "watchdog_ms",
        "uptime_ms", "crc_errors", "last_error", "board_flags",
        "channels": [{channel, name, monitor_kpa, setpoint_kpa, flags}]}.
        """
        # lazy: start-up: loaded only when this command runs
        from armctl.board.bringup import board_info
        from armctl.hal.rig import load_rig

        res = board_info(port, load_rig(rig), baud=baud)

        def human(con) -> None:  # noqa: ANN001
            from rich.table import Table  # lazy: start-up: loaded only when this command runs

            con.print(
                f"board {res['board_id']} ({res['board_name'] or '?'}) on {port}, "
                f"protocol {res['protocol']}, {res['n_channels']} channels, {res['baud']} baud, "
                f"watchdog {res['watchdog_ms']} ms, up {res['uptime_ms'] / 1000:.1f} s"
            )
            con.print(f"flags: {', '.join(res['board_flags']) or 'none'}")
            t = Table("ch", "name", "full scale kPa", "monitor kPa", "setpoint kPa", "flags")
            for c, fs in zip(res["channels"], res["full_scale_kpa"], strict=True):
                mon = "-" if c["monitor_kpa"] is None else f"{c['monitor_kpa']:.1f}"
                t.add_row(
                    str(c["channel"]), c["name"], f"{fs:g}", mon, f"{c['setpoint_kpa']:g}",
                    ", ".join(c["flags"]),
                )  # fmt: skip
            con.print(t)
            if not res["full_scale_matches_rig"]:
                con.print("the board's full scales differ from the rig file", style="yellow")

        emit(res, as_json, human)

    @board_app.command("test", short_help="Step each channel; check its monitor follows.")
    def test(
        port: str = typer.Option(..., "--port", help=PORT_HELP),
        max_kpa: float = typer.Option(30.0, "--max-kpa", help="Step pressure per channel."),
        hold_s: float = typer.Option(1.5, "--hold-s", help="How long each step is held."),
        tol_kpa: float | None = typer.Option(
            None, "--tol-kpa", help="Pass tolerance (default: the rig's 2 % of full scale)."
        ),
        rig: str | None = typer.Option(None, "--rig", help="Rig file (default: built-in)."),
        baud: int | None = typer.Option(None, "--baud", help="Line rate (default: the rig's)."),
        out: Path | None = typer.Option(
            None, "--out", help="MCAP log of the test [default: runs/<UTC time>-board-test.mcap]."
        ),
        force: bool = typer.Option(False, "--force", help=FORCE_HELP),
        as_json: bool = typer.Option(False, "--json", help=JSON_HELP),
    ) -> None:
        """Step each channel in turn to --max-kpa, check that its monitor follows (and that
        no other channel moves), vent it. The first thing to run after wiring. It is a run:
        logged (--out), vented on every exit. Exit 1 if a channel fails or the run faults,
        130/143 if interrupted.

        JSON: {"ok", "exit_code", "reason", "port", "max_kpa", "hold_s", "tol_kpa",
        "channels": [{channel, name, ok, target_kpa, reached_kpa, offset_kpa, response_s,
        others_max_kpa, vented_kpa, problem}], "untested": [channel, ...], "out"}.
        """
        # lazy: start-up: loaded only when this command runs
        from armctl.board.bringup import board_test
        from armctl.errors import EXIT_FAILED, InputError
        from armctl.hal.rig import load_rig

        the_rig = load_rig(rig)
        top = float(the_rig.max_kpa().min())
        if not 0.0 < max_kpa <= top:
            raise InputError(f"{max_kpa:g} kPa is not in (0, {top:g}]", field="--max-kpa")
        if not 0.2 <= hold_s <= 30.0:
            raise InputError("must be 0.2..30 s", field="--hold-s")
        if tol_kpa is not None and not tol_kpa > 0.0:
            raise InputError("must be > 0", field="--tol-kpa")
        res = board_test(port, the_rig, max_kpa=max_kpa, hold_s=hold_s, tol_kpa=tol_kpa,
                         baud=baud, out=out, force=force)

        def human(con) -> None:  # noqa: ANN001
            from rich.table import Table  # lazy: start-up: loaded only when this command runs

            t = Table("ch", "name", "result", "reached kPa", "offset kPa", "t90 s", "problem")
            for c in res["channels"]:
                t90 = "-" if c["response_s"] is None else f"{c['response_s']:.2f}"
                t.add_row(
                    str(c["channel"]), c["name"], "pass" if c["ok"] else "FAIL",
                    "-" if c["reached_kpa"] is None else f"{c['reached_kpa']:.1f}",
                    "-" if c["offset_kpa"] is None else f"{c['offset_kpa']:+.1f}", t90,
                    c["problem"],
                )  # fmt: skip
            con.print(t)
            if res["exit_code"] != 0:
                con.print(f"test stopped: {res['reason']}", style="red")
            if res["untested"]:
                con.print(f"not tested: channel(s) {', '.join(map(str, res['untested']))}")
            con.print("all channels pass" if res["ok"] else "some channels FAIL")
            con.print(f"log: {res['out']}")

        emit(res, as_json, human)
        if not res["ok"]:
            raise typer.Exit(res["exit_code"] or EXIT_FAILED)

    @board_app.command("flash", short_help="Flash the firmware onto a Mega 2560 (avrdude).")
    def flash(
        port: str | None = typer.Option(
            None, "--port", help="The Mega's serial port (default: the only Arduino found)."
        ),
        hex_file: str | None = typer.Option(
            None, "--hex", help="Intel HEX to flash (default: the built firmware)."
        ),
        dry_run: bool = typer.Option(False, "--dry-run", help="Print the command only."),
        as_json: bool = typer.Option(False, "--json", help=JSON_HELP),
    ) -> None:
        """Flash the firmware onto an Arduino Mega 2560 with avrdude (through its bootloader;
        fuses are not touched).

        JSON: {"ok", "command": [...], "dry_run", "exit_code"}.
        """
        import shutil  # lazy: start-up: loaded only when this command runs
        import subprocess
        from pathlib import Path

        # lazy: start-up: loaded only when this command runs
        from armctl.board.bringup import flash_command
        from armctl.errors import EXIT_FAILED, ArmctlError, InputError

        if hex_file is None:
            # lazy: start-up: loaded only when this command runs
            from armctl.board import firmware as fw

            fw.build()
            hex_path = fw.HEX
        else:
            hex_path = Path(hex_file)
            if not hex_path.is_file():
                raise InputError(f"{hex_file} does not exist", field="--hex")
        if port is None:
            port = _find_mega()
        cmd = flash_command(port, hex_path)
        if dry_run:
            res = {"ok": True, "command": cmd, "dry_run": True, "exit_code": None}
            emit(res, as_json, lambda con: print(" ".join(cmd)))
            return
        # lazy: start-up: loaded only when this command runs
        from armctl.hal.portlock import claim_port

        claim = claim_port(port)  # not while a run (or another flash) has the board
        try:
            if shutil.which("avrdude") is None:
                raise ArmctlError("avrdude is not installed (apt-get install avrdude)")
            p = subprocess.run(cmd, check=False)
        finally:
            if claim is not None:
                claim.release()
        res = {"ok": p.returncode == 0, "command": cmd, "dry_run": False, "exit_code": p.returncode}
        emit(res, as_json, lambda con: con.print("flashed" if res["ok"] else "avrdude failed"))
        if not res["ok"]:
            raise typer.Exit(EXIT_FAILED)

    app.add_typer(board_app, name="board")


def _find_mega() -> str:
    # lazy: start-up: loaded only when this command runs
    from armctl.cli.serial_cmds import list_ports
    from armctl.errors import InputError

    arduino = [p["device"] for p in list_ports() if p.get("vid") in (0x2341, 0x2A03)]
    if len(arduino) != 1:
        found = ", ".join(arduino) or "none"
        raise InputError(f"give --port (Arduino boards found: {found})", field="--port")
    return arduino[0]
