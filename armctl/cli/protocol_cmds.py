"""``armctl protocol schema``: the protocol file's JSON Schema (for editors)."""

from __future__ import annotations

from pathlib import Path

import typer

from armctl.cli.common import FORCE_HELP, JSON_HELP

SCHEMA_HELP = """Print the JSON Schema of protocol files, generated from the models armctl
validates them with. Save it next to your protocols and start each protocol with

    # yaml-language-server: $schema=protocol.schema.json

so that an editor with the YAML language server checks the file as you type
(docs/protocols.md, "Editor support")."""


def register(app: typer.Typer) -> None:
    proto = typer.Typer(
        help="Protocol files: the JSON Schema for editors.",
        short_help="Protocol files: the JSON Schema for editors.",
        no_args_is_help=True,
    )

    @proto.command(
        "schema", help=SCHEMA_HELP, short_help="Print the JSON Schema of protocol files."
    )
    def schema(
        out: Path = typer.Option(None, "-o", "--out", help="Write the schema to this file."),
        force: bool = typer.Option(False, "--force", help=FORCE_HELP),
        as_json: bool = typer.Option(False, "--json", help=JSON_HELP),
    ) -> None:
        import json  # lazy: start-up: loaded only when this command runs
        import sys

        # lazy: start-up: loaded only when this command runs
        from armctl.protocol.json_schema import protocol_json_schema

        if out is not None:
            # lazy: start-up: loaded only when this command runs
            from armctl.outputs import check_output, write_output

            check_output(out, "--out", force=force)
        doc = protocol_json_schema()
        text = json.dumps(doc, indent=2) + "\n"
        if out is not None:
            write_output(out, text, force=force, flag="--out")
            if as_json:
                sys.stdout.write(json.dumps({"ok": True, "out": str(out)}) + "\n")
            return
        if as_json:
            sys.stdout.write(json.dumps({"ok": True, "schema": doc}) + "\n")
        else:
            sys.stdout.write(text)

    app.add_typer(proto, name="protocol")
