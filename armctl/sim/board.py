"""The board's logic for wire protocol v1, independent of any transport.

:class:`Board` takes received bytes and returns reply frames; :meth:`Board.tick` runs its
periodic duties (regulator physics, monitor fault checks at 100 Hz, the watchdog). The
emulator (armctl.sim.emulator) wraps it with a pty or TCP socket, baud pacing and fault
injection. Firmware for a real board implements the same behaviour (docs/wire-protocol.md).
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from armctl.errors import InputError
from armctl.hal.rig import RigConfig
from armctl.sim.regulators import FaultMonitor, RegulatorBank
from armctl.wire import protocol as P
from armctl.wire.codec import Frame, FrameDecoder, encode_frame

DEFAULT_BOARD_ID = 0x31304D41  # "AM01" little-endian


class Board:
    def __init__(
        self,
        rig: RigConfig,
        *,
        board_id: int = DEFAULT_BOARD_ID,
        watchdog_ms: int | None = None,
        seed: int | None = 0,
        time_scale: float = 1.0,
        tau_s: float | None = None,
        noise_kpa: float | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if rig.n_channels > P.MAX_CHANNELS:
            raise InputError(
                f"{rig.n_channels} channels: a v1 board has at most {P.MAX_CHANNELS}",
                file=None if rig.source == "built-in" else rig.source,
                field="channels",
            )
        self.rig = rig
        self.n = rig.n_channels
        self.clock = clock
        self.board_id = board_id
        self.default_watchdog_ms = int(watchdog_ms or rig.board.watchdog_ms)
        self.full_scale_dkpa = [round(c.max_kpa * P.DKPA_PER_KPA) for c in rig.channels]
        self._fs = np.array(self.full_scale_dkpa, dtype=np.int64)
        self.bank = RegulatorBank(
            rig, seed=seed, time_scale=time_scale, tau_s=tau_s, noise_kpa=noise_kpa, clock=clock
        )
        self.faults = FaultMonitor(self.bank)
        self._all_monitors = bool(self.bank.has_monitor.all())
        self.decoder = FrameDecoder()
        self.crc_errors = 0
        self.frames_handled = 0
        self.reset()

    # -- state ----------------------------------------------------------------------------
    def reset(self) -> None:
        """Power-on state: every channel vented, RESET flag set, watchdog disarmed."""
        self.bank.vent()
        self.bank.start_clock()
        self.setpoints_dkpa = [0] * self.n
        self.watchdog_ms = self.default_watchdog_ms
        self.reset_flag = True
        self.tripped = False
        self.armed = False
        self.last_rx = self.clock()
        self.boot_time = self.clock()
        self.last_error = 0
        self.decoder.reset()

    def identity(self) -> P.Identity:
        return P.Identity(
            P.PROTOCOL_MAJOR,
            P.PROTOCOL_MINOR,
            self.n,
            self.board_id,
            self.watchdog_ms,
            tuple(self.full_scale_dkpa),
        )

    def banner(self) -> bytes:
        return encode_frame(0, P.READY, self.identity().pack())

    def board_flags(self) -> int:
        f = 0
        if self.tripped:
            f |= P.BF_WATCHDOG
        if self.reset_flag:
            f |= P.BF_RESET
        if self.faults.flags.any():
            f |= P.BF_FAULT
        if not any(self.setpoints_dkpa):
            f |= P.BF_VENTED
        return f

    def channel_flags(self) -> list[int]:
        if self._all_monitors and not self.faults._any:
            return [0] * self.n
        fl = self.faults.flags
        out = []
        for i in range(self.n):
            f = 0
            if fl[i, 0]:
                f |= P.CF_OVERPRESSURE
            if fl[i, 1]:
                f |= P.CF_STUCK
            if fl[i, 2]:
                f |= P.CF_NO_SUPPLY
            if not self.bank.has_monitor[i]:
                f |= P.CF_NO_MONITOR
            out.append(f)
        return out

    def _monitor(self) -> tuple[list[int], list[int]]:
        b = self.bank
        kpa = b.adc_to_kpa(b.monitor_adc())  # finite everywhere; absent monitors masked below
        self.faults.update(kpa)
        dk = np.rint(kpa * P.DKPA_PER_KPA).astype(np.int64)
        dk = np.minimum(np.maximum(dk, -32768), 32767)
        if not self._all_monitors:
            dk[~b.has_monitor] = 0
        return dk.tolist(), self.channel_flags()

    # -- periodic -------------------------------------------------------------------------
    def tick(self, now: float | None = None) -> None:
        """Periodic duties (100 Hz): physics, monitor health checks, the watchdog."""
        now = self.clock() if now is None else now
        self.bank.advance()
        self.faults.update(self.bank.measured_kpa())
        self._watchdog(now)

    def _watchdog(self, now: float) -> None:
        if self.armed and not self.tripped and (now - self.last_rx) * 1000.0 > self.watchdog_ms:
            self._vent()
            self.tripped = True

    def _vent(self) -> None:
        self.setpoints_dkpa = [0] * self.n
        self.bank.vent()

    # -- bytes in, frames out ---------------------------------------------------------------
    def receive(self, data: bytes, now: float | None = None) -> list[bytes]:
        """Feed received bytes; returns the encoded reply frames, in order."""
        frames = self.decoder.feed(data)
        replies: list[bytes] = []
        if self.decoder.crc_failures:
            for seq, cmd in self.decoder.crc_failures:
                self.crc_errors += 1
                replies.append(encode_frame(seq, P.ERROR, P.pack_error(cmd, P.ERR_CRC, 0)))
            self.decoder.crc_failures.clear()
        for fr in frames:
            r = self.handle(fr, now)
            if r is not None:
                replies.append(r)
        return replies

    def _error(self, fr: Frame, code: int, detail: int = P.DETAIL_NONE) -> bytes:
        self.last_error = code
        return encode_frame(fr.seq, P.ERROR, P.pack_error(fr.cmd, code, detail))

    def handle(self, fr: Frame, now: float | None = None) -> bytes:
        now = self.clock() if now is None else now
        self.bank.advance()
        self._watchdog(now)
        self.last_rx = now
        self.armed = True
        self.frames_handled += 1
        want = P.request_length(fr.cmd, self.n)
        if want is None:
            return self._error(fr, P.ERR_UNKNOWN_COMMAND)
        if len(fr.payload) != want:
            return self._error(fr, P.ERR_BAD_LENGTH, want)
        cmd = fr.cmd
        rid = cmd | P.REPLY_BIT
        if cmd in (P.SET_READ, P.SET_ALL):
            sp = P.unpack_setpoints(fr.payload)
            for i, v in enumerate(sp):
                if v > self.full_scale_dkpa[i]:
                    return self._error(fr, P.ERR_OUT_OF_RANGE, i)
            if self.tripped:
                return self._error(fr, P.ERR_WATCHDOG)
            if cmd == P.SET_READ:
                mon, cf = self._monitor()
            self.setpoints_dkpa = list(sp)
            self.bank.command(np.asarray(sp, dtype=float) / P.DKPA_PER_KPA)
            if cmd == P.SET_ALL:
                return encode_frame(fr.seq, rid, bytes([self.board_flags()]))
            return encode_frame(fr.seq, rid, P.Readings(self.board_flags(), mon, cf).pack())
        if cmd == P.READ:
            mon, cf = self._monitor()
            payload = P.ReadAll(self.board_flags(), mon, cf, tuple(self.setpoints_dkpa)).pack()
            return encode_frame(fr.seq, rid, payload)
        if cmd == P.IDENTIFY:
            return encode_frame(fr.seq, rid, self.identity().pack())
        if cmd == P.STATUS:
            self._monitor()
            st = P.Status(
                self.board_flags(),
                int((now - self.boot_time) * 1000.0),
                self.watchdog_ms,
                self.crc_errors,
                self.last_error,
                tuple(self.channel_flags()),
            )
            if fr.payload[0] & 0x01:
                self.tripped = False
                self.reset_flag = False
            return encode_frame(fr.seq, rid, st.pack())
        if cmd == P.VENT_ALL:
            self._vent()
            return encode_frame(fr.seq, rid, bytes([self.board_flags()]))
        if cmd == P.HEARTBEAT:
            return encode_frame(fr.seq, rid, bytes([self.board_flags()]))
        # CONFIG
        wd = int.from_bytes(fr.payload[:2], "little")
        if not P.WATCHDOG_MIN_MS <= wd <= P.WATCHDOG_MAX_MS:
            return self._error(fr, P.ERR_BAD_VALUE, 0)
        self.watchdog_ms = wd
        return encode_frame(fr.seq, rid, wd.to_bytes(2, "little"))
