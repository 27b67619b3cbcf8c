"""``armctl analyze LOG --json``: the analyze command, and its plain ``--json`` line read
without typer (:mod:`armctl.cli.fast_args`).

Analyze reads a one-hour log in about half a second (issue 20: samples/s of the whole
command), and typer builds a pydantic adapter for every option it parses, about 0.1-0.2 s of
start-up. A plain line (LOG, ``--plot``, ``--window-s``, ``--marker``, ``--paper``,
``--force``, ``--json``) is read here; a line without ``--json`` (the human table) or any
other goes through typer (:mod:`armctl.cli.analysis_cmds`), whose analyze command calls
:func:`analyze_main` too, so both give the same result and the same refusals.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from armctl.cli import collector
from armctl.cli import fast_args as fa
from armctl.cli.common import emit

_OPTIONS = {
    "--plot": ("plot", Path, None),
    "--window-s": ("window_s", float, 0.2),
    "--marker": ("marker", str, "tip"),
}
_FLAGS = {"--paper": "paper", "--force": "force", "--json": "as_json"}


def fast_args(args: list[str]) -> dict[str, Any] | None:
    """A plain ``armctl analyze LOG ... --json`` line's arguments, or None to let typer read
    it (every other analyze line, the human output among them)."""
    got = fa.parse(args, "analyze", _OPTIONS, _FLAGS, [("log", None)], ("log",))
    return got if got is not None and got["as_json"] else None


def fast_main(opts: dict[str, Any]) -> None:
    analyze_main(**opts)


def analyze_main(
    log: Path,
    plot: Path | None,
    window_s: float,
    marker: str,
    paper: bool,
    force: bool,
    as_json: bool,
    human: Callable[[dict[str, Any], Any], None] | None = None,
) -> None:
    """The location error of ``log`` (:func:`armctl.analysis.analyze.analyze_log`), printed
    as JSON or through ``human(report, console)`` (however the line was read)."""
    # lazy: start-up: loaded only when this command runs
    from armctl.analysis.analyze import analyze_log
    from armctl.log.heap import keep_freed_memory

    collector.settled()  # the imports done: collecting resumes (armctl.cli.collector)
    keep_freed_memory()
    rep = analyze_log(log, window_s=window_s, marker=marker, plot=plot, paper=paper, force=force)
    emit(rep, as_json, None if human is None else (lambda con: human(rep, con)))
