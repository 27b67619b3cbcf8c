"""Clocks for the fixed-rate loop: absolute deadlines on the monotonic clock.

The loop never sleeps "one period": sample ``k`` is due at ``t0 + k * period`` and the clock
sleeps until that absolute deadline, so per-sample sleep errors never accumulate into drift.
:class:`MonotonicClock` sleeps to within ``spin_ns`` of the deadline and then spins on
``time.monotonic_ns`` (the kernel's sleep overshoot is tens of microseconds to milliseconds;
the spin trims the tail). :class:`VirtualClock` jumps instead of sleeping (tests, replays that
only need the log).
"""

from __future__ import annotations

import time
from typing import Protocol, runtime_checkable


@runtime_checkable
class LoopClock(Protocol):
    def now_ns(self) -> int: ...

    def sleep_until(self, deadline_ns: int) -> None: ...


class MonotonicClock:
    """Real time: ``time.monotonic_ns``; sleep, then spin for the last ``spin_ns``."""

    def __init__(self, spin_ns: int = 300_000) -> None:
        self.spin_ns = max(0, int(spin_ns))

    def now_ns(self) -> int:
        return time.monotonic_ns()

    def sleep_until(self, deadline_ns: int) -> None:
        mono = time.monotonic_ns
        remaining = deadline_ns - mono()
        if remaining > self.spin_ns:
            time.sleep((remaining - self.spin_ns) * 1e-9)
        while mono() < deadline_ns:
            pass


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
