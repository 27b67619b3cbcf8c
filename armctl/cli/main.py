"""Entry point of the ``armctl`` command.

Each command lives in its own module under ``armctl.cli`` exposing ``register(app)``; those
modules import only typer at import time, so ``armctl --help`` starts fast; a plain
line of a command in :data:`FAST_PATHS` (``predict``, ``export``, ``runs``, ...) does not import
typer at all (the module's ``fast_args`` reads the line, or returns None to leave it to typer;
``tests/test_cli_fast_paths.py``). ``main()``
renders every expected error as one line (exit 2 for invalid input) and, when ``--json``
was given, also as ``{"ok": false, "error": ..., "exit_code": N}`` on stdout.
"""

from __future__ import annotations

import importlib
import os
import signal
import sys
from typing import TYPE_CHECKING, Any, NoReturn

from armctl import __version__
from armctl.cli import collector
from armctl.errors import EXIT_INVALID, EXIT_SIGHUP, EXIT_SIGINT, EXIT_SIGTERM, ArmctlError
from armctl.runner.signals import install_after_run_handler

# every command module -> the first words of the commands it registers. `armctl --help`
# registers them all, in this order; a command line builds only the module of its first word
# (a CLI of every command costs typer ~0.25 s of start-up)
COMMANDS: dict[str, tuple[str, ...]] = {
    "armctl.cli.model_cmds": ("predict", "reach", "workspace", "arm"),
    "armctl.cli.run_cmds": ("run",),
    "armctl.cli.info_cmd": ("info",),
    "armctl.cli.serial_cmds": ("emulate", "ports"),
    "armctl.cli.replay_cmd": ("replay",),
    "armctl.cli.analysis_cmds": ("analyze", "calibrate", "import-markers"),
    "armctl.cli.compare_arms_cmd": ("compare-arms",),
    "armctl.cli.camera_cmds": ("cameras",),
    "armctl.cli.board_cmds": ("board",),
    "armctl.cli.control_cmds": ("goto",),
    "armctl.cli.stereo_cmds": ("stereo", "track"),
    "armctl.cli.protocol_cmds": ("protocol",),
    "armctl.cli.export_cmd": ("export",),
    "armctl.cli.runs_cmd": ("runs",),
}
COMMAND_OF = {word: module for module, words in COMMANDS.items() for word in words}
# commands whose module reads a plain command line without typer (fast_args, fast_main)
FAST_PATHS = {
    "predict": "armctl.cli.predict_cmd",
    "export": "armctl.cli.export_cmd",
    "runs": "armctl.cli.runs_cmd",
    "replay": "armctl.cli.replay_fast",  # a plain --predict-only line
    "analyze": "armctl.cli.analyze_fast",  # a plain --json line
}

if TYPE_CHECKING:
    import typer  # lazy: typer (~0.1 s); a plain armctl predict never loads it


def _click_exceptions() -> tuple[Any, Any, Any, Any]:
    """(Abort, Exit, ClickException, UsageError) of the installed typer."""
    try:  # typer < 0.29 depends on click
        # lazy: typer's click; a plain armctl predict never loads it
        from click.exceptions import Abort, ClickException, Exit, UsageError
    except ImportError:  # typer >= 0.29 vendors its own copy of click
        from typer import Abort, Exit  # lazy: typer >= 0.29's own click
        from typer._click.exceptions import ClickException, UsageError
    return Abort, Exit, ClickException, UsageError


def _version(value: bool) -> None:
    import typer  # lazy: typer (~0.1 s); a plain armctl predict never loads it

    if value:
        typer.echo(f"armctl {__version__}")
        raise typer.Exit(0)


def build_app(only: str | None = None) -> typer.Typer:
    """The CLI: every command, or only those of module ``only`` (see :data:`COMMAND_OF`)."""
    import typer  # lazy: typer (~0.1 s); a plain armctl predict never loads it

    app = typer.Typer(
        name="armctl",
        help="Run, log, replay and predict experiments on a pneumatic soft arm.\n\n"
        "Units: mm, kPa, s, rad. Chambers are segment-major: s1c1,s1c2,s1c3,s2c1,...\n\n"
        "Exit codes: 0 done, 1 failed/aborted, 2 invalid input, 129 SIGHUP, 130 SIGINT, "
        "143 SIGTERM.",
        no_args_is_help=True,
        add_completion=False,
        pretty_exceptions_enable=False,
        rich_markup_mode=None,
    )

    @app.callback()
    def _root(
        version: bool = typer.Option(
            False, "--version", callback=_version, is_eager=True, help="Print the version."
        ),
    ) -> None:
        """armctl: soft-arm experiments from YAML protocols to MCAP logs."""

    for name in COMMANDS if only is None else (only,):
        importlib.import_module(name).register(app)
    return app


