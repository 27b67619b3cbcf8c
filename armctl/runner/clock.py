"""Clocks for the fixed-rate loop: absolute deadlines on the monotonic clock.

The loop never sleeps "one period": sample ``k`` is due at ``t0 + k * period`` and the clock
sleeps until that absolute deadline, so per-sample sleep errors never accumulate into drift.
:class:`MonotonicClock` sleeps to within ``spin_ns`` of the deadline and then spins on
``time.monotonic_ns`` (the kernel's sleep overshoot is tens of microseconds to milliseconds;
the spin trims the tail). The spin margin adapts to the wake-ups it measures: it tracks the
95th percentile of the recent sleep overshoots (a running quantile estimate, no memory per
sample) plus a margin, between ``min_spin_ns`` and ``max_spin_ns`` (and at most half a
period). Longer spins do not help on a busy machine: the overshoots beyond a few hundred
microseconds are the scheduler running other processes, and a loop that spins more uses up
its fair share of the CPU sooner and is then woken later (measured, docs/running.md).
:meth:`MonotonicClock.tune_thread`, called by the loop thread, asks Linux for a 1 ns timer
slack (the default 50 us is added to every sleep) and a short scheduler slice (Linux >= 6.12
EEVDF: a waking task with a short slice preempts the running one; no privilege needed).
:class:`VirtualClock` jumps instead of sleeping (tests, replays that only need the log).
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import struct
import sys
import time
from typing import Protocol, runtime_checkable

_PR_SET_TIMERSLACK, _PR_GET_TIMERSLACK = 29, 30
_SCHED_SETATTR = {"x86_64": 314, "aarch64": 274}  # syscall numbers (no libc wrapper)
_SCHED_GETATTR = {"x86_64": 315, "aarch64": 275}
_SCHED_ATTR = struct.Struct("IIQiIQQQ")  # struct sched_attr, version 0 (48 bytes)
LOOP_SLICE_NS = 100_000  # the shortest slice EEVDF grants (0.1 ms)


@runtime_checkable
class LoopClock(Protocol):
    def now_ns(self) -> int: ...

    def sleep_until(self, deadline_ns: int) -> None: ...


class MonotonicClock:
    """Real time: ``time.monotonic_ns``; sleep, then spin for the last ``spin_ns``.

    ``adaptive``: ``spin_ns`` follows the measured sleep overshoot (see the module
    docstring); ``spin_ns`` given is where it starts. ``max_spin_seen_ns`` and ``wakes``
    say what it did."""

    OVERSHOOT_MARGIN_NS = 30_000  # spin this much beyond the overshoot quantile
    QUANTILE_STEP_NS = 4_000  # the running quantile's step per wake
    QUANTILE = 0.95

    def __init__(
        self,
        spin_ns: int = 150_000,
        *,
        adaptive: bool = True,
        min_spin_ns: int = 50_000,
        max_spin_ns: int = 250_000,
    ) -> None:
        self.spin_ns = max(0, int(spin_ns))
        self.adaptive = bool(adaptive)
        self.min_spin_ns = max(0, int(min_spin_ns))
        self.max_spin_ns = max(self.min_spin_ns, int(max_spin_ns))
        self._cap_ns = self.max_spin_ns
        self._q_ns = max(0, self.spin_ns - self.OVERSHOOT_MARGIN_NS)
        self._up = round(self.QUANTILE_STEP_NS * self.QUANTILE)
        self._down = round(self.QUANTILE_STEP_NS * (1.0 - self.QUANTILE))
        self.max_spin_seen_ns = self.spin_ns
        self.wakes = 0

    def max_spin_for(self, period_ns: int) -> int:
        """The longest spin at this period: ``max_spin_ns``, at most half a period."""
        if not self.adaptive:
            return self.spin_ns
        return max(self.min_spin_ns, min(self.max_spin_ns, int(period_ns) // 2))

    def set_period(self, period_ns: int) -> None:
        """The loop's period: the spin never exceeds :meth:`max_spin_for` it."""
        self._cap_ns = self.max_spin_for(period_ns)
        self.spin_ns = min(self.spin_ns, self._cap_ns)
        self.max_spin_seen_ns = min(self.max_spin_seen_ns, self._cap_ns)

    def now_ns(self) -> int:
        return time.monotonic_ns()

    def sleep_until(self, deadline_ns: int) -> None:
        mono = time.monotonic_ns
        spin = self.spin_ns
        wake = deadline_ns - spin
        remaining = wake - mono()
        if remaining > 0:
            time.sleep(remaining * 1e-9)
            if self.adaptive:
                self._learn(mono() - wake)
        while mono() < deadline_ns:
            pass

    def _learn(self, overshoot_ns: int) -> None:
        q = self._q_ns
        if overshoot_ns > q:
            q += self._up
        elif q > self._down:
            q -= self._down
        self._q_ns = q
        spin = min(self._cap_ns, max(self.min_spin_ns, q + self.OVERSHOOT_MARGIN_NS))
        self.spin_ns = spin
        self.wakes += 1
        if spin > self.max_spin_seen_ns:
            self.max_spin_seen_ns = spin

    def tune_thread(self) -> ThreadTuning:
        """Timer slack 1 ns and a short scheduler slice for the calling thread (Linux; what
        the OS refuses is left as it was). ``restore()`` the result when the loop ends."""
        return ThreadTuning.apply()


