"""Simulated SMC ITV00x0 regulators, vectorised over channels (numpy), seeded.

One :class:`RegulatorBank` is the physics behind both the fake backend and the serial board
emulator (``armctl emulate``). Per channel, a command goes through the board's DAC
(quantised to ``dac_bits``), the regulator (first-order response with time constant
``tau_s``, a dead band, hysteresis, venting below its minimum set pressure) and back through
the monitor output (1-5 V for 0-100 % F.S.) read by an ADC (quantised, with noise). The
monitor never reads below 0 kPa gauge: noise and rounding around 0 kPa read as 0.

Faults: a stuck channel (output frozen), no supply (output decays to ~0 whatever the
command), and an injected over-pressure (from time T the output sits at a given pressure
whatever the command, as a regulator failed open would).

Time: :meth:`RegulatorBank.advance` with no argument advances by the real (monotonic)
time elapsed since the previous call; tests pass ``dt`` explicitly.

:class:`FaultMonitor` is the board-side health check on the monitor signal, shared by the
emulator (status flags on the wire) and the fake backend (``Reading.faults``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from armctl.hal.rig import RigConfig

OVERPRESSURE = "overpressure"
STUCK = "stuck"
NO_SUPPLY = "no_supply"
CHANNEL_FAULTS = (OVERPRESSURE, STUCK, NO_SUPPLY)


@dataclass(slots=True)
class _Injection:
    channel: int
    t_s: float
    kpa: float


class RegulatorBank:
    """N regulators driven by DAC codes and read back through their monitor outputs."""

    def __init__(
        self,
        rig: RigConfig,
        *,
        seed: int | None = 0,
        tau_s: float | None = None,
        noise_kpa: float | None = None,
        dead_band_fs: float | None = None,
        hysteresis_fs: float | None = None,
        time_scale: float = 1.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        chans = rig.channels
        sim = rig.sim
        self.n = len(chans)
        self.rig = rig
        self.max_kpa = np.array([c.max_kpa for c in chans], dtype=float)
        self.min_kpa = np.array([c.min_kpa for c in chans], dtype=float)
        self.dac_max = np.array([c.dac_max_code for c in chans], dtype=np.int64)
        mons = [c.monitor for c in chans]
        self.has_monitor = np.array([c.has_monitor for c in chans], dtype=bool)
        self.v_min = np.array([m.v_min for m in mons], dtype=float)
        self.v_max = np.array([m.v_max for m in mons], dtype=float)
        self.adc_max = np.array([(1 << m.adc_bits) - 1 for m in mons], dtype=np.int64)
        self.adc_vref = np.array([m.adc_vref_v for m in mons], dtype=float)
        self.tau_s = float(sim.tau_s if tau_s is None else tau_s)
        self.noise_kpa = float(sim.noise_kpa if noise_kpa is None else noise_kpa)
        self.dead_band_kpa = (sim.dead_band_fs if dead_band_fs is None else dead_band_fs) * (
            self.max_kpa
        )
        self.hysteresis_kpa = (
            sim.hysteresis_fs if hysteresis_fs is None else hysteresis_fs
        ) * self.max_kpa
        self.rng = np.random.default_rng(seed)
        # precomputed scale factors (the hot path runs at up to 1 kHz)
        self._codes_per_kpa = self.dac_max / self.max_kpa
        self._v_per_kpa = (self.v_max - self.v_min) / self.max_kpa
        self._adc_per_v = self.adc_max / self.adc_vref
        self._kpa_per_adc = (self.adc_vref / self.adc_max) / self._v_per_kpa
        self._kpa_at_adc0 = -self.v_min / self._v_per_kpa
        self._all_monitors = bool(self.has_monitor.all())
        self.clock = clock
        self.time_scale = float(time_scale)  # simulated seconds per real second

        self.codes = np.zeros(self.n, dtype=np.int64)  # DAC code per channel
        self.setpoint_kpa = np.zeros(self.n)  # what the DAC code asks for
        self.target_kpa = np.zeros(self.n)  # where the valve drives the output
        self.out_kpa = np.zeros(self.n)  # true output pressure
        self._direction = np.ones(self.n)  # +1 last move up, -1 down (hysteresis)
        self.stuck = np.zeros(self.n, dtype=bool)
        self.no_supply = np.zeros(self.n, dtype=bool)
        self.forced_kpa = np.full(self.n, np.nan)  # over-pressure injection (NaN: none)
        self._pending: list[_Injection] = []
        self._fault_flag = False
        self.t_s = 0.0
        self._last_clock: float | None = None

    # -- units ----------------------------------------------------------------------------
    def kpa_to_codes(self, kpa: np.ndarray) -> np.ndarray:
        """DAC codes for pressures (no clamping: validate the range first)."""
        return np.rint(np.asarray(kpa, dtype=float) * self._codes_per_kpa).astype(np.int64)

    def codes_to_kpa(self, codes: np.ndarray) -> np.ndarray:
        return np.asarray(codes, dtype=float) / self.dac_max * self.max_kpa

    def in_range(self, kpa: np.ndarray) -> np.ndarray:
        """Per-channel mask: 0 <= kpa <= max_kpa and finite."""
        kpa = np.asarray(kpa, dtype=float)
        return (kpa >= 0.0) & (kpa <= self.max_kpa + 1e-9)  # NaN compares False

    # -- commands -------------------------------------------------------------------------
    def set_codes(self, codes: np.ndarray) -> None:
        codes = np.minimum(np.maximum(np.asarray(codes, dtype=np.int64), 0), self.dac_max)
        if (codes == self.codes).all():
            return
        sp = self.codes_to_kpa(codes)
        moved = sp != self.setpoint_kpa
        self._direction = np.where(moved, np.sign(sp - self.setpoint_kpa), self._direction)
        self.codes = codes
        self.setpoint_kpa = sp
        venting = (sp < self.min_kpa) | (sp <= 0.0)
        eff = np.maximum(sp - self._direction * self.hysteresis_kpa / 2.0, 0.0)
        beyond = np.abs(eff - self.target_kpa) > self.dead_band_kpa
        self.target_kpa = np.where(venting, 0.0, np.where(beyond, eff, self.target_kpa))

    def command(self, kpa: np.ndarray) -> np.ndarray:
        """Set pressures (kPa) through the DAC; returns the DAC codes used."""
        codes = self.kpa_to_codes(kpa)
        self.set_codes(codes)
        return codes

    def vent(self) -> None:
        self.set_codes(np.zeros(self.n, dtype=np.int64))

    # -- faults ---------------------------------------------------------------------------
    def stick(self, channel: int, on: bool = True) -> None:
        """Freeze (or free) a channel's output at its present value."""
        self.stuck[channel] = on
        self._update_fault_flag()

    def set_supply(self, ok: bool, channel: int | None = None) -> None:
        if channel is None:
            self.no_supply[:] = not ok
        else:
            self.no_supply[channel] = not ok
        self._update_fault_flag()

    def inject_overpressure(self, channel: int, at_s: float, kpa: float | None = None) -> None:
        """From sim time ``at_s`` hold ``channel`` at ``kpa`` (default 105 % of full scale)."""
        value = float(self.max_kpa[channel] * 1.05 if kpa is None else kpa)
        self._pending.append(_Injection(channel, float(at_s), value))

    # -- time -----------------------------------------------------------------------------
    def advance(self, dt: float | None = None) -> float:
        """Advance the physics by ``dt`` seconds (default: real time since the last call)."""
        if dt is None:
            now = self.clock()
            dt = 0.0 if self._last_clock is None else max(0.0, now - self._last_clock)
            dt *= self.time_scale
            self._last_clock = now
        if dt <= 0.0:
            self._apply_injections()
            return self.t_s
        self.t_s += dt
        self._apply_injections()
        target = np.where(self.no_supply, 0.0, self.target_kpa) if self._faulty else self.target_kpa
        alpha = 1.0 - math.exp(-dt / self.tau_s)
        new = self.out_kpa + (target - self.out_kpa) * alpha
        if self._faulty:
            new = np.where(self.stuck, self.out_kpa, new)
            new = np.where(np.isnan(self.forced_kpa), new, self.forced_kpa)
        self.out_kpa = new
        return self.t_s

    @property
    def _faulty(self) -> bool:
        return self._fault_flag

    def _update_fault_flag(self) -> None:
        self._fault_flag = bool(
            self.stuck.any() or self.no_supply.any() or (~np.isnan(self.forced_kpa)).any()
        )

    def start_clock(self) -> None:
        """Make the next :meth:`advance` measure real time from now."""
        self._last_clock = self.clock()

    def _apply_injections(self) -> None:
        if not self._pending:
            return
        keep = []
        for inj in self._pending:
            if self.t_s >= inj.t_s:
                self.forced_kpa[inj.channel] = inj.kpa
                self.out_kpa[inj.channel] = inj.kpa
            else:
                keep.append(inj)
        self._pending = keep
        self._update_fault_flag()

    # -- monitor --------------------------------------------------------------------------
    def monitor_volts(self) -> np.ndarray:
        v = self.v_min + self._v_per_kpa * self.out_kpa
        if self.noise_kpa > 0.0:
            v += self.rng.standard_normal(self.n) * (self.noise_kpa * self._v_per_kpa)
        return v

    def monitor_adc(self) -> np.ndarray:
        """ADC codes of the monitor voltages (clipped to the ADC's range)."""
        codes = np.rint(self.monitor_volts() * self._adc_per_v).astype(np.int64)
        return np.minimum(np.maximum(codes, 0), self.adc_max)

    def adc_to_kpa(self, codes: np.ndarray) -> np.ndarray:
        """Monitor pressure (kPa gauge) of ADC codes, never below 0: the monitor's noise and
        the ADC's rounding around 0 kPa read as 0 (a vented chamber is at 0 kPa gauge)."""
        return np.maximum(codes * self._kpa_per_adc + self._kpa_at_adc0, 0.0)

    def measured_kpa(self) -> np.ndarray:
        """Monitor pressures as the board's ADC sees them; NaN where no monitor is fitted."""
        kpa = self.adc_to_kpa(self.monitor_adc())
        return kpa if self._all_monitors else np.where(self.has_monitor, kpa, np.nan)


