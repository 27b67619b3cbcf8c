"""The board emulator: wire protocol v1 over a pty or a TCP socket, paced at the baud rate.

``armctl emulate [--pty | --tcp HOST:PORT] ...`` (or ``python -m armctl.sim.emulator ...``,
same options) prints the device path or URL it serves as its first stdout line, then serves
:class:`armctl.sim.board.Board` (the same simulated regulators as the fake backend) until
SIGTERM/SIGINT. Bytes are paced both ways at 10 bit-times per byte (8N1): the reply to a frame
starts when the frame's last byte would have arrived and is delivered when its own last
byte would have been sent. Fault injection: corrupted bytes (both directions), dropped
replies, added latency, stuck channels, a hung board (``--die-after``), an abrupt exit
(``--exit-after``).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import random
import select
import signal
import socket
import sys
import time
from collections import deque
from dataclasses import dataclass, field

from armctl.errors import InputError
from armctl.hal.fake import channel_index
from armctl.hal.rig import load_rig
from armctl.sim.board import Board

SPIN_S = 0.0003  # replies due sooner than this are waited for by spinning, not by a timer
EXIT_ABRUPT = 3  # exit code of --exit-after (os._exit, nothing cleaned up)
# at most: --latency-ms and --boot-ms (1000 s), --noise-kpa (ten times an ITV0030's
# full scale), --time-scale (a board a thousand times slower)
LIMITS = {"latency_ms": 1e6, "boot_ms": 1e6, "noise_kpa": 9000.0}
MAX_TIME_SCALE = 1000.0


@dataclass
class EmulatorOptions:
    pty: bool = True
    tcp: str | None = None  # HOST:PORT
    baud: int = 115200
    corrupt_rate: float = 0.0
    drop_rate: float = 0.0
    latency_ms: float = 0.0
    stick: list[str] = field(default_factory=list)  # CH[@T]
    no_supply: list[str] = field(default_factory=list)  # CH[@T]
    die_after: float | None = None
    exit_after: float | None = None
    watchdog_ms: int | None = None
    boot_ms: float = 0.0
    seed: int = 0
    noise_kpa: float | None = None
    time_scale: float = 1.0
    rig: str | None = None
    as_json: bool = False

    def validate(self) -> None:
        for name in ("corrupt_rate", "drop_rate"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise InputError(
                    f"{v} is not a fraction in 0..1", field="--" + name.replace("_", "-")
                )
        # finite (a sweep of hostile numbers: nan, inf and 1e300 ran, a noise of nan fed NaN
        # to the ADC, a negative noise was taken)
        for name, most in LIMITS.items():
            v = getattr(self, name)
            if v is not None and not 0 <= v <= most:
                raise InputError(
                    f"must be a number from 0 to {most:g}, got {v}",
                    field="--" + name.replace("_", "-"),
                )
        for name in ("die_after", "exit_after"):
            v = getattr(self, name)
            if v is not None and not 0 <= v < math.inf:
                raise InputError("must be >= 0 seconds", field="--" + name.replace("_", "-"))
        if not 300 <= self.baud <= 4_000_000:
            raise InputError(f"{self.baud} is not a usable baud rate", field="--baud")
        if self.watchdog_ms is not None and not 20 <= self.watchdog_ms <= 60000:
            raise InputError("must be 20..60000 ms", field="--watchdog-ms")
        if not 0 < self.time_scale <= MAX_TIME_SCALE:
            raise InputError(
                f"must be above 0 and at most {MAX_TIME_SCALE:g}, got {self.time_scale}",
                field="--time-scale",
            )


def _parse_tcp(text: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    if not sep or not port.isdigit() or int(port) > 65535:
        raise InputError(f"{text!r} is not HOST:PORT", field="--tcp")
    return host or "127.0.0.1", int(port)


def _parse_channel_times(items: list[str], n: int, flag: str) -> list[tuple[int, float]]:
    out = []
    for item in items:
        ch, _, at = item.partition("@")
        try:
            t = float(at) if at else 0.0
        except ValueError:
            raise InputError(f"{item!r} is not CH[@SECONDS]", field=flag) from None
        try:
            idx = channel_index(ch, n, flag)
        except InputError as e:
            raise InputError(e.message.split(": ", 1)[-1], field=flag) from None
        out.append((idx, t))
    return out


class _Pty:
    def __init__(self) -> None:
        import pty  # lazy: POSIX only (--pty); --tcp works without it
        import tty

        self.master, self.slave = pty.openpty()
        tty.setraw(self.slave)  # no echo, no line discipline, before anyone opens it
        os.set_blocking(self.master, False)
        self.url = os.ttyname(self.slave)

    def fds(self) -> list[int]:
        return [self.master]

    def read(self, fd: int) -> bytes | None:
        try:
            return os.read(self.master, 4096)
        except BlockingIOError:
            return b""
        except OSError:
            return b""  # no reader on the other side (EIO); we keep the slave open

    def write(self, data: bytes) -> None:
        # nobody reading: the bytes are lost, as on a real line
        with contextlib.suppress(BlockingIOError, OSError):
            os.write(self.master, data)

    def connected(self) -> bool:
        return True

    def close(self) -> None:
        for fd in (self.master, self.slave):
            with contextlib.suppress(OSError):
                os.close(fd)


class _Tcp:
    def __init__(self, host: str, port: int) -> None:
        self.listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self.listener.bind((host, port))
        except OSError as e:
            raise InputError(
                f"cannot listen on {host}:{port}: {e.strerror}", field="--tcp"
            ) from None
        self.listener.listen(1)
        self.listener.setblocking(False)
        h, p = self.listener.getsockname()[:2]
        self.url = f"socket://{h}:{p}"
        self.client: socket.socket | None = None

    def fds(self) -> list[int]:
        return [self.client.fileno()] if self.client else [self.listener.fileno()]

    def accept(self) -> bool:
        try:
            c, _ = self.listener.accept()
        except BlockingIOError:
            return False
        c.setblocking(False)
        c.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.client = c
        return True

    def read(self, fd: int) -> bytes | None:
        if self.client is None:
            return b""
        try:
            data = self.client.recv(4096)
        except BlockingIOError:
            return b""
        except OSError:
            data = b""
        if not data:
            self.client.close()
            self.client = None
            return None
        return data

    def write(self, data: bytes) -> None:
        if self.client is None:
            return
        with contextlib.suppress(OSError):
            self.client.sendall(data)

    def connected(self) -> bool:
        return self.client is not None

    def close(self) -> None:
        if self.client:
            self.client.close()
        self.listener.close()


class Emulator:
    """The serving loop (single-threaded, select-based)."""

    def __init__(self, opts: EmulatorOptions) -> None:
        opts.validate()
        self.opts = opts
        rig = load_rig(opts.rig)
        self.board = Board(
            rig,
            watchdog_ms=opts.watchdog_ms,
            seed=opts.seed,
            time_scale=opts.time_scale,
            noise_kpa=opts.noise_kpa,
        )
        n = rig.n_channels
        self.sticks = sorted(_parse_channel_times(opts.stick, n, "--stick"), key=lambda x: x[1])
        self.no_supply = sorted(
            _parse_channel_times(opts.no_supply, n, "--no-supply"), key=lambda x: x[1]
        )
        self.rng = random.Random(opts.seed + 1)
        self.byte_s = 10.0 / opts.baud
        self.stop = False
        self.stats = {"rx_bytes": 0, "frames": 0, "replies": 0, "dropped": 0, "corrupted": 0}
        if opts.tcp is not None:
            self.transport: _Pty | _Tcp = _Tcp(*_parse_tcp(opts.tcp))
        else:
            self.transport = _Pty()

    @property
    def url(self) -> str:
        return self.transport.url

    def _corrupt(self, data: bytes) -> bytes:
        rate = self.opts.corrupt_rate
        if rate <= 0.0:
            return data
        out = bytearray(data)
        for i in range(len(out)):
            if self.rng.random() < rate:
                out[i] ^= self.rng.randrange(1, 256)
                self.stats["corrupted"] += 1
        return bytes(out)

    def _on_signal(self, signum, frame) -> None:  # noqa: ARG002
        self.stop = True

    def install_signal_handlers(self) -> None:
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, self._on_signal)

    def serve(self) -> None:
        o = self.opts
        self.install_signal_handlers()
        board, tr = self.board, self.transport
        tx: deque[tuple[float, bytes]] = deque()
        rx_busy = tx_busy = 0.0
        start = time.monotonic()
        boot_until = 0.0
        next_tick = start
        latency = o.latency_ms / 1000.0
        dead = False

        def send(frame: bytes, ready: float) -> None:
            nonlocal tx_busy
            t0 = max(ready, tx_busy)
            tx_busy = t0 + len(frame) * self.byte_s
            tx.append((tx_busy, self._corrupt(frame)))

        def boot(now: float) -> None:
            nonlocal boot_until, rx_busy, tx_busy
            board.reset()
            tx.clear()
            rx_busy = tx_busy = now
            boot_until = now + o.boot_ms / 1000.0
            send(board.banner(), boot_until)

        if isinstance(tr, _Pty):
            boot(start)
        while not self.stop:
            now = time.monotonic()
            elapsed = now - start
            if o.exit_after is not None and elapsed >= o.exit_after:
                sys.stdout.flush()
                os._exit(EXIT_ABRUPT)
            if o.die_after is not None and elapsed >= o.die_after:
                dead = True
            while self.sticks and board.bank.t_s >= self.sticks[0][1]:
                board.bank.stick(self.sticks.pop(0)[0])
            while self.no_supply and board.bank.t_s >= self.no_supply[0][1]:
                board.bank.set_supply(False, self.no_supply.pop(0)[0])
            wake = next_tick
            if tx:
                wake = min(wake, tx[0][0])
            timeout = min(max(wake - now, 0.0), 0.05)
            if tx and tx[0][0] - now < SPIN_S:
                # a reply is due within the timer's slack: wait for it precisely
                while time.monotonic() < tx[0][0]:
                    pass
                timeout = 0.0
            if o.exit_after is not None:
                timeout = min(timeout, max(0.0, start + o.exit_after - now))
            try:
                ready, _, _ = select.select(tr.fds(), [], [], timeout)
            except InterruptedError:
                continue
            now = time.monotonic()
            if ready:
                if isinstance(tr, _Tcp) and not tr.connected():
                    if tr.accept():
                        boot(now)
                    continue
                data = tr.read(ready[0])
                if data is None:  # TCP client went away
                    tx.clear()
                elif data and not dead and now >= boot_until:
                    self.stats["rx_bytes"] += len(data)
                    data = self._corrupt(data)
                    # the frame is complete when its last byte would have arrived; the
                    # board's answer starts then (processing now saves a wake-up)
                    rx_busy = max(now, rx_busy) + len(data) * self.byte_s
                    for rep in board.receive(data, now):
                        self.stats["frames"] += 1
                        if o.drop_rate > 0.0 and self.rng.random() < o.drop_rate:
                            self.stats["dropped"] += 1
                            continue
                        self.stats["replies"] += 1
                        send(rep, rx_busy + latency)
            while tx and tx[0][0] <= now:
                _, frame = tx.popleft()
                if not dead:
                    tr.write(frame)
            if now >= next_tick:
                board.tick(now)
                next_tick = now + 0.01
        tr.close()


def run_emulator(opts: EmulatorOptions, out=None) -> int:
    """Start serving; the first line written to ``out`` (stdout) is the URL/device path."""
    out = out or sys.stdout
    emu = Emulator(opts)
    emu.install_signal_handlers()  # before the URL goes out: a caller may signal at once
    if opts.as_json:
        line = json.dumps(
            {
                "ok": True,
                "url": emu.url,
                "mode": "tcp" if opts.tcp is not None else "pty",
                "baud": opts.baud,
                "pid": os.getpid(),
                "n_channels": emu.board.n,
                "watchdog_ms": emu.board.watchdog_ms,
            }
        )
    else:
        line = emu.url
    out.write(line + "\n")
    out.flush()
    emu.serve()
    sys.stderr.write(
        "armctl emulate: stopped; " + ", ".join(f"{k} {v}" for k, v in emu.stats.items()) + "\n"
    )
    return 0
