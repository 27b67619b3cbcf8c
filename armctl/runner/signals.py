"""Turn SIGINT/SIGTERM/SIGHUP into an exception in the main thread, for the safe state.

While armed, a signal raises :class:`RunInterrupted` where the main thread is (usually in
the deadline sleep, so the loop stops within a sample). Once the run enters its finalizer it
disarms the guard with one attribute store (no call, so no signal handler can run between
the ``finally:`` and the store); later signals are only recorded, so a second Ctrl-C cannot
cut the vent short. Outside the main thread nothing is installed (signals only reach it).

The command line (``armctl.cli.main``) installs :func:`after_run_handler` first: the guard
restores it when the run returns, so a second signal that comes after the guard, while the
command still finishes (the session, the result, the exit), is recorded only as well.
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading
from typing import Any

from armctl.errors import EXIT_SIGHUP, EXIT_SIGINT, EXIT_SIGTERM

EXIT_BY_SIGNAL: dict[int, int] = {signal.SIGINT: EXIT_SIGINT, signal.SIGTERM: EXIT_SIGTERM}
if hasattr(signal, "SIGHUP"):
    EXIT_BY_SIGNAL[signal.SIGHUP] = EXIT_SIGHUP


#: signals that ended a run of this process (read by :func:`after_run_handler`)
ENDED_BY: list[int] = []


def after_run_handler(signum: int, frame: object) -> None:
    """The command line's handler outside a run: once a signal has ended a run, later ones
    are recorded only (that run's command is finishing on its way to exit 130/143/129);
    otherwise the usual: KeyboardInterrupt for SIGINT, the default action for the others."""
    if ENDED_BY:
        ENDED_BY.append(signum)
        return
    if signum == signal.SIGINT:
        raise KeyboardInterrupt
    signal.signal(signum, signal.SIG_DFL)
    os.kill(os.getpid(), signum)


def install_after_run_handler() -> None:
    """:func:`after_run_handler` for every exit signal (main thread only; the CLI's start)."""
    if threading.current_thread() is threading.main_thread():
        for sig in EXIT_BY_SIGNAL:
            with contextlib.suppress(ValueError, OSError):
                signal.signal(sig, after_run_handler)


class RunInterrupted(BaseException):  # noqa: N818 - like KeyboardInterrupt, not an Exception
    """A signal asked the run to stop. BaseException so ``except Exception`` cannot eat it."""

    def __init__(self, signum: int) -> None:
        self.signum = int(signum)
        self.exit_code = EXIT_BY_SIGNAL.get(self.signum, 128 + self.signum)
        try:
            self.signame = signal.Signals(self.signum).name
        except ValueError:  # pragma: no cover
            self.signame = f"signal {self.signum}"
        super().__init__(self.signame)


class SignalGuard:
    """Context manager installing the handlers; ``armed`` decides raise vs. record."""

    __slots__ = ("armed", "received", "_previous", "_installed")

    def __init__(self) -> None:
        self.armed = True
        self.received: list[int] = []
        self._previous: dict[int, Any] = {}
        self._installed = False

    def _handler(self, signum: int, frame: object) -> None:
        self.received.append(signum)
        if self.armed:
            self.armed = False  # one exception per run; later signals are recorded only
            ENDED_BY.append(signum)
            raise RunInterrupted(signum)

    def __enter__(self) -> SignalGuard:
        if threading.current_thread() is threading.main_thread():
            for sig in EXIT_BY_SIGNAL:
                try:
                    self._previous[sig] = signal.signal(sig, self._handler)
                except (ValueError, OSError):  # pragma: no cover - exotic platforms
                    continue
            self._installed = True
        return self

    def __exit__(self, *exc: object) -> None:
        self.armed = False
        if self._installed:
            for sig, prev in self._previous.items():
                with contextlib.suppress(ValueError, OSError):
                    signal.signal(sig, prev if prev is not None else signal.SIG_DFL)
            self._installed = False
