"""``python -m armctl.cli.emulate``: the ``armctl emulate`` command on its own (a lighter start-up
than the whole CLI, for tests and benchmarks that start many emulators)."""

import sys


def main(argv: list[str] | None = None) -> None:
    """``python -m armctl.cli.emulate``: the ``armctl emulate`` command on its own."""
    import typer  # lazy: start-up: loaded only when this command runs

    from armctl.cli import serial_cmds  # lazy: start-up: loaded only when this command runs
    from armctl.errors import ArmctlError

    app = typer.Typer(add_completion=False, pretty_exceptions_enable=False, rich_markup_mode=None)
    serial_cmds.register_emulate(app)
    try:
        app(args=argv, prog_name="armctl-emulate", standalone_mode=False)
        code = 0
    except ArmctlError as e:
        sys.stderr.write(f"armctl: error: {e}\n")
        code = e.exit_code
    except SystemExit as e:
        code = int(e.code or 0)
    except Exception as e:  # click's Exit/usage errors (click may be vendored by typer)
        if hasattr(e, "format_message"):
            sys.stderr.write(f"armctl: error: {e.format_message()}\n")
            code = int(getattr(e, "exit_code", 2) or 2)
        elif hasattr(e, "exit_code"):
            code = int(e.exit_code)
        else:
            raise
    sys.exit(code)


if __name__ == "__main__":
    main()
