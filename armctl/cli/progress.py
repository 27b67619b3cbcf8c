"""Progress displays on stderr and the ``-q``/``--quiet`` option of the commands that show one.

The rule (docs/running.md): a command that shows progress while it works (run, replay, goto,
track) takes ``-q``/``--quiet``; the display appears only when stderr is a terminal, so logs
of scripted runs stay clean either way. Commands that only print their result take no
``-q``. Warnings and errors are not progress: ``-q`` never hides them.
"""

from __future__ import annotations

import sys
from typing import Any

QUIET_HELP = "No progress display (shown only when stderr is a terminal)."


def quiet_option() -> Any:
    import typer  # lazy: typer only to build the CLI (export and runs read plain lines without)

    return typer.Option(False, "--quiet", "-q", help=QUIET_HELP)


def showing(quiet: bool) -> bool:
    """Whether to show a progress display: not ``--quiet`` and stderr is a terminal."""
    return not quiet and sys.stderr.isatty()


class CountBar:
    """'LABEL [bar] done/total UNIT, elapsed' on stderr for work counted in items."""

    def __init__(self, total: int, label: str, unit: str) -> None:
        from rich.console import Console  # lazy: start-up: loaded only when this command runs
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
        )

        self.progress = Progress(
            TextColumn(label, style="bold", markup=False),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn(unit, markup=False),
            TimeElapsedColumn(),
            console=Console(stderr=True, markup=False),
            auto_refresh=False,
            transient=False,
        )
        self.task = self.progress.add_task(label, total=max(1, total))
        self._last = 0.0

    def __enter__(self) -> CountBar:
        self.progress.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.progress.refresh()
        self.progress.stop()

    def __call__(self, done: int, total: int) -> None:
        import time  # lazy: start-up: loaded only when this command runs

        self.progress.update(self.task, completed=done, total=max(1, total))
        now = time.monotonic()
        if now - self._last >= 0.1 or done >= total:  # ~10 refreshes a second at most
            self._last = now
            self.progress.refresh()
