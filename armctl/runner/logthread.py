"""The one log thread of a run: everything slow happens here, never in the control loop.

The loop ``put``s small typed items (:mod:`armctl.runner.messages`) on a
``queue.SimpleQueue`` (no lock held by the loop); this thread predicts, writes every topic
(:class:`armctl.runner.publish.Publisher`), calls the observers' ``on_sample`` and reports
progress. When it falls behind by more than
``max_backlog_s`` of samples it skips predictions (counted in ``predictions_dropped``) but
never a pressure record. A failure here (a write error, an observer raising) is stored in
``fault``; the loop polls it every sample and stops the run through the safe state.
"""

from __future__ import annotations

import gc
import queue
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from armctl.runner.messages import Kind
from armctl.runner.publish import Publisher
from armctl.runner.realtime import LOG_THREAD_NAME, realtime_priority

_STOP = object()


@dataclass(slots=True)
class ProgressInfo:
    sample: int  # wall-time sample index
    position: int  # samples of the schedule done (settle-holds that end early skip ahead)
    total: int  # the schedule's length in samples
    rate_hz: float
    elapsed_s: float
    step_label: str
    step_index: int

    @property
    def eta_s(self) -> float:
        """Upper bound on the time left (settle-holds may end earlier)."""
        return max(0.0, (self.total - self.position) / self.rate_hz)

    @property
    def fraction(self) -> float:
        return min(1.0, self.position / self.total) if self.total else 1.0


