"""``--backend itv0030``: SMC ITV00x0 regulators behind a serial board (wire protocol v1).

    backend = create_backend("itv0030", port="/dev/ttyACM0")   # or socket://host:port, spy://...
    backend.open()          # waits for the ready banner or an IDENTIFY reply, checks the version
    reading = backend.exchange(cmd_kpa)   # one SET_READ frame per sample
    backend.vent(); backend.close()

The port goes through ``serial.serial_for_url`` (device path, ``socket://``, ``loop://``,
``spy://``). A reply that is missing, corrupted (CRC), NAKed or stale (wrong sequence number)
is asked for again with a fresh sequence number.

The run loop's exchange works to a TIME BUDGET, not a number of attempts: the runner tells
the backend its sample period (:meth:`Itv0030Backend.set_sample_period`) and one exchange
never takes longer than :data:`BUDGET_FRACTION` of it. An exchange that got no valid reply in
its budget returns an unconfirmed :class:`Reading` (``confirmed=False``, measured unknown);
the next sample sends the latest setpoint. Only when no exchange has succeeded for
``link_timeout_ms`` (default :data:`LINK_TIMEOUT_WATCHDOG_FRACTION` of the board's watchdog,
350 ms of 500 ms, 35 sample periods at 100 Hz; always below the watchdog) is it a
:class:`BackendError`, and the run ends through the safe state. Other requests (handshake,
vent, diagnostics) are retried up to ``retries`` times. A vanished port
(SerialException/OSError, EOF) is a BackendError on the exchange that meets it.

While every setpoint is zero a background thread sends HEARTBEAT when the link is idle;
while anything is pressurised only exchanges feed the board's watchdog, so a hung host gets
the arm vented by the board.
Options (``--backend-opt``) are listed in ``OPTIONS`` and in docs/hardware.md.
"""

from __future__ import annotations

import contextlib
import errno
import os
import stat
import struct
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from armctl.errors import BackendError, InputError
from armctl.hal.base import Reading, reject_out_of_range
from armctl.hal.portlock import Claim, PortInUse, claim_port, flock_holder, port_device
from armctl.hal.registry import opt_bool, opt_float, opt_int
from armctl.hal.rig import RigConfig
from armctl.wire import protocol as P
from armctl.wire.codec import Frame, FrameDecoder, encode_frame

POLL_S = 0.001  # granularity of the read loop while waiting for bytes
BUDGET_FRACTION = 0.7  # an exchange takes at most this fraction of the sample period
LINK_TIMEOUT_WATCHDOG_FRACTION = 0.7  # default link_timeout_ms: this fraction of the watchdog
LINK_TIMEOUT_MIN_PERIODS = 3  # ... but at least this many sample periods (below 0.9 watchdog)


class _Retry(Exception):
    """Internal: this attempt failed for ``reason``; try again."""

    def __init__(self, reason: str) -> None:
        self.reason = reason


class _LinkMiss(Exception):
    """Internal: no valid reply within an exchange's time budget."""

    def __init__(self, reason: str, attempts: int) -> None:
        self.reason = reason
        self.attempts = attempts


def _describe_miss(reason: str, timeout: float) -> str:
    return {
        "timeout": f"no reply within {timeout * 1000:.0f} ms",
        "crc": "corrupted replies",
        "nak": "the board kept receiving corrupted frames",
    }.get(reason, reason)


