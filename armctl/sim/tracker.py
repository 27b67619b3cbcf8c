"""The fake rig's marker tracker: an Observer that logs ``/markers/measured``.

``on_sample`` runs on the runner's log thread with every sample's MEASURED pressures; at the
tracker rate (``tracker.rate_hz`` of the true-arm file, default 50 Hz) it computes the true
arm's marker positions (each segment end and the tip), adds the tracker noise and writes one
``armctl/msg/Markers`` message (a fixed-size CDR record, log format 2). Marker times are the
sample's host monotonic time, so analysis lines markers up with samples exactly.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from armctl.errors import InputError
from armctl.log.topics import markers

MARKERS_TOPIC = "/markers/measured"
TRACKER_KINDS = ("none", "fake")


SOURCE = "fake-tracker"


def markers_record(layout: Any, sample: int, t_mono_ns: int, pos: np.ndarray) -> bytes:
    """One ``armctl/msg/Markers`` message (log format 2, :func:`armctl.log.topics.markers`)
    of ``layout``; ``pos`` is (n_markers, 3) mm, a row with a NaN is a marker not seen (all
    NaN); no reprojection residual (NaN)."""
    p = np.array(pos, dtype=float).reshape(-1, 3)
    p[~np.isfinite(p).all(axis=1)] = np.nan
    return layout.pack(
        sample=int(sample), t_mono_ns=int(t_mono_ns), position_mm=p.reshape(-1), residual_px=np.nan
    )


class FakeTracker:
    """Observer: true-arm markers from measured pressures at the tracker rate."""

    name = "tracker-fake"

    def __init__(self, true_arm: Any, rate_hz: float | None = None) -> None:
        self.true_arm = true_arm
        cfg = true_arm.config.tracker
        self.rate_hz = float(rate_hz if rate_hz is not None else cfg.rate_hz)
        self._period_ns = int(round(1e9 / self.rate_hz))
        self._rng = np.random.default_rng(cfg.seed)
        self._next_ns: int | None = None
        self._ctx: Any = None
        self._fault: str | None = None
        self._lock = threading.Lock()
        self.n_written = 0
        self._t0_ns: int | None = None
        self.listeners: list[Callable[[int, int, list[str], np.ndarray], None]] = []
        self._layout: Any = None

    def add_listener(self, fn: Callable[[int, int, list[str], np.ndarray], None]) -> None:
        """Call ``fn(t_mono_ns, sample, names, positions (n_markers, 3) mm, NaN = not seen)``
        on the log thread after each measurement is logged (closed-loop control)."""
        self.listeners.append(fn)

    def start(self, ctx: Any) -> None:
        self._ctx = ctx
        self._next_ns = None
        meta = {
            "tracker": "fake",
            "rate_hz": f"{self.rate_hz:g}",
            "true_arm": str(self.true_arm.source),
            "noise_sd_mm": f"{self.true_arm.config.tracker.noise_sd_mm:g}",
            "markers": ",".join(self.true_arm.names),
        }
        self._layout = markers(list(self.true_arm.names), SOURCE)
        ctx.log.register_layout(MARKERS_TOPIC, self._layout, metadata=meta)

    def on_capture(self, mono_ns: int, sample: int, label: str, tags: dict[str, Any]) -> None:
        return None  # the tracker films continuously; captures need nothing extra

    def on_sample(
        self, mono_ns: int, sample: int, command_kpa: np.ndarray, measured_kpa: np.ndarray
    ) -> None:
        if self._ctx is None or self._fault is not None:
            return
        with self._lock:
            if self._next_ns is not None and mono_ns < self._next_ns:
                return
            # absolute tracker grid anchored at the first sample (no drift from lateness)
            if self._next_ns is None:
                self._next_ns = mono_ns
                self._t0_ns = mono_ns
            while self._next_ns <= mono_ns:
                self._next_ns += self._period_ns
            try:
                p = np.asarray(measured_kpa, dtype=float)
                if not np.isfinite(p).all():
                    return  # a lost reading: a real tracker would still film, but we cannot
                pos = self.true_arm.measure(p, self._rng)
                lose = self.true_arm.config.tracker.lose_tip_after_s
                if lose is not None and mono_ns - (self._t0_ns or mono_ns) >= lose * 1e9:
                    pos[-1] = np.nan  # fault injection: the tip marker is no longer seen
                msg = markers_record(self._layout, sample, mono_ns, pos)
                self._ctx.log.write_encoded(MARKERS_TOPIC, msg, self._ctx.clock.wall_ns(mono_ns))
                self.n_written += 1
                for fn in self.listeners:
                    fn(mono_ns, sample, self.true_arm.names, pos)
            except Exception as e:  # noqa: BLE001 - any tracker failure aborts the run safely
                self._fault = f"fake tracker failed: {type(e).__name__}: {e}"

    def fault(self) -> str | None:
        return self._fault

    def stop(self) -> None:
        self._ctx = None


def make_tracker(kind: str, true_arm_path: str | Path | None = None) -> FakeTracker | None:
    """The observer for ``armctl run --tracker KIND`` (``none`` -> None). InputError if bad."""
    kind = (kind or "none").strip().lower()
    if kind == "none":
        return None
    if kind == "fake":
        # lazy: the true arm pulls scipy (~0.8 s), only when a tracker is built
        from armctl.sim.truearm import load_true_arm

        return FakeTracker(load_true_arm(true_arm_path))
    raise InputError(
        f"unknown tracker {kind!r} (choose from {', '.join(TRACKER_KINDS)})", field="--tracker"
    )


def create_fake_tracker(true_arm_path: str | Path | None = None) -> FakeTracker:
    """The ``fake`` entry of :data:`armctl.trackers.TRACKERS`."""
    # lazy: the true arm pulls scipy (~0.8 s), only when a tracker is built
    from armctl.sim.truearm import load_true_arm

    return FakeTracker(load_true_arm(true_arm_path))
