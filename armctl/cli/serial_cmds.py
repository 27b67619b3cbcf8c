"""``armctl emulate`` (the board emulator) and ``armctl ports`` (serial ports on this machine).

``armctl.cli.emulate`` runs the same ``emulate`` command on its own
(``python -m armctl.cli.emulate``), sharing the option parsing defined here.
"""

from __future__ import annotations

import os
import sys
from typing import Any

import typer

from armctl.cli.common import JSON_HELP, emit

EMULATE_HELP = (
    "Emulate the regulator board (wire protocol v1, docs/wire-protocol.md).\n\n"
    "The first line on stdout is the device path (--pty, the default) or the socket:// URL "
    "(--tcp) to pass as --port. It serves until SIGTERM or SIGINT (exit 0), on the fake "
    "backend's simulated regulators.\n\n"
    "Fault injection: --corrupt-rate (fraction of bytes, both directions), --drop-rate "
    "(fraction of replies), --latency-ms, --stick CH@S (freeze a channel's output at S "
    "seconds), --no-supply CH@S, --die-after S (stop answering), --exit-after S (exit "
    "abruptly, exit code 3). Channels are 1-based numbers or chamber names like s1c2; "
    "@S is optional.\n\n"
    "--firmware [ELF]: serve the board's real firmware (firmware/, built with make if "
    "needed) on a simulated ATmega2560 instead, with MCP4922 DACs and regulator models "
    "around it; --dac-log FILE writes every DAC update as a JSON line. Of the fault "
    "injections only --stick and --no-supply apply there."
)

# options of the Python emulator only (name, default)
_EMULATOR_ONLY = (
    ("--tcp", None),
    ("--corrupt-rate", 0.0),
    ("--drop-rate", 0.0),
    ("--latency-ms", 0.0),
    ("--die-after", None),
    ("--exit-after", None),
    ("--watchdog-ms", None),
    ("--boot-ms", 0.0),
    ("--time-scale", 1.0),
)


def register_emulate(app: typer.Typer) -> None:
    @app.command(
        "emulate", help=EMULATE_HELP, short_help="Emulate the regulator board on a pty or TCP."
    )
    def emulate(
        pty: bool = typer.Option(False, "--pty", help="Serve a pseudo-terminal (default)."),
        tcp: str | None = typer.Option(
            None, "--tcp", metavar="HOST:PORT", help="Serve TCP instead (port 0: any free)."
        ),
        baud: int = typer.Option(115200, "--baud", help="Line rate the bytes are paced at."),
        corrupt_rate: float = typer.Option(0.0, "--corrupt-rate", help="Fraction of bytes."),
        drop_rate: float = typer.Option(0.0, "--drop-rate", help="Fraction of replies."),
        latency_ms: float = typer.Option(0.0, "--latency-ms", help="Added reply latency."),
        stick: list[str] = typer.Option([], "--stick", metavar="CH@S", help="Freeze a channel."),
        no_supply: list[str] = typer.Option(
            [], "--no-supply", metavar="CH@S", help="A channel loses its supply."
        ),
        die_after: float | None = typer.Option(
            None, "--die-after", metavar="S", help="Stop answering after S seconds."
        ),
        exit_after: float | None = typer.Option(
            None, "--exit-after", metavar="S", help="Exit abruptly after S seconds."
        ),
        watchdog_ms: int | None = typer.Option(
            None, "--watchdog-ms", help="Board watchdog (default: the rig file's, 500)."
        ),
        boot_ms: float = typer.Option(
            0.0, "--boot-ms", help="Delay before the ready banner after a reset/connect."
        ),
        seed: int = typer.Option(0, "--seed", help="Seed of noise and fault injection."),
        noise_kpa: float | None = typer.Option(None, "--noise-kpa", help="Monitor noise."),
        time_scale: float = typer.Option(
            1.0, "--time-scale", help="Simulated seconds per real second (physics only)."
        ),
        rig: str | None = typer.Option(None, "--rig", help="Rig file (default: built-in)."),
        firmware: bool = typer.Option(
            False, "--firmware", help="Serve the board firmware in simavr (ELF: default build)."
        ),
        elf: str | None = typer.Argument(None, metavar="[ELF]", help="With --firmware."),
        dac_log: str | None = typer.Option(
            None, "--dac-log", metavar="FILE", help="With --firmware: DAC updates, JSON lines."
        ),
        as_json: bool = typer.Option(False, "--json", help=JSON_HELP),
    ) -> None:
        from armctl.errors import InputError  # lazy: start-up: loaded only when this command runs

        if pty and tcp is not None:
            raise InputError("choose one of --pty and --tcp", field="--tcp")
        if firmware:
            given = locals()
            for flag, default in _EMULATOR_ONLY:
                if given[flag[2:].replace("-", "_")] != default:
                    raise InputError("not available with --firmware", field=flag)
            raise typer.Exit(
                _emulate_firmware(
                    elf, dac_log, baud, seed, noise_kpa, rig, as_json, list(stick), list(no_supply)
                )
            )
        if elf is not None or dac_log is not None:
            raise InputError("an ELF and --dac-log need --firmware", field="--firmware")
        # lazy: start-up: loaded only when this command runs
        from armctl.sim.emulator import EmulatorOptions, run_emulator

        opts = EmulatorOptions(
            pty=tcp is None,
            tcp=tcp,
            baud=baud,
            corrupt_rate=corrupt_rate,
            drop_rate=drop_rate,
            latency_ms=latency_ms,
            stick=list(stick),
            no_supply=list(no_supply),
            die_after=die_after,
            exit_after=exit_after,
            watchdog_ms=watchdog_ms,
            boot_ms=boot_ms,
            seed=seed,
            noise_kpa=noise_kpa,
            time_scale=time_scale,
            rig=rig,
            as_json=as_json,
        )
        code = run_emulator(opts)
        # stopped and closed (SIGTERM/SIGINT): leave at once; the interpreter's teardown
        # would add ~0.1-1 s on a loaded machine to a process a test or script waits for
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)