class Itv0030Backend:
    OPTIONS = {
        "baud": (opt_int(300, 4_000_000), "line rate (default: rig board.baud, 115200)"),
        "timeout_ms": (opt_float(1.0, 10_000.0), "reply timeout per attempt (default 20 ms)"),
        "retries": (opt_int(0, 50), "retries of non-sample requests (default 3)"),
        "link_timeout_ms": (
            opt_float(1.0, 60_000.0),
            "abort when no exchange succeeded for this long (default: rig board.link_timeout_ms, "
            "else 0.7 of the board watchdog: 350 ms of 500 ms)",
        ),
        "banner_timeout_s": (opt_float(0.0, 120.0), "wait for the board at open (default 3)"),
        "watchdog_ms": (opt_int(20, 60_000), "set the board watchdog at open"),
        "heartbeat": (opt_bool, "keep an idle, vented link alive (default true)"),
        "check_rig": (opt_bool, "board full scales must match the rig file (default true)"),
    }

    name = "itv0030"

    def __init__(
        self,
        rig: RigConfig,
        port: str | None = None,
        *,
        baud: int | None = None,
        timeout_ms: float | None = None,
        retries: int | None = None,
        banner_timeout_s: float | None = None,
        watchdog_ms: int | None = None,
        heartbeat: bool = True,
        check_rig: bool = True,
        link_timeout_ms: float | None = None,
        serial_factory: Callable[..., Any] | None = None,
    ) -> None:
        if not port:
            raise InputError(
                "backend itv0030 needs --port (a device path or a URL such as socket://host:port;"
                " see 'armctl ports')",
                field="--port",
            )
        self.rig = rig
        self.port = port
        self.n_channels = rig.n_channels
        b = rig.board
        self.baud = baud or b.baud
        self.timeout_s = (timeout_ms / 1000.0) if timeout_ms else b.reply_timeout_s
        self.retries = b.retries if retries is None else retries
        self.banner_timeout_s = b.banner_timeout_s if banner_timeout_s is None else banner_timeout_s
        self.watchdog_ms = watchdog_ms
        lt = link_timeout_ms if link_timeout_ms is not None else b.link_timeout_ms
        self._link_timeout_opt = None if lt is None else float(lt) / 1000.0
        self.link_timeout_s = self._link_timeout_opt or (
            LINK_TIMEOUT_WATCHDOG_FRACTION * self._board_watchdog_ms() / 1000.0
        )
        self.sample_period_s: float | None = None
        self.budget_s = self.timeout_s * (self.retries + 1)  # set by set_sample_period()
        self._last_ok: float | None = None  # monotonic time of the last valid reply
        self._link_started = False
        self._round_trip_s = 0.0  # SET_READ request + reply on the wire (set_sample_period)
        self.heartbeat_enabled = heartbeat
        self.check_rig = check_rig
        self._factory = serial_factory
        self._claim: Claim | None = None
        if serial_factory is None:
            self._check_port_exists()  # before anything else happens (runs: no log, exit 2)
            # one rig, one process: claimed when built, before any log exists; a second
            # process is PortInUse (exit 2) and never touches the port (armctl.hal.portlock)
            self._claim = claim_port(port)
        self.max_kpa = rig.max_kpa()
        self._fs_dkpa = np.rint(self.max_kpa * P.DKPA_PER_KPA).astype(np.int64)
        self._has_monitor = np.array([c.has_monitor for c in rig.channels], dtype=bool)
        self._set_fmt = struct.Struct(f"<{self.n_channels}H")
        self._read_fmt = struct.Struct("<B" + "hB" * self.n_channels)
        self.ser: Any = None
        self.identity: P.Identity | None = None
        self.decoder = FrameDecoder(length_ok=self._length_ok)
        self._seq = 0
        self._expect_len = 1
        self._lock = threading.RLock()
        self._dead: str | None = None
        self._opened = False
        self._idle = True  # every setpoint zero: heartbeats may keep the link alive
        self._last_tx = 0.0
        self._hb_stop = threading.Event()
        self._hb_thread: threading.Thread | None = None
        self.stats = {
            "exchanges": 0,
            "retries": 0,
            "timeouts": 0,
            "crc": 0,
            "nak": 0,
            "stale": 0,
            "heartbeats": 0,
            "unconfirmed": 0,
        }

    # -- framing helpers ----------------------------------------------------------------
    def _length_ok(self, cmd: int, n: int) -> bool:
        if cmd in (P.READY, P.IDENTIFY | P.REPLY_BIT):
            return 10 <= n <= 10 + 2 * P.MAX_CHANNELS and n % 2 == 0
        return P.reply_length(cmd, self.n_channels) == n

    def _next_seq(self) -> int:
        self._seq = (self._seq + 1) & 0xFF
        return self._seq

    def _vanished(self, e: BaseException) -> BackendError:
        self._dead = f"serial port {self.port} vanished ({e})"
        return BackendError(self._dead)

    def _write(self, frame: bytes) -> None:
        try:
            self.ser.write(frame)
        except Exception as e:  # SerialException, OSError, SerialTimeoutException
            raise self._vanished(e) from None
        self._last_tx = time.monotonic()

    def _need(self) -> int:
        """Bytes still missing from the frame at the head of the decoder's buffer (with an
        empty buffer: the expected reply, so one read returns as soon as it is complete)."""
        buf = self.decoder.buf
        if not buf:
            return self._expect_len
        if len(buf) >= 3 and buf[0] == P.SYNC[0] and buf[1] == P.SYNC[1]:
            return max(1, P.OVERHEAD + buf[2] - len(buf))
        return 1

    def _poll(self, deadline: float) -> list[Frame]:
        if time.monotonic() >= deadline:
            return []
        ser = self.ser
        try:
            data = ser.read(self._need())
            if data:
                waiting = ser.in_waiting
                if waiting:
                    data += ser.read(waiting)
        except Exception as e:  # SerialException, OSError: the port went away
            raise self._vanished(e) from None
        if not data:
            return []
        return self.decoder.feed(data)

    def _attempt(self, seq: int, expect: int, timeout: float, during_open: bool) -> Frame:
        deadline = time.monotonic() + timeout
        dec = self.decoder
        if during_open:
            self._expect_len = 1  # a banner or a reply of unknown size
        else:
            self._expect_len = P.OVERHEAD + (P.reply_length(expect, self.n_channels) or 0)
        crc0, junk0 = dec.crc_errors, dec.discarded
        while True:
            frames = self._poll(deadline)
            for f in frames:
                if f.cmd == P.READY:
                    if during_open:
                        raise _Retry("banner")
                    self._dead = f"the board on {self.port} reset during the run (ready banner)"
                    raise BackendError(self._dead + "; it vents every channel on reset")
                if f.cmd & P.REPLY_BIT:
                    # a valid reply, even a late one to an earlier request: the board is
                    # alive and receiving our frames (what link_timeout_ms watches)
                    self._last_ok = time.monotonic()
                if f.seq != seq:
                    self.stats["stale"] += 1
                    continue
                if f.cmd == P.ERROR:
                    if f.payload[1] == P.ERR_CRC:
                        raise _Retry("nak")
                    raise BackendError(f"{P.describe_error(f.payload)} ({self.port})")
                if f.cmd == expect:
                    return f
                self.stats["stale"] += 1
            if (dec.crc_errors != crc0 or dec.discarded != junk0) and not dec.buf:
                raise _Retry("crc")  # our reply arrived damaged: ask again at once
            if time.monotonic() >= deadline:
                raise _Retry("timeout")

    def _request(
        self,
        cmd: int,
        payload: bytes = b"",
        *,
        retries: int | None = None,
        timeout: float | None = None,
        during_open: bool = False,
        deadline: float | None = None,
    ) -> tuple[Frame, int]:
        """Send ``cmd`` until a paired reply arrives; returns (reply, retries used).

        Without ``deadline``: up to ``retries`` retries, then BackendError. With ``deadline``
        (monotonic s): attempts as long as the deadline allows, each cut to the time left,
        then :class:`_LinkMiss` (the caller decides)."""
        if self._dead:
            raise BackendError(self._dead)
        if self.ser is None:
            raise BackendError(f"itv0030 backend on {self.port} is not open")
        retries = self.retries if retries is None else retries
        timeout = self.timeout_s if timeout is None else timeout
        expect = cmd | P.REPLY_BIT
        reason = "timeout"
        attempt = 0
        with self._lock:
            while True:
                wait = timeout
                if deadline is not None:
                    wait = min(timeout, deadline - time.monotonic())
                    # an attempt that cannot finish in time would only keep the line busy
                    # into the next sample: stop instead
                    if wait <= 0 or (attempt and wait < self._round_trip_s):
                        raise _LinkMiss(reason, attempt)
                elif attempt > retries:
                    break
                seq = self._next_seq()
                self._write(encode_frame(seq, cmd, payload))
                try:
                    return self._attempt(seq, expect, wait, during_open), attempt
                except _Retry as r:
                    reason = r.reason
                    if reason in ("timeout", "crc", "nak"):
                        self.stats["timeouts" if reason == "timeout" else reason] += 1
                    if reason == "banner":
                        raise
                attempt += 1
        name = P.COMMAND_NAMES.get(cmd, hex(cmd))
        raise BackendError(
            f"board on {self.port}: no valid reply to {name} after {retries + 1} attempts "
            f"(last: {_describe_miss(reason, timeout)})"
        )

    # -- PressureBackend ------------------------------------------------------------------
    def open(self) -> None:
        if self._opened:
            return
        self._open_port()
        try:
            self._handshake()
        except BaseException:
            self._close_port()
            raise
        self._opened = True
        if self.heartbeat_enabled:
            self._hb_stop.clear()
            self._hb_thread = threading.Thread(
                target=self._heartbeat_loop, name="itv0030-heartbeat", daemon=True
            )
            self._hb_thread.start()

    def _check_port_exists(self) -> None:
        if "://" in self.port:
            return
        if not os.path.exists(self.port):
            raise InputError(
                f"serial port {self.port} does not exist (see 'armctl ports')", field="--port"
            )
        if not stat.S_ISCHR(os.stat(self.port).st_mode):
            raise InputError(
                f"{self.port} is not a serial port (not a character device; see 'armctl ports')",
                field="--port",
            )

    def _open_port(self) -> None:
        self._check_port_exists()
        if self._factory is None and (self._claim is None or not self._claim.held):
            self._claim = claim_port(self.port)  # released by close(): claim it again
        kwargs = {"baudrate": self.baud, "timeout": min(POLL_S, self.timeout_s)}
        try:
            if self._factory is not None:
                self.ser = self._factory(self.port, **kwargs)
            else:
                import serial  # lazy: pyserial, only when a real port is opened

                # exclusive: flock() on the device before pyserial changes its settings or
                # flushes it, against a process that left no lock file
                self.ser = serial.serial_for_url(
                    self.port, write_timeout=1.0, exclusive=True, **kwargs
                )
        except InputError:
            raise
        except Exception as e:
            if "exclusively lock" in str(e):  # flocked by a process without a lock file
                raise PortInUse(self.port, flock_holder(port_device(self.port))) from None
            if getattr(e, "errno", None) == errno.ENOTTY or "Inappropriate ioctl" in str(e):
                raise InputError(
                    f"{self.port} is not a serial port ({e})", field="--port"
                ) from None
            raise BackendError(f"cannot open serial port {self.port}: {e}") from None

    def _handshake(self) -> None:
        deadline = time.monotonic() + self.banner_timeout_s
        ident = None
        while ident is None:
            left = deadline - time.monotonic()
            try:
                reply, _ = self._request(
                    P.IDENTIFY,
                    retries=0,
                    timeout=max(0.05, min(0.25, left)),
                    during_open=True,
                )
                ident = P.Identity.unpack(reply.payload)
            except _Retry:  # a ready banner: the board just came up, ask again at once
                continue
            except BackendError:
                if self._dead:
                    raise
                if time.monotonic() >= deadline:
                    raise BackendError(
                        f"no board answered on {self.port} within {self.banner_timeout_s:g} s "
                        "(no ready banner, no reply to IDENTIFY)"
                    ) from None
        if ident.major != P.PROTOCOL_MAJOR:
            raise BackendError(
                f"the board on {self.port} speaks wire protocol v{ident.major}.{ident.minor}; "
                f"armctl speaks v{P.PROTOCOL_MAJOR}.x"
            )
        src = self.rig.source
        if ident.n_channels != self.n_channels:
            raise InputError(
                f"the board on {self.port} has {ident.n_channels} channels, the rig file "
                f"{self.n_channels}",
                file=None if src == "built-in" else src,
                field="channels",
            )
        if self.check_rig:
            for i, (fs, want) in enumerate(zip(ident.full_scale_dkpa, self._fs_dkpa, strict=True)):
                if fs != want:
                    raise InputError(
                        f"channel {i + 1}: the board's regulator full scale is {fs / 10:g} kPa, "
                        f"the rig file says {want / 10:g} kPa",
                        file=None if src == "built-in" else src,
                        field=f"channels[{i}]",
                    )
        self.identity = ident
        self._request(P.STATUS, b"\x01")  # clear RESET/WATCHDOG: armed for this session
        if self.watchdog_ms is not None:
            reply, _ = self._request(P.CONFIG, self.watchdog_ms.to_bytes(2, "little"))
            self.identity = P.Identity(
                ident.major,
                ident.minor,
                ident.n_channels,
                ident.board_id,
                int.from_bytes(reply.payload, "little"),
                ident.full_scale_dkpa,
            )
        self._request(P.VENT_ALL)
        self._idle = True

    def _heartbeat_loop(self) -> None:
        wd = (self.identity.watchdog_ms if self.identity else 500) / 1000.0
        period = max(0.005, wd / 4.0)
        while not self._hb_stop.wait(period / 2.0):
            if self._dead:
                return
            if not self._idle or time.monotonic() - self._last_tx < period:
                continue
            if not self._lock.acquire(timeout=period):
                continue
            try:
                if self._idle and time.monotonic() - self._last_tx >= period:
                    self._request(P.HEARTBEAT)
                    self.stats["heartbeats"] += 1
            except BackendError:
                pass  # the next exchange reports it
            finally:
                self._lock.release()

    def exchange(self, command_kpa: np.ndarray) -> Reading:
        cmd = np.asarray(command_kpa, dtype=float)
        n = self.n_channels
        if cmd.shape != (n,):
            raise BackendError(f"itv0030: expected {n} commands, got shape {cmd.shape}")
        reject_out_of_range(cmd, (cmd >= 0.0) & (cmd <= self.max_kpa), self.max_kpa)
        dk = np.minimum(np.rint(cmd * P.DKPA_PER_KPA).astype(np.int64), self._fs_dkpa)
        payload = self._set_fmt.pack(*dk.tolist())
        t_start = time.monotonic()
        if not self._link_started:  # the link's clock starts with the first exchange
            self._link_started = True
            self._last_ok = t_start
        if self.sample_period_s is None:  # outside a run loop: up to ``retries`` retries
            reply, retries = self._request(P.SET_READ, payload)
        else:
            try:
                reply, retries = self._request(
                    P.SET_READ, payload, deadline=t_start + self.budget_s
                )
            except _LinkMiss as miss:
                return self._unconfirmed(miss, dk)
        self._last_ok = time.monotonic()
        self._idle = not dk.any()
        vals = self._read_fmt.unpack(reply.payload)
        flags = vals[0]
        mon = np.array(vals[1::2], dtype=float) / P.DKPA_PER_KPA
        cf = vals[2::2]
        if not self._has_monitor.all() or any(f & P.CF_NO_MONITOR for f in cf):
            bad = np.array([bool(f & P.CF_NO_MONITOR) for f in cf]) | ~self._has_monitor
            mon[bad] = np.nan
        faults = P.channel_fault_names(cf) if flags & P.BF_FAULT else ()
        if flags & P.BF_RESET:
            self._dead = f"the board on {self.port} reset during the run"
            raise BackendError(self._dead + "; it vents every channel on reset")
        self.stats["exchanges"] += 1
        self.stats["retries"] += retries
        return Reading(measured_kpa=mon, t_ns=time.monotonic_ns(), faults=faults, retries=retries)

    def _unconfirmed(self, miss: _LinkMiss, dk: np.ndarray) -> Reading:
        """No valid reply within the budget: an unconfirmed sample, or, once no exchange has
        succeeded for link_timeout_s, the BackendError that ends the run."""
        now = time.monotonic()
        self.stats["unconfirmed"] += 1
        silent = now - (self._last_ok or now)
        if silent >= self.link_timeout_s:
            # not marked dead: the safe state still tries to vent (the watchdog backs it up)
            raise BackendError(
                f"the link to the board on {self.port} is down: no valid reply for "
                f"{silent * 1000:.0f} ms (link_timeout_ms {self.link_timeout_s * 1000:g}; last: "
                f"{_describe_miss(miss.reason, self.budget_s)})"
            )
        if dk.any():
            self._idle = False  # the board may hold this setpoint: no idle heartbeats
        return Reading(
            measured_kpa=np.full(self.n_channels, np.nan),
            t_ns=time.monotonic_ns(),
            retries=max(0, miss.attempts - 1),
            confirmed=False,
        )

    def set_sample_period(self, period_s: float) -> None:
        """Fit exchanges to the run loop (called by the runner before its first sample): each
        takes at most BUDGET_FRACTION of ``period_s``; the default link timeout follows.
        InputError when the link is too slow for the rate or the timeout is not below the
        board's watchdog."""
        period_s = float(period_s)
        reply_len = P.reply_length(P.SET_READ | P.REPLY_BIT, self.n_channels) or 0
        frame_s = 10.0 / self.baud * (2 * P.OVERHEAD + 2 * self.n_channels + reply_len)
        poll = min(POLL_S, BUDGET_FRACTION * period_s / 8.0)
        budget = BUDGET_FRACTION * period_s - poll  # a read may overrun the deadline by a poll
        if frame_s > budget:
            raise InputError(
                f"one exchange takes {frame_s * 1000:.2f} ms at {self.baud} baud, more than "
                f"{budget * 1000:.2f} ms ({BUDGET_FRACTION:g} of the {period_s * 1000:g} ms "
                "sample period): lower --rate or raise the baud rate",
                field="--rate",
            )
        self.sample_period_s = period_s
        self.budget_s = budget
        self._round_trip_s = frame_s
        if self.ser is not None and getattr(self.ser, "timeout", None) != poll:
            with contextlib.suppress(Exception):
                self.ser.timeout = poll  # reads return by the budget's deadline
        wd_s = (self.identity.watchdog_ms if self.identity else self._board_watchdog_ms()) / 1e3
        if self._link_timeout_opt is not None:
            lt = self._link_timeout_opt
            if lt >= wd_s:
                raise InputError(
                    f"link_timeout_ms {lt * 1000:g} must be below the board watchdog "
                    f"({wd_s * 1000:g} ms)",
                    field="link_timeout_ms",
                )
            if lt < period_s:
                raise InputError(
                    f"link_timeout_ms {lt * 1000:g} is shorter than one sample "
                    f"({period_s * 1000:g} ms)",
                    field="link_timeout_ms",
                )
        else:
            lt = LINK_TIMEOUT_WATCHDOG_FRACTION * wd_s
            lt = max(lt, min(LINK_TIMEOUT_MIN_PERIODS * period_s, 0.9 * wd_s))
        self.link_timeout_s = lt

    def _board_watchdog_ms(self) -> int:
        return int(self.watchdog_ms or self.rig.board.watchdog_ms)

    def vent(self) -> bool:
        if self.ser is None or self._dead:
            return False
        if not self._lock.acquire(timeout=2.0):
            return False
        try:
            self._request(P.VENT_ALL)
            self._idle = True
            return True
        except Exception:
            return False
        finally:
            self._lock.release()

    def close(self) -> None:
        self._hb_stop.set()
        t = self._hb_thread
        if t is not None and t is not threading.current_thread():
            t.join(timeout=2.0)
        self._hb_thread = None
        self._close_port()
        self._opened = False
        claim, self._claim = self._claim, None
        if claim is not None:
            claim.release()

    def _close_port(self) -> None:
        ser, self.ser = self.ser, None
        if ser is not None:
            with contextlib.suppress(Exception):
                ser.close()

    # -- extra board commands (diagnostics, tests) ----------------------------------------
    def read(self) -> P.ReadAll:
        reply, _ = self._request(P.READ)
        return P.ReadAll.unpack(reply.payload, self.n_channels)

    def status(self, clear: bool = False) -> P.Status:
        reply, _ = self._request(P.STATUS, b"\x01" if clear else b"\x00")
        return P.Status.unpack(reply.payload, self.n_channels)

    def heartbeat(self) -> int:
        reply, _ = self._request(P.HEARTBEAT)
        return reply.payload[0]

    def set_all(self, command_kpa: np.ndarray) -> int:
        dk = np.rint(np.asarray(command_kpa, dtype=float) * P.DKPA_PER_KPA).astype(np.int64)
        reply, _ = self._request(P.SET_ALL, self._set_fmt.pack(*dk.tolist()))
        self._idle = not dk.any()
        return reply.payload[0]

    def describe(self) -> dict[str, Any]:
        ident = self.identity
        return {
            "backend": self.name,
            "port": self.port,
            "baud": self.baud,
            "n_channels": self.n_channels,
            "rig": self.rig.name,
            "rig_source": self.rig.source,
            "regulators": [c.part or c.model for c in self.rig.channels],
            "max_kpa": self.max_kpa.tolist(),
            "protocol": f"{ident.major}.{ident.minor}" if ident else None,
            "board_id": f"0x{ident.board_id:08x}" if ident else None,
            "watchdog_ms": ident.watchdog_ms if ident else None,
            "timeout_ms": self.timeout_s * 1000.0,
            "retries_allowed": self.retries,
            "exchange_budget_ms": round(self.budget_s * 1000.0, 3),
            "link_timeout_ms": round(self.link_timeout_s * 1000.0, 3),
            "stats": dict(self.stats),
        }
