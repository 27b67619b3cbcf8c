"""The fake rig: simulated ITV00x0 regulators (``--backend fake``, the default).

The physics is :class:`armctl.sim.regulators.RegulatorBank` (the same code the serial
board emulator runs), advanced by real elapsed time at every exchange. Options (strings, from
``--backend-opt KEY=VALUE``; docs/hardware.md lists them with examples):

    seed=N                  noise seed (default 0)
    noise_kpa=F             monitor noise, 1 sigma (default: rig sim.noise_kpa)
    tau_s=F                 first-order time constant (default: rig sim.tau_s)
    dead_band_fs=F, hysteresis_fs=F   fractions of full scale
    time_scale=F            simulated seconds per real second (default 1)
    fault_overpressure=CH@T[:KPA][,...]  from T s after open, channel CH reads KPA
                            (default 105 % of full scale) whatever it is commanded
    fault_stuck=CH[@T][,...]          freeze channel CH's output (at T s)
    fault_no_supply=CH[@T][,...]      channel CH loses its supply (at T s)
    fail_after=N            exchange N+1 raises BackendError (a lost link)
    vent_fails=true         vent() does nothing and returns False

Channels are 1-based numbers (1 = s1c1) or chamber names (``s2c1``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from armctl.errors import BackendError, InputError
from armctl.hal.base import Reading, reject_out_of_range
from armctl.hal.registry import OPT_FIELD, opt_bool, opt_float, opt_int
from armctl.hal.rig import RigConfig
from armctl.sim.regulators import FaultMonitor, RegulatorBank


@dataclass(frozen=True, slots=True)
class FaultSpec:
    channel: str  # as written: "3" or "s1c3"
    at_s: float
    kpa: float | None = None

    def index(self, n_channels: int, what: str) -> int:
        return channel_index(self.channel, n_channels, what)


def channel_index(text: str, n_channels: int, what: str = "channel") -> int:
    """0-based index of a 1-based channel number or a chamber name ``s<seg>c<k>``."""
    t = text.strip().lower()
    idx: int | None = None
    if t.isdigit():
        idx = int(t) - 1
    elif t.startswith("s") and "c" in t:
        seg, _, ch = t[1:].partition("c")
        if seg.isdigit() and ch.isdigit() and 1 <= int(ch) <= 3:
            idx = (int(seg) - 1) * 3 + int(ch) - 1
    if idx is None or not 0 <= idx < n_channels:
        raise InputError(
            f"{what}: channel {text!r} is not 1..{n_channels} or a chamber name like s1c2",
            field=OPT_FIELD,
        )
    return idx


def _fault_list(with_kpa: bool, need_time: bool):
    def parse(s: str) -> tuple[FaultSpec, ...]:
        out = []
        for part in (p for p in s.split(",") if p.strip()):
            ch, at, rest = part, "0", ""
            if "@" in part:
                ch, _, at = part.partition("@")
            elif need_time:
                raise ValueError("expected CH@T (channel and time in s)")
            if ":" in at:
                if not with_kpa:
                    raise ValueError("expected CH[@T]")
                at, _, rest = at.partition(":")
            t = opt_float(0.0)(at)
            kpa = opt_float(0.0)(rest) if rest else None
            out.append(FaultSpec(ch.strip(), t, kpa))
        if not out:
            raise ValueError("expected at least one channel")
        return tuple(out)

    return parse


class FakeBackend:
    """A simulated rig. Matches :class:`armctl.hal.base.PressureBackend`."""

    OPTIONS = {
        "seed": (opt_int(0), "noise seed (int, default 0)"),
        "noise_kpa": (opt_float(0.0), "monitor noise, 1 sigma in kPa"),
        "tau_s": (opt_float(0.0, lo_open=True), "regulator time constant in s"),
        "dead_band_fs": (opt_float(0.0, 0.1), "dead band, fraction of full scale"),
        "hysteresis_fs": (opt_float(0.0, 0.1), "hysteresis, fraction of full scale"),
        "time_scale": (opt_float(0.0, lo_open=True), "simulated seconds per real second"),
        "fault_overpressure": (
            _fault_list(with_kpa=True, need_time=True),
            "CH@T[:KPA]: channel CH reads KPA (default 105 % F.S.) from T s after open",
        ),
        "fault_stuck": (_fault_list(False, False), "CH[@T]: freeze channel CH's output"),
        "fault_no_supply": (_fault_list(False, False), "CH[@T]: channel CH loses supply"),
        "fail_after": (opt_int(0), "N: exchange N+1 raises BackendError"),
        "vent_fails": (opt_bool, "true: vent() does nothing and returns False"),
    }

    name = "fake"

    def __init__(
        self,
        rig: RigConfig,
        port: str | None = None,
        *,
        seed: int = 0,
        noise_kpa: float | None = None,
        tau_s: float | None = None,
        dead_band_fs: float | None = None,
        hysteresis_fs: float | None = None,
        time_scale: float = 1.0,
        fault_overpressure: tuple[FaultSpec, ...] = (),
        fault_stuck: tuple[FaultSpec, ...] = (),
        fault_no_supply: tuple[FaultSpec, ...] = (),
        fail_after: int | None = None,
        vent_fails: bool = False,
    ) -> None:
        if port is not None:
            raise InputError("the fake backend takes no --port", field="--port")
        self.rig = rig
        self.n_channels = rig.n_channels
        n = self.n_channels
        self._opts = {
            "seed": seed,
            "noise_kpa": noise_kpa,
            "tau_s": tau_s,
            "time_scale": time_scale,
            "fail_after": fail_after,
            "vent_fails": vent_fails,
        }
        self.bank = RegulatorBank(
            rig,
            seed=seed,
            tau_s=tau_s,
            noise_kpa=noise_kpa,
            dead_band_fs=dead_band_fs,
            hysteresis_fs=hysteresis_fs,
            time_scale=time_scale,
        )
        self.monitor = FaultMonitor(self.bank)
        for f in fault_overpressure:
            self.bank.inject_overpressure(f.index(n, "fault_overpressure"), f.at_s, f.kpa)
        # (time, kind, channel) applied when the sim clock passes them
        self._timed = sorted(
            [(f.at_s, "stuck", f.index(n, "fault_stuck")) for f in fault_stuck]
            + [(f.at_s, "no_supply", f.index(n, "fault_no_supply")) for f in fault_no_supply]
        )
        self._faults_desc = {
            "fault_overpressure": [f"{f.channel}@{f.at_s}" for f in fault_overpressure],
            "fault_stuck": [f"{f.channel}@{f.at_s}" for f in fault_stuck],
            "fault_no_supply": [f"{f.channel}@{f.at_s}" for f in fault_no_supply],
        }
        self.fail_after = fail_after
        self.vent_fails = vent_fails
        self.max_kpa = self.bank.max_kpa
        self.exchanges = 0
        self._open = False

    # -- PressureBackend ------------------------------------------------------------------
    def open(self) -> None:
        self.bank.start_clock()
        self._open = True

    def _tick(self) -> None:
        self.bank.advance()
        while self._timed and self._timed[0][0] <= self.bank.t_s:
            _t, kind, ch = self._timed.pop(0)
            if kind == "stuck":
                self.bank.stick(ch)
            else:
                self.bank.set_supply(False, ch)

    def exchange(self, command_kpa: np.ndarray) -> Reading:
        if not self._open:
            raise BackendError("fake backend: exchange before open()")
        cmd = np.asarray(command_kpa, dtype=float)
        if cmd.shape != (self.n_channels,):
            raise BackendError(
                f"fake backend: expected {self.n_channels} commands, got shape {cmd.shape}"
            )
        reject_out_of_range(cmd, self.bank.in_range(cmd), self.max_kpa)
        self.exchanges += 1
        if self.fail_after is not None and self.exchanges > self.fail_after:
            raise BackendError(
                f"fake backend: simulated link failure after {self.fail_after} exchanges"
            )
        self._tick()
        measured = self.bank.measured_kpa()
        self.monitor.update(measured)
        self.bank.command(cmd)
        return Reading(
            measured_kpa=measured,
            t_ns=time.monotonic_ns(),
            faults=self.monitor.names(),
            retries=0,
        )

    def vent(self) -> bool:
        if self.vent_fails or not self._open:
            return False
        try:
            self._tick()
            self.bank.vent()
        except Exception:  # never raises
            return False
        return True

    def close(self) -> None:
        self._open = False

    def describe(self) -> dict[str, Any]:
        return {
            "backend": self.name,
            "n_channels": self.n_channels,
            "rig": self.rig.name,
            "rig_source": self.rig.source,
            "regulators": [c.part or c.model for c in self.rig.channels],
            "max_kpa": self.max_kpa.tolist(),
            "options": {k: v for k, v in self._opts.items() if v is not None},
            "faults": {k: v for k, v in self._faults_desc.items() if v},
        }