def _emulate_firmware(
    elf: str | None,
    dac_log: str | None,
    baud: int,
    seed: int,
    noise_kpa: float | None,
    rig_path: str | None,
    as_json: bool,
    stick: list[str],
    no_supply: list[str],
) -> int:
    from pathlib import Path  # lazy: start-up: loaded only when this command runs

    from armctl.board import firmware as fw  # lazy: start-up: loaded only when this command runs
    from armctl.errors import InputError
    from armctl.hal.rig import load_rig
    from armctl.outputs import check_output
    from armctl.sim.emulator import _parse_channel_times

    rig = load_rig(rig_path)
    if elf is not None and not Path(elf).is_file():
        raise InputError(f"{elf} does not exist", field="ELF")
    if elf is not None and fw.elf_problem(Path(elf)):
        raise InputError(f"{elf}: {fw.elf_problem(Path(elf))}", field="ELF")
    # the harness streams the log (line by line, so it can be read while it runs)
    log = check_output(dac_log, "--dac-log") if dac_log else None
    target = Path(elf) if elf else fw.default_elf(baud)
    fw.build()
    n = rig.n_channels
    cmd = fw.harness_command(
        target,
        rig,
        baud=baud,
        dac_log=log,
        seed=seed,
        noise_kpa=noise_kpa,
        stick=_parse_channel_times(stick, n, "--stick"),
        no_supply=_parse_channel_times(no_supply, n, "--no-supply"),
    )
    info = {"baud": baud, "firmware": str(target), "n_channels": rig.n_channels}
    return fw.serve(cmd, as_json=as_json, info=info)


def list_ports() -> list[dict[str, Any]]:
    from serial.tools import list_ports as lp  # lazy: start-up: loaded only when this command runs

    out = []
    for p in sorted(lp.comports(), key=lambda p: p.device):
        out.append(
            {
                "device": p.device,
                "description": p.description,
                "hwid": p.hwid,
                "vid": p.vid,
                "pid": p.pid,
                "serial_number": p.serial_number,
                "manufacturer": p.manufacturer,
            }
        )
    return out


def register(app: typer.Typer) -> None:
    register_emulate(app)

    @app.command("ports", short_help="List serial ports to pass as --port.")
    def ports(as_json: bool = typer.Option(False, "--json", help=JSON_HELP)) -> None:
        """List serial ports (pyserial's list_ports): pass one as --port to the itv0030 backend."""
        found = list_ports()

        def human(con) -> None:
            if not found:
                con.print("no serial ports found (an emulator: armctl emulate --pty)")
                return
            for p in found:
                con.print(f"{p['device']}  {p['description']}  {p['hwid']}")

        emit({"ok": True, "ports": found, "count": len(found)}, as_json, human)
