"""A pressure backend from outside armctl: each chamber reaches 90 % of its command per
sample (a first-order lag), with a ``gain`` option. What docs/hardware.md describes."""

from __future__ import annotations

import time

import numpy as np

from armctl.hal.base import Reading, reject_out_of_range
from armctl.hal.registry import opt_float


class TinyDaqBackend:
    name = "tinydaq"
    OPTIONS = {"gain": (opt_float(0.0, 1.0), "fraction of the step reached per sample")}

    def __init__(self, rig, port=None, gain: float = 0.9) -> None:
        self.rig = rig
        self.n_channels = rig.n_channels
        self.max_kpa = np.asarray(rig.max_kpa(), dtype=float)
        self.gain = gain
        self.p = np.zeros(self.n_channels)

    def open(self) -> None:
        self.p[:] = 0.0

    def exchange(self, command_kpa: np.ndarray) -> Reading:
        cmd = np.asarray(command_kpa, dtype=float)
        reject_out_of_range(cmd, (cmd >= 0) & (cmd <= self.max_kpa), self.max_kpa)
        self.p += self.gain * (cmd - self.p)
        return Reading(self.p.copy(), time.monotonic_ns())

    def vent(self) -> bool:
        self.p[:] = 0.0
        return True

    def close(self) -> None:
        pass

    def describe(self) -> dict:
        return {"backend": self.name, "gain": self.gain, "n_channels": self.n_channels}


class _Counter:
    """A tracker that logs nothing, counts samples (shows the armctl.trackers group)."""

    name = "tinytrack"  # every member of armctl.runner.observers.Observer

    def __init__(self) -> None:
        self.n = 0

    def start(self, ctx) -> None:
        pass

    def on_capture(self, mono_ns, sample, label, tags) -> None:
        pass

    def on_sample(self, mono_ns, sample, command_kpa, measured_kpa) -> None:
        self.n += 1

    def fault(self):
        return None

    def stop(self) -> None:
        pass


def make_tracker(true_arm_path=None):
    return _Counter()
