"""Where a run is in its schedule (:class:`ScheduleCursor`): plain state, no threads, no
clock, so segment entry, skipped samples and settle-holds are tested on their own.

The loop asks the cursor for the command of the current sample, tells it the measured
pressures after the exchange (:meth:`ScheduleCursor.advance`), and, when it woke up late by
whole periods, how many samples it skipped (:meth:`ScheduleCursor.skip`: wall time is kept,
the schedule moves on). Segment entries come back as ``(sample, segment index)`` pairs so
the loop logs each ``/protocol/step`` (and each capture mark) exactly once.

A settle-hold judges the error (measured minus command, per channel) through a first-order
low-pass filter, ``f += a * (err - f)`` with ``a = 1 - exp(-1 / settle_filter_samples)``,
started at the hold's first measured error; it has settled once every channel's ``|f|`` has
been within ``settle_tol_kpa`` for ``settle_min_samples`` consecutive samples. Both lengths
are fixed in seconds by the compiler, so the rule does not depend on the sample rate.
Unconfirmed and skipped (missed) samples leave the filter and the streak as they are: a
late host is no evidence that the pressure moved, and on a loaded machine at 1 kHz restarting
the streak at every missed sample timed out most holds. A new segment starts both afresh.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from armctl.errors import RunAborted
from armctl.protocol.schedule import Schedule, Segment


class ScheduleCursor:
    def __init__(self, schedule: Schedule) -> None:
        self.segments: tuple[Segment, ...] = schedule.segments
        self.n = len(self.segments)
        self.offsets = np.concatenate(
            [[0], np.cumsum([s.n_samples for s in self.segments])]
        ).tolist()
        self.seg_i = 0  # current segment
        self.j = 0  # sample within it
        self.seg = self.segments[0]
        self.entered = -1  # the last segment whose start was reported
        self.settle_count = 0
        self.settle_timeouts = 0
        self.settle_err: np.ndarray | None = None  # the settle-hold's filtered error (kPa)
        self._settle_a = 1.0

    @property
    def done(self) -> bool:
        return self.seg_i >= self.n

    @property
    def position(self) -> int:
        """Samples of the schedule done before the current one (settle-holds that end early
        skip ahead)."""
        return self.offsets[self.seg_i] + self.j

    def command(self, sample: int = 0, last: np.ndarray | None = None) -> np.ndarray:
        """The current sample's command; a live (closed-loop) segment computes it from the
        sample index and the last command sent."""
        live = self.seg.live
        if live is None:
            return self.seg.command(self.j)
        return live.command(sample, last)

    def enter(self, sample: int) -> list[tuple[int, int]]:
        """``[(sample, segment)]`` if the current segment starts now (not reported yet)."""
        if self.seg_i == self.entered:
            return []
        self.entered = self.seg_i
        return [(sample, self.seg_i)]

    def skip(self, sample: int, n: int) -> list[tuple[int, int]]:
        """``n`` samples from ``sample`` on were missed: move on by ``n`` samples. Returns the
        segments entered (the current one, if it was not reported, at ``sample``; each later
        one at the sample where it would have started)."""
        entries = self.enter(sample)
        first = self.seg_i
        left = n
        while left > 0 and self.seg_i < self.n:
            rem = self.seg.n_samples - self.j
            if left < rem:
                self.j += left
                left = 0
            else:
                left -= rem
                self.seg_i += 1
                self.j = 0
                if self.seg_i < self.n:
                    self.seg = self.segments[self.seg_i]
                    self.entered = self.seg_i
                    entries.append((sample + n - left, self.seg_i))
        if self.seg_i != first:  # a settle-hold's filter and streak are its own
            self.settle_count = 0
            self.settle_err = None
        return entries

    def advance(
        self, measured: np.ndarray, cmd: np.ndarray, confirmed: bool = True
    ) -> tuple[str, str, str] | None:
        """After the exchange of the current sample: move on one sample (or to the next
        segment when a settle-hold has settled or a live segment is done). Returns an event
        ``(name, level, message)`` when a settle-hold ends (settled early, or timed out),
        else None. ``confirmed`` False (nothing was measured): neither settled nor not.
        RunAborted if a live segment is not done within its samples."""
        seg = self.seg
        self.j += 1
        j = self.j
        live = seg.live
        done = j >= seg.n_samples or (live is not None and live.done)
        if done and live is not None and not live.done:
            raise RunAborted(f"{seg.label}: not done within {seg.n_samples} samples")
        event: Any = None
        tol = seg.settle_tol_kpa
        if tol is not None:
            if confirmed:  # else nothing was measured: neither settled nor unsettled
                if self._filter_error(measured - cmd, seg) <= tol:
                    self.settle_count += 1
                else:
                    self.settle_count = 0
            if self.settle_count >= max(1, seg.settle_min_samples):
                if not done:
                    event = ("settled", "info", f"{seg.label}: settled after {j} samples")
                done = True
            elif done:
                self.settle_timeouts += 1
                event = (
                    "settle_timeout",
                    "warning",
                    f"{seg.label}: did not settle within {seg.n_samples} samples",
                )
        if done:
            self.seg_i += 1
            self.j = 0
            self.settle_count = 0
            self.settle_err = None
            if self.seg_i < self.n:
                self.seg = self.segments[self.seg_i]
        return event

    def _filter_error(self, err: np.ndarray, seg: Segment) -> float:
        """Feed one sample's error to the settle filter; the largest filtered ``|error|``
        (NaN, which never settles, where a channel has no monitor)."""
        f = self.settle_err
        if f is None:
            tau = seg.settle_filter_samples
            self._settle_a = -math.expm1(-1.0 / tau) if tau > 0 else 1.0
            f = np.array(err, dtype=float)
        else:
            f += self._settle_a * (err - f)
        self.settle_err = f
        return float(np.max(np.abs(f)))
