"""Short help lines: ``armctl --help`` (and each group's) lists every command with a complete
phrase, never one cut off ("Location error (paper Fig." or "...").

Typer's default short help is the docstring's first sentence, cut at 45 characters or at the
first word ending in "." ("Fig."); every command therefore declares its own short help.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys

import pytest
from typer.main import get_command

from armctl.cli.main import build_app

GROUPS = ("arm", "board", "stereo", "protocol")
MAX_LEN = 55  # fits the column beside the longest name (import-markers) at 80 columns


def _all_commands() -> list[tuple[str, object]]:
    root = get_command(build_app())
    out = []
    for name, cmd in root.commands.items():
        out.append((name, cmd))
        for sub, c in (getattr(cmd, "commands", None) or {}).items():
            out.append((f"{name} {sub}", c))
    return out


def _complete(text: str) -> str | None:
    """Why ``text`` is not a complete short help, or None."""
    if not text:
        return "empty"
    if text.endswith("..."):
        return "cut off with '...'"
    if text.count("(") != text.count(")"):
        return "cut inside a parenthesis"
    if not text.endswith("."):
        return "does not end with a full stop"
    return None


@pytest.mark.parametrize("name,cmd", _all_commands(), ids=lambda v: v if isinstance(v, str) else "")
def test_every_command_declares_a_complete_short_help(name, cmd) -> None:
    assert cmd.short_help, f"armctl {name}: no short_help (typer would cut the docstring)"
    text = cmd.get_short_help_str(limit=45)  # what a narrow terminal shows
    assert text == cmd.short_help.strip(), f"armctl {name}: shortened to {text!r}"
    assert _complete(text) is None, f"armctl {name}: {_complete(text)}: {text!r}"
    assert len(text) <= MAX_LEN, f"armctl {name}: {len(text)} characters: {text!r}"


def _listed(*args: str) -> dict[str, str]:
    """{command: its description} from the Commands section of ``armctl ARGS --help`` at 80
    columns (continuation lines joined)."""
    env = {**os.environ, "COLUMNS": "80"}
    r = subprocess.run(
        [sys.executable, "-m", "armctl", *args, "--help"],
        capture_output=True,
        text=True,
        env=env,
        timeout=60,
    )
    assert r.returncode == 0, r.stderr
    section = r.stdout.split("Commands:", 1)[1]
    rows: dict[str, str] = {}
    last = None
    for line in section.splitlines():
        m = re.match(r"^  (\S+)\s{2,}(.*)$", line)
        if m:
            last = m.group(1)
            rows[last] = m.group(2).strip()
        elif line.strip() and last is not None:
            rows[last] += " " + line.strip()
    return rows


@pytest.mark.parametrize("group", ["", *GROUPS])
def test_help_lists_no_cut_description(group) -> None:
    rows = _listed(*([group] if group else []))
    assert len(rows) >= 1
    for name, text in rows.items():
        assert _complete(text) is None, f"armctl {group} --help: {name}: {text!r}"
    if not group:
        assert set(GROUPS) <= set(rows) and "analyze" in rows
        assert "Fig. 6" in rows["analyze"]  # the figure named in full, not cut at "Fig."
