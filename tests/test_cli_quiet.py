"""``-q``/``--quiet``: every command that shows progress takes it (issue 24: ``goto -q`` was
rejected while ``run -q`` worked), and it hides the display, nothing else.

The display shows only when stderr is a terminal, so the commands run here with stderr on a
real pseudo-terminal (stdout on a pipe, as a script reading --json would have it).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from _pty_helpers import on_a_terminal
from typer.main import get_command

from armctl.cli.main import build_app
from armctl.cli.progress import QUIET_HELP

ROOT = Path(__file__).resolve().parents[1]
#: the commands with a progress display (armctl.cli.progress): run, replay and goto show the
#: runner's bar, track counts frame pairs, export (and runs --export) count tables
PROGRESS_COMMANDS = ("run", "replay", "goto", "track", "export", "runs")


def _commands() -> dict[str, object]:
    root = get_command(build_app())
    out = {}
    for name, cmd in root.commands.items():
        subs = getattr(cmd, "commands", None)
        if subs:
            out.update({f"{name} {s}": c for s, c in subs.items()})
        else:
            out[name] = cmd
    return out


@pytest.mark.parametrize("name", PROGRESS_COMMANDS)
def test_every_command_with_progress_takes_q_and_quiet(name) -> None:
    cmd = _commands()[name]
    quiet = [p for p in cmd.params if "--quiet" in getattr(p, "opts", [])]
    assert len(quiet) == 1 and "-q" in quiet[0].opts, f"armctl {name} has no -q/--quiet"
    assert quiet[0].help == QUIET_HELP


def test_q_is_only_offered_where_it_hides_something() -> None:
    with_q = {n for n, c in _commands().items() for p in c.params if "-q" in getattr(p, "opts", [])}
    assert with_q == set(PROGRESS_COMMANDS)


GOTO = ("goto", "10", "-5", "180", "--time-scale", "0.1", "--timeout-s", "20", "--json")


@pytest.mark.parametrize("flag", ["-q", "--quiet"])
def test_goto_shows_its_bar_on_a_terminal_and_q_hides_it(tmp_path, flag) -> None:
    code, out, term = on_a_terminal(*GOTO, "--out", "a.mcap", cwd=tmp_path)
    assert code in (0, 1) and json.loads(out)["log"].endswith("a.mcap")
    assert "goto 10 -5 180" in term and "ETA" in term  # the runner's bar, with its label
    code_q, out_q, term_q = on_a_terminal(*GOTO, "--out", "b.mcap", flag, cwd=tmp_path)
    assert code_q in (0, 1) and json.loads(out_q)["log"].endswith("b.mcap")
    assert "ETA" not in term_q and "goto 10 -5 180" not in term_q
    assert (tmp_path / "a.mcap").stat().st_size > 0 and (tmp_path / "b.mcap").stat().st_size > 0


def test_run_q_hides_the_bar_and_keeps_the_result(tmp_path) -> None:
    demo = str(ROOT / "protocols" / "demo.yaml")
    args = ("run", demo, "--time-scale", "0.1", "--json")
    code, out, term = on_a_terminal(*args, "--out", "a.mcap", cwd=tmp_path)
    assert code == 0 and "ETA" in term
    code, out_q, term_q = on_a_terminal(*args, "--out", "b.mcap", "-q", cwd=tmp_path)
    assert code == 0 and "ETA" not in term_q
    for text in (out, out_q):  # the same result either way (a settle-hold's length varies)
        res = json.loads(text)
        assert res["ok"] is True and res["samples"] > 50 and res["vented"] is True