class VirtualClock:
    """Simulated time that advances only by sleeping: a run takes no wall time.

    ``step_cost_ns`` is added on every ``now_ns`` call after a sleep, to model work done in a
    sample (0 keeps every sample exactly on its deadline).
    """

    def __init__(self, start_ns: int | None = None, step_cost_ns: int = 0) -> None:
        self._t = time.monotonic_ns() if start_ns is None else int(start_ns)
        self.step_cost_ns = int(step_cost_ns)

    def now_ns(self) -> int:
        t = self._t
        self._t += self.step_cost_ns
        return t

    def sleep_until(self, deadline_ns: int) -> None:
        if deadline_ns > self._t:
            self._t = int(deadline_ns)

    def advance(self, dt_ns: int) -> None:
        self._t += int(dt_ns)


def as_clock(time_source: object | None) -> LoopClock:
    """``None`` -> :class:`MonotonicClock`; a LoopClock as is; a ``() -> int`` ns callable is
    wrapped (sleeping with ``time.sleep`` against that callable)."""
    if time_source is None:
        return MonotonicClock()
    if isinstance(time_source, LoopClock):
        return time_source
    if callable(time_source):
        return _CallableClock(time_source)
    raise TypeError(f"time_source must be a clock or a callable returning ns, not {time_source!r}")


class _CallableClock:
    def __init__(self, fn) -> None:  # noqa: ANN001
        self._fn = fn

    def now_ns(self) -> int:
        return int(self._fn())

    def sleep_until(self, deadline_ns: int) -> None:
        while True:
            remaining = deadline_ns - int(self._fn())
            if remaining <= 0:
                return
            time.sleep(min(remaining * 1e-9, 0.001))


class ThreadTuning:
    """What :meth:`MonotonicClock.tune_thread` changed for one thread, to undo it."""

    def __init__(self) -> None:
        self.timer_slack_ns: int | None = None  # the old slack, when it was changed
        self.slice_ns: int | None = None  # the old slice request, when it was changed
        self.applied: list[str] = []  # e.g. ["timer slack 1 ns", "slice 0.1 ms"]

    @classmethod
    def apply(cls) -> ThreadTuning:
        t = cls()
        libc = _libc()
        if libc is None:
            return t
        with contextlib.suppress(Exception):  # best effort: nothing here may stop a run
            old = int(libc.prctl(_PR_GET_TIMERSLACK, 0, 0, 0, 0))
            if old > 1 and libc.prctl(_PR_SET_TIMERSLACK, 1, 0, 0, 0) == 0:
                t.timer_slack_ns = old
                t.applied.append("timer slack 1 ns")
        with contextlib.suppress(Exception):
            attr = _get_attr(libc)
            if attr is not None and attr[1] == 0:  # SCHED_OTHER (a FIFO thread has no slice)
                old_slice = int(attr[5])
                if old_slice != LOOP_SLICE_NS and _set_slice(libc, LOOP_SLICE_NS):
                    t.slice_ns = old_slice
                    t.applied.append(f"slice {LOOP_SLICE_NS / 1e6:g} ms")
        return t

    def restore(self) -> None:
        libc = _libc()
        if libc is None:
            return
        with contextlib.suppress(Exception):
            if self.timer_slack_ns is not None:
                libc.prctl(_PR_SET_TIMERSLACK, self.timer_slack_ns, 0, 0, 0)
            if self.slice_ns is not None:
                _set_slice(libc, self.slice_ns)
        self.timer_slack_ns = self.slice_ns = None


def _libc() -> ctypes.CDLL | None:
    if not sys.platform.startswith("linux"):
        return None
    try:
        return ctypes.CDLL(None, use_errno=True)
    except OSError:
        return None


def _get_attr(libc: ctypes.CDLL) -> tuple | None:
    nr = _SCHED_GETATTR.get(os.uname().machine)
    if nr is None:
        return None
    buf = ctypes.create_string_buffer(_SCHED_ATTR.size)
    if libc.syscall(nr, 0, buf, _SCHED_ATTR.size, 0) != 0:
        return None
    return _SCHED_ATTR.unpack(buf.raw)


def _set_slice(libc: ctypes.CDLL, slice_ns: int) -> bool:
    """SCHED_OTHER at the thread's nice value with ``slice_ns`` as its slice request
    (0: the kernel's default); older kernels ignore or refuse the request."""
    nr = _SCHED_SETATTR.get(os.uname().machine)
    if nr is None:
        return False
    attr = _SCHED_ATTR.pack(
        _SCHED_ATTR.size, 0, 0, os.getpriority(os.PRIO_PROCESS, 0), 0, int(slice_ns), 0, 0
    )
    return bool(libc.syscall(nr, 0, ctypes.create_string_buffer(attr), 0) == 0)
