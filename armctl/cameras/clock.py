"""Mapping a camera's device timestamps to the host monotonic clock.

Model: ``host_ns = offset_ns + slope * (ticks - ticks0)``, fitted online by least squares
(Welford-style running means and co-moments, so it is numerically stable over long runs) to
pairs (device ticks, host monotonic ns). The slope absorbs the device clock's tick rate and
drift; until two pairs span at least ``min_span_s`` the nominal tick rate is used.

Where the pairs come from (``source``):

* ``latch``: the device latches its clock on command and the host notes the midpoint of the
  call (error: half the call's duration). Preferred; the fake camera and Basler models with
  ``TimestampLatch``/``GevTimestampControlLatch`` support it.
* ``frame``: the frame's device timestamp paired with its host receive time. Receive time
  includes the transport delay, so the fit is shifted down to the lower envelope (the
  smallest residual seen): the mapping then estimates the time the frame *would* have arrived
  with the least delay among the last 128 frames, an upper bound on exposure start.
* ``none``: no device timestamps (pylon's camera emulation reports 0): frame times come from
  the host (the software trigger time, else the receive time) and the log says so.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

ENVELOPE_WINDOW = 128  # frame pairs the lower envelope is taken over


@dataclass
class ClockFit:
    tick_hz: float  # nominal device ticks per second
    source: str = "latch"  # "latch" | "frame"
    min_span_s: float = 0.05
    n: int = 0
    _x0: int = 0
    _y0: int = 0
    _mx: float = 0.0
    _my: float = 0.0
    _cxx: float = 0.0
    _cxy: float = 0.0
    _cyy: float = 0.0
    _min_resid: float = 0.0
    _recent: deque = field(default_factory=lambda: deque(maxlen=ENVELOPE_WINDOW))
    _xmin: float = 0.0
    _xmax: float = 0.0

    def update(self, ticks: int, host_ns: int) -> None:
        if self.n == 0:
            self._x0, self._y0 = int(ticks), int(host_ns)
        x = float(int(ticks) - self._x0)
        y = float(int(host_ns) - self._y0)
        self.n += 1
        self._xmin, self._xmax = min(self._xmin, x), max(self._xmax, x)
        dx = x - self._mx
        self._mx += dx / self.n
        dy = y - self._my
        self._my += dy / self.n
        self._cxx += dx * (x - self._mx)
        self._cxy += dx * (y - self._my)
        self._cyy += dy * (y - self._my)
        if self.source == "frame":
            self._recent.append((x, y))
            self._min_resid = min(yy - self._predict(xx) for xx, yy in self._recent)

    @property
    def slope_ns_per_tick(self) -> float:
        nominal = 1e9 / self.tick_hz
        if self.n < 2 or self._cxx <= 0:
            return nominal
        if (self._xmax - self._xmin) * nominal / 1e9 < self.min_span_s:
            return nominal
        return self._cxy / self._cxx

    def _predict(self, x: float) -> float:
        return self._my + self.slope_ns_per_tick * (x - self._mx)

    @property
    def ready(self) -> bool:
        return self.n >= 1

    def to_host_ns(self, ticks: int) -> int:
        """Host monotonic ns for a device timestamp (requires at least one pair)."""
        y = self._predict(float(int(ticks) - self._x0))
        if self.source == "frame":
            y += self._min_resid
        return self._y0 + round(y)

    @property
    def residual_rms_ns(self) -> float:
        if self.n < 3:
            return 0.0
        b = self.slope_ns_per_tick
        sse = self._cyy - 2 * b * self._cxy + b * b * self._cxx
        return (max(sse, 0.0) / (self.n - 2)) ** 0.5

    @property
    def drift_ppm(self) -> float:
        """Device clock rate error relative to the host, parts per million."""
        return (1e9 / self.tick_hz / self.slope_ns_per_tick - 1.0) * 1e6

    def as_dict(self) -> dict:
        return {
            "source": self.source,
            "n": self.n,
            "tick_hz": self.tick_hz,
            "slope_ns_per_tick": self.slope_ns_per_tick,
            "drift_ppm": self.drift_ppm,
            "ticks0": self._x0 + round(self._mx) if self.n else 0,
            "host0_mono_ns": self._y0 + round(self._my) if self.n else 0,
            "envelope_shift_ns": round(self._min_resid) if self.source == "frame" else 0,
            "residual_rms_ns": self.residual_rms_ns,
        }
