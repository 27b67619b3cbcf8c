"""``armctl.cli.main.COMMANDS``, the one table of command modules, says what each module
registers: a command line builds only the module of its first word, so a word missing from the
table (or listed under the wrong module) would be an unknown command."""

from __future__ import annotations

import typer.main

from armctl.cli.main import COMMAND_OF, COMMANDS, build_app


def _words(app: typer.Typer) -> set[str]:
    return set(typer.main.get_command(app).commands)  # type: ignore[attr-defined]


def test_every_module_registers_exactly_its_words() -> None:
    for module, words in COMMANDS.items():
        assert _words(build_app(module)) == set(words), module


def test_the_whole_cli_is_the_table() -> None:
    assert _words(build_app()) == set(COMMAND_OF)
    assert len(COMMAND_OF) == sum(len(w) for w in COMMANDS.values())  # no word listed twice
