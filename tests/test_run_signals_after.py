"""The command line's signal handler around a run (armctl.runner.signals): a signal after
the one that ended a run is recorded only; before any, SIGINT is KeyboardInterrupt."""

from __future__ import annotations

import os
import signal

import pytest

from armctl.runner import signals as sg


@pytest.fixture
def handler():
    old = signal.getsignal(signal.SIGINT)
    ended = list(sg.ENDED_BY)
    sg.ENDED_BY.clear()
    signal.signal(signal.SIGINT, sg.after_run_handler)
    yield
    signal.signal(signal.SIGINT, old)
    sg.ENDED_BY[:] = ended


def _sigint_to_self() -> None:
    os.kill(os.getpid(), signal.SIGINT)


def test_before_any_run_a_ctrl_c_is_a_keyboard_interrupt(handler):
    with pytest.raises(KeyboardInterrupt):
        _sigint_to_self()


def test_a_second_ctrl_c_after_the_run_it_ended_is_recorded_only(handler):
    with pytest.raises(sg.RunInterrupted), sg.SignalGuard() as guard:
        _sigint_to_self()  # the first: ends the "run"
    assert guard.received == [signal.SIGINT]
    assert signal.getsignal(signal.SIGINT) is sg.after_run_handler  # restored by the guard
    _sigint_to_self()  # the second, after the guard: no exception
    assert sg.ENDED_BY == [signal.SIGINT, signal.SIGINT]
