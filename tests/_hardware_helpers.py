"""Hardware-area test helpers: an exact-exchange fake serial port and an emulator process.

``ExpectedSerial`` is the only mock in the hardware tests (PyMeasure's expected_protocol
pattern): every write must equal the next expected bytes, its scripted reply is fed back,
and :meth:`ExpectedSerial.assert_all_used` checks that every pair was consumed.
"""

from __future__ import annotations

import contextlib
import os
import select
import signal
import subprocess
import sys
import termios
import time
import tty
from collections.abc import Iterator
from pathlib import Path

from armctl.wire.codec import Frame, FrameDecoder, encode_frame

PY = os.environ.get("ARMCTL_TEST_PYTHON", sys.executable)
ROOT = Path(__file__).resolve().parents[1]


class ExpectedSerial:
    def __init__(self, pairs: list[tuple[bytes | None, bytes | None]]) -> None:
        self.pairs = list(pairs)
        self.i = 0
        self.rx = bytearray()
        self.closed = False
        self.kwargs: dict = {}
        self.fail_read: BaseException | None = None
        self.fail_write: BaseException | None = None
        self._deliver_unsolicited()

    def _deliver_unsolicited(self) -> None:
        while self.i < len(self.pairs) and self.pairs[self.i][0] is None:
            self.rx += self.pairs[self.i][1] or b""
            self.i += 1

    # the part of pyserial's API the driver uses
    def __call__(self, port: str, **kwargs) -> ExpectedSerial:  # as a serial_factory
        self.kwargs = dict(kwargs, port=port)
        return self

    def write(self, data: bytes) -> int:
        if self.fail_write is not None:
            raise self.fail_write
        assert self.i < len(self.pairs), f"unexpected write {bytes(data).hex(' ')}"
        want, reply = self.pairs[self.i]
        assert bytes(data) == want, (
            f"write #{self.i}: got {bytes(data).hex(' ')}, expected {want.hex(' ')}"
        )
        self.i += 1
        self.rx += reply or b""
        self._deliver_unsolicited()
        return len(data)

    def read(self, n: int = 1) -> bytes:
        if self.fail_read is not None:
            raise self.fail_read
        out = bytes(self.rx[:n])
        del self.rx[:n]
        return out

    @property
    def in_waiting(self) -> int:
        return len(self.rx)

    def close(self) -> None:
        self.closed = True

    def assert_all_used(self) -> None:
        assert self.i == len(self.pairs), f"{len(self.pairs) - self.i} expected exchanges unused"
        assert not self.rx, f"unread reply bytes left: {bytes(self.rx).hex(' ')}"


def emulator_cmd(*args: str, standalone: bool = False) -> list[str]:
    """``python -m armctl emulate ...`` (the CLI); ``standalone``: ``-m armctl.cli.emulate``."""
    if standalone:
        return [PY, "-m", "armctl.cli.emulate", *args]
    return [PY, "-m", "armctl", "emulate", *args]


class EmulatorProcess:
    def __init__(self, *args: str, standalone: bool = False) -> None:
        self.proc = subprocess.Popen(
            emulator_cmd(*args, standalone=standalone),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        line = self.proc.stdout.readline().strip()
        if not line:
            err = self.proc.stderr.read()
            raise RuntimeError(f"emulator did not start: {err}")
        self.first_line = line
        self.url = line

    def stop(self, sig: int = signal.SIGTERM, timeout: float = 5.0) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        try:
            return self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            return self.proc.wait()


@contextlib.contextmanager
def emulator(*args: str, standalone: bool = False) -> Iterator[EmulatorProcess]:
    emu = EmulatorProcess(*args, standalone=standalone)
    try:
        yield emu
    finally:
        emu.stop()
        emu.proc.stdout.close()
        emu.proc.stderr.close()


# -- both targets (the ``target`` fixture in conftest.py) ---------------------------------
def target_emulator(target: str, *args: str, firmware_args: tuple[str, ...] = ()):
    """``emulator(...)`` for ``target``: ``--pty *args`` for the Python emulator,
    ``--firmware *firmware_args`` for the firmware (no line faults, no time scale)."""
    if target == "firmware":
        return emulator("--firmware", *firmware_args)
    return emulator("--pty", *args)


class Link:
    """The host end of the pty, raw, without the driver: bytes out, frames back."""

    def __init__(self, path: str) -> None:
        self.fd = os.open(path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        tty.setraw(self.fd, termios.TCSANOW)  # not TCSAFLUSH: keep a banner already sent
        self.dec = FrameDecoder()
        self.pending: list[Frame] = []

    def frames(self, count: int, timeout: float = 1.0) -> list[Frame]:
        end = time.monotonic() + timeout
        while len(self.pending) < count:
            left = end - time.monotonic()
            if left <= 0:
                break
            r, _, _ = select.select([self.fd], [], [], left)
            if r:
                self.pending += self.dec.feed(os.read(self.fd, 4096))
        out, self.pending = self.pending[:count], self.pending[count:]
        assert len(out) == count, f"expected {count} frames, got {out}"
        return out

    def drain(self, quiet: float = 0.2) -> list[Frame]:
        """Every frame that arrives until the line has been quiet for ``quiet`` seconds."""
        while select.select([self.fd], [], [], quiet)[0]:
            self.pending += self.dec.feed(os.read(self.fd, 4096))
        out, self.pending = self.pending, []
        return out

    def send(self, data: bytes) -> None:
        os.write(self.fd, data)

    def ask(self, seq: int, cmd: int, payload: bytes = b"") -> Frame:
        self.send(encode_frame(seq, cmd, payload))
        (fr,) = self.frames(1)
        assert fr.seq == seq
        return fr

    def close(self) -> None:
        os.close(self.fd)
