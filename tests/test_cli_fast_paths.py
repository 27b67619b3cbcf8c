"""The typer-free fast paths (armctl/cli/main.py FAST_PATHS): every one is a command's word,
its module imports without typer, and it leaves --help, unknown options and other commands'
lines to typer (their own tests check what each one reads)."""

from __future__ import annotations

import importlib
import subprocess
import sys

import pytest

from armctl.cli.main import COMMAND_OF, FAST_PATHS


@pytest.mark.parametrize("word", sorted(FAST_PATHS))
def test_a_fast_path_leaves_odd_lines_to_typer(word) -> None:
    assert word in COMMAND_OF
    mod = importlib.import_module(FAST_PATHS[word])
    for line in ([word, "--help"], [word, "x", "--no-such-option-here"], ["no-such-command"], []):
        assert mod.fast_args(line) is None, (word, line)


def test_no_fast_path_module_imports_typer() -> None:
    code = (
        "import importlib, sys\n"
        "from armctl.cli.main import FAST_PATHS\n"
        "for m in FAST_PATHS.values():\n"
        "    importlib.import_module(m)\n"
        "print(sorted(m for m in ('typer', 'pydantic', 'rich') if m in sys.modules))"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0 and r.stdout.strip() == "[]", r.stderr