class LogThread:
    SAMPLE, STEP, CAPTURE, EVENT, FINAL = Kind  # the item kinds (armctl.runner.messages)

    def __init__(
        self,
        publisher: Publisher,
        observers: Sequence[Any],
        progress: Callable[[ProgressInfo], None] | None,
        *,
        rate_hz: float,
        total_samples: int,
        run_clock: Any,
        max_backlog_s: float = 0.5,
        progress_interval_s: float = 0.1,
    ) -> None:
        self.publisher = publisher
        self.observers = list(observers)
        self.progress = progress
        self.rate_hz = float(rate_hz)
        self.total = int(total_samples)
        self.run_clock = run_clock
        self.max_backlog = max(8, int(max_backlog_s * self.rate_hz))
        self.progress_interval_s = progress_interval_s
        self._q: queue.SimpleQueue = queue.SimpleQueue()
        self.put = self._q.put
        self.fault: str | None = None
        self.predictions_dropped = 0
        self.items = 0
        self.max_backlog_seen = 0
        self._thread = threading.Thread(target=self._run, name=LOG_THREAD_NAME, daemon=True)
        self._label = ""
        self._step_index = -1
        self._t_first: int | None = None
        self._last_progress = 0.0
        self._dead_observers: set[int] = set()
        self.realtime = False
        self.realtime_priority = 40
        self.next_deadline_ns: int | None = None  # set by the loop before each sleep
        self.gc_interval_s = 2.0
        self.gc_collections = 0
        self._last_gc = time.monotonic()
        self._guard_ns: int | None = None
        self._after_ns = 0
        self.rt_note: str | None = None
        self._position = 0
        self._sample = 0
        self._t_last = 0

    def enable_yield(self, period_ns: int, spin_ns: int) -> None:
        """Keep off the GIL from ``guard`` before each deadline until ``after`` it, so the
        loop wakes, spins and runs its sample without waiting for this thread."""
        self._guard_ns = min(period_ns // 3, spin_ns + 150_000)
        self._after_ns = min(period_ns // 4, 150_000)
        self.publisher.yield_point = self.yield_point

    def yield_point(self) -> None:
        nd = self.next_deadline_ns
        if nd is None or self._guard_ns is None:
            return
        now = time.monotonic_ns()
        if nd - self._guard_ns <= now < nd + self._after_ns:
            time.sleep((nd + self._after_ns - now) * 1e-9)

    def start(self) -> None:
        self._thread.start()

    def is_alive(self) -> bool:
        return self._thread.is_alive()

    def stop(self, timeout_s: float = 30.0) -> bool:
        """Write what is queued, then end. True if the thread finished in time."""
        if not self._thread.is_alive():
            return True
        self._q.put(_STOP)
        self._thread.join(timeout_s)
        return not self._thread.is_alive()

    def stats(self) -> dict[str, int]:
        return {
            "predictions_dropped": self.predictions_dropped,
            "predictions_clipped": int(self.publisher.clipped),
            "prediction_errors": int(self.publisher.prediction_errors),
            "log_items": self.items,
            "max_backlog": self.max_backlog_seen,
        }

    # ------------------------------------------------------------------ the thread
    def _run(self) -> None:
        if self.realtime:
            # below the loop's priority, above everything else: a log thread preempted while
            # holding the GIL would stall the loop (priority inversion)
            self._rt = realtime_priority(True, priority=self.realtime_priority)
            self.rt_note = self._rt.__enter__()
        get = self._q.get
        qsize = self._q.qsize
        while True:
            item = get()
            if item is _STOP:
                break
            self.items += 1
            if self._guard_ns is not None:
                self.yield_point()
            if self.items % 512 == 0 and not gc.isenabled():
                # the loop runs with automatic GC off (no pauses at random points): collect
                # here, right after a deadline, where a pause costs the loop nothing
                self._collect()
            try:
                self._handle(item, qsize())
            except Exception as e:  # noqa: BLE001 - reported to the loop, which aborts
                if self.fault is None:
                    self.fault = f"{type(e).__name__}: {e}"
        self._report_progress(force=True)

    def _collect(self) -> None:
        now = time.monotonic()
        if now - self._last_gc < self.gc_interval_s:
            return
        self._last_gc = now
        nd = self.next_deadline_ns
        if nd is not None and self._guard_ns is not None:
            wait = nd + self._after_ns - time.monotonic_ns()
            if 0 < wait < 50_000_000:
                time.sleep(wait * 1e-9)  # start right after the loop's next sample
        self.gc_collections += 1
        gc.collect()

    def _handle(self, item: tuple, backlog: int) -> None:
        kind = item[0]
        pub = self.publisher
        wall_ns = self.run_clock.wall_ns
        if kind == LogThread.SAMPLE:
            _, sample, t, late, step_index, cmd, reading, position, _seg_i = item
            if self._t_first is None:
                self._t_first = t
            if backlog > self.max_backlog_seen:
                self.max_backlog_seen = backlog
            predict = backlog <= self.max_backlog
            if not predict:
                self.predictions_dropped += 1
            pub.write_sample(sample, t, wall_ns(t), late, step_index, cmd, reading, predict)
            for i, obs in enumerate(self.observers):
                if i in self._dead_observers:
                    continue
                try:
                    obs.on_sample(t, sample, cmd, reading.measured_kpa)
                except Exception as e:  # noqa: BLE001
                    self._dead_observers.add(i)
                    if self.fault is None:
                        self.fault = (
                            f"observer {getattr(obs, 'name', '?')!r} on_sample raised "
                            f"{type(e).__name__}: {e}"
                        )
            self._position = position
            self._sample = sample
            self._t_last = t
            self._report_progress()
        elif kind == LogThread.STEP:
            _, sample, t, seg_i = item
            seg = pub.schedule.segments[seg_i]
            self._label, self._step_index = seg.label, int(seg.step_index)
            pub.write_step(sample, wall_ns(t), seg_i)
        elif kind == LogThread.CAPTURE:
            _, sample, t, seg = item
            pub.write_capture(sample, t, wall_ns(t), seg)
        elif kind == LogThread.EVENT:
            _, sample, t, name, level, msg = item
            pub.event(t, self.run_clock, sample, name, level, msg)
        elif kind == LogThread.FINAL:
            _, sample, t, zeros = item
            pub.write_final(sample, t, wall_ns(t), zeros)

    def _report_progress(self, force: bool = False) -> None:
        if self.progress is None or self._t_first is None:
            return
        now = time.monotonic()
        if not force and now - self._last_progress < self.progress_interval_s:
            return
        self._last_progress = now
        try:
            self.progress(
                ProgressInfo(
                    sample=self._sample,
                    position=self._position + 1,
                    total=self.total,
                    rate_hz=self.rate_hz,
                    elapsed_s=(self._t_last - self._t_first) / 1e9,
                    step_label=self._label,
                    step_index=self._step_index,
                )
            )
        except Exception:  # noqa: BLE001 - progress display must never stop a run
            self.progress = None