class FaultMonitor:
    """Board-side health check from setpoints and monitor readings (persistence-filtered).

    Per channel, with ``tol = fault_tol_fs * F.S.`` and ``T = fault_time_s``:
    over-pressure when the monitor reads above 102 % F.S. (at once) or above setpoint + tol
    for T while rising by more than tol; stuck when |monitor - setpoint| > tol for T and the
    monitor has moved less than tol over that time; no supply when the setpoint is above tol
    and the monitor stays below tol for T. Channels without a monitor report nothing. A
    regulator lagging a ramp (falling or rising toward the setpoint) is not a fault.
    """

    def __init__(self, bank: RegulatorBank) -> None:
        sim = bank.rig.sim
        self.bank = bank
        self.tol = sim.fault_tol_fs * bank.max_kpa
        self.hold_s = sim.fault_time_s
        n = bank.n
        self._since = np.full(n, np.nan)  # sim time the present error episode began
        self._at_start = np.zeros(n)  # monitor reading when it began
        self.flags = np.zeros((n, len(CHANNEL_FAULTS)), dtype=bool)
        self.period_s = 0.01  # the board checks its monitors at 100 Hz
        self._last_t = -math.inf
        self._idle = True  # no error episode open
        self._any = False  # some flag set

    def update(self, measured_kpa: np.ndarray) -> np.ndarray:
        """Check the monitor readings; runs at most every ``period_s`` of sim time."""
        b = self.bank
        t = b.t_s
        if t - self._last_t < self.period_s and t >= self._last_t:
            return self.flags
        self._last_t = t
        m = np.where(b.has_monitor, measured_kpa, np.nan)
        sp = np.where(b.setpoint_kpa < b.min_kpa, 0.0, b.setpoint_kpa)
        err = m - sp
        bad = np.abs(err) > self.tol
        if not bad.any() and self._idle:
            if self._any:
                self.flags[:] = False
                self._any = False
            return self.flags
        self._idle = not bad.any()
        new = bad & np.isnan(self._since)
        self._since = np.where(new, t, np.where(bad, self._since, np.nan))
        self._at_start = np.where(new, m, self._at_start)
        held = bad & (t - self._since >= self.hold_s)
        drift = m - self._at_start
        no_supply = held & (sp > self.tol) & (m < self.tol)
        stuck = held & (np.abs(drift) <= self.tol) & ~no_supply
        # above the setpoint and still rising (a lagging ramp-down falls: not a fault)
        over = (m > 1.02 * b.max_kpa) | (held & (err > 0) & (drift > self.tol))
        self.flags = np.stack([over, stuck, no_supply], axis=1) & b.has_monitor[:, None]
        self._any = bool(self.flags.any())
        return self.flags

    def names(self) -> tuple[str, ...]:
        """Fault names like ``ch3:stuck`` (1-based channel)."""
        if not self._any:
            return ()
        out = []
        for ch, kinds in enumerate(self.flags):
            for k, on in zip(CHANNEL_FAULTS, kinds, strict=True):
                if on:
                    out.append(f"ch{ch + 1}:{k}")
        return tuple(out)