def _error_line(msg: str, as_json: bool, code: int) -> int:
    sys.stderr.write(f"armctl: error: {msg}\n")
    if as_json:
        from armctl.cli.common import dumps  # lazy: the JSON helpers, only for an error with --json

        sys.stdout.write(dumps({"ok": False, "error": msg, "exit_code": code}) + "\n")
    return code


BLAS_THREADS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")


def one_blas_thread(environ: Any = os.environ) -> None:
    """numpy's and scipy's OpenBLAS on one thread, unless the user chose a number
    (:data:`BLAS_THREADS`); before numpy is imported. armctl's matrices are small (4x4 frames,
    6 chambers, fits of a few dozen parameters) and OpenBLAS's idle threads spin on every
    other core after loading and after each call, taking the CPU a run's loop and an export's
    writers need: ``import numpy`` 0.25 -> 0.17 s CPU, ``calibrate`` 10.5 -> 9.3 s CPU and
    9.6 -> 9.3 s wall, an hour's Parquet export 0.66 -> 0.58 s CPU (2 cores)."""
    if not any(k in environ for k in BLAS_THREADS):
        environ["OPENBLAS_NUM_THREADS"] = "1"


def _end_fast(code: int) -> NoReturn:
    """The end of a fast-path command: its output flushed, then the process ends without the
    interpreter's finalization (a module-by-module teardown and a last collection over every
    object: 40-90 ms, a sixth of an hour's Parquet export, for nothing a finished command
    needs). Every file a fast command writes is closed and renamed, and every thread of its own
    joined, before it returns; a pipe closed early (``| head``) is exit 1."""
    try:
        sys.stdout.flush()
        sys.stderr.flush()
    except OSError:
        code = code or 1
    os._exit(code)


def main(argv: list[str] | None = None) -> None:
    one_blas_thread()
    args = list(sys.argv[1:] if argv is None else argv)
    as_json = "--json" in args
    if hasattr(signal, "SIGXFSZ"):  # a file-size limit is a write error (EFBIG), not death
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    install_after_run_handler()  # a second Ctrl-C after a run's own cannot cut its end short
    # the fast paths, ahead of typer: a plain predict, export or runs line never imports it
    word = args[0] if args else ""
    fast_cmd = None
    if word in FAST_PATHS:
        collector.pause()  # until the command's imports are done (armctl.cli.collector)
        fast_cmd = importlib.import_module(FAST_PATHS[word])
    fast = None if fast_cmd is None else fast_cmd.fast_args(args)
    if fast is None:
        collector.resume()  # typer's line: collected as usual
    else:  # typer is not even imported
        try:
            fast_cmd.fast_main(fast)
            code = 0
        except KeyboardInterrupt:
            code = _error_line("interrupted", as_json, EXIT_SIGINT)
        except ArmctlError as e:
            code = _error_line(str(e), as_json, e.exit_code)
        except BrokenPipeError:  # the reader of stdout has gone (`| head`): nothing to say
            code = 1
        finally:
            if argv is not None:  # called as a function (tests): its collector as it was
                collector.resume()
        if argv is not None:  # called as a function (tests): return to the caller
            sys.stdout.flush()
            sys.exit(code)
        _end_fast(code)
    _Abort, _Exit, ClickException, UsageError = _click_exceptions()
    try:
        app = build_app(COMMAND_OF.get(args[0]) if args else None)
        rc = app(args=args, prog_name="armctl", standalone_mode=False)
        code = rc if isinstance(rc, int) else 0
    except _Exit as e:
        code = e.exit_code
    except UsageError as e:
        hint = f" (see '{e.ctx.command_path} --help')" if e.ctx else ""
        code = _error_line(e.format_message() + hint, as_json, EXIT_INVALID)
    except _Abort:
        code = _error_line("interrupted", as_json, EXIT_SIGINT)
    except KeyboardInterrupt:
        code = _error_line("interrupted", as_json, EXIT_SIGINT)
    except ArmctlError as e:
        code = _error_line(str(e), as_json, e.exit_code)
    except ClickException as e:
        code = _error_line(e.format_message(), as_json, e.exit_code)
    except BrokenPipeError:  # the reader of stdout has gone (`| head`): nothing to say
        code = 1
    if code in (EXIT_SIGHUP, EXIT_SIGINT, EXIT_SIGTERM):
        # The run already reached its safe state; a second Ctrl-C (or TERM/HUP) during
        # interpreter shutdown must not turn exit 130/143/129 into death by signal.
        for sig in (signal.SIGINT, signal.SIGTERM, getattr(signal, "SIGHUP", None)):
            if sig is not None:
                signal.signal(sig, signal.SIG_IGN)
    sys.stdout.flush()
    sys.exit(code)
