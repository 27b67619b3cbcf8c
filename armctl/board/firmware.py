"""The board firmware and its simavr harness: locate, build (``make -C firmware``), run.

The sources are in the checkout's ``firmware/`` directory (not in an installed wheel). The
harness (``firmware/build/armctl-board-sim``) loads an ELF on a simulated ATmega2560 and
serves it on a pty; its regulator models take their parameters from the rig file's ``sim``
section, like the Python emulator's.
"""

from __future__ import annotations

import json
import shutil
import signal
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path

from armctl.errors import ArmctlError, InputError
from armctl.hal.rig import RigConfig

FIRMWARE_DIR = Path(__file__).resolve().parents[2] / "firmware"
BUILD_DIR = FIRMWARE_DIR / "build"
HARNESS = BUILD_DIR / "armctl-board-sim"
HEX = BUILD_DIR / "armctl-board.hex"
ELF = BUILD_DIR / "armctl-board.elf"
ELF_1M = BUILD_DIR / "armctl-board-1m.elf"
ELF_HANG = BUILD_DIR / "armctl-board-hang.elf"  # test build: hangs on HEARTBEAT


def elf_problem(path: Path) -> str | None:
    """Why ``path`` is not an AVR firmware image the harness can load (None if it is one): the
    ELF magic, 32-bit little-endian, machine EM_AVR (83)."""
    try:
        with open(path, "rb") as f:
            head = f.read(20)
    except OSError as e:
        return f"cannot be read ({e.strerror})"
    if head[:4] != b"\x7fELF":
        return "not an ELF file (build one with make -C firmware)"
    if head[4] != 1 or head[5] != 1 or int.from_bytes(head[18:20], "little") != 83:
        return "an ELF file, but not an AVR (8-bit Atmel) firmware image"
    return None


def default_elf(baud: int) -> Path:
    """The shipped build for a line rate (115200 or 1000000 baud)."""
    if baud == 1_000_000:
        return ELF_1M
    if baud == 115_200:
        return ELF
    raise InputError(
        f"no firmware build runs at {baud} baud (115200 or 1000000; or pass an ELF)",
        field="--baud",
    )


def build(quiet: bool = True) -> None:
    """``make -C firmware`` (does nothing when everything is up to date)."""
    if not (FIRMWARE_DIR / "Makefile").is_file():
        raise ArmctlError(f"the firmware sources are not here ({FIRMWARE_DIR}): use a checkout")
    if shutil.which("make") is None:
        raise ArmctlError("'make' is not installed (apt-get install make)")
    p = subprocess.run(
        ["make", "-s", "-C", str(FIRMWARE_DIR)], capture_output=True, text=True, check=False
    )
    if p.returncode != 0:
        last = (p.stderr.strip() or p.stdout.strip()).splitlines()[-1:] or ["?"]
        raise ArmctlError(
            f"building the firmware failed ({last[0]}); it needs gcc-avr, avr-libc, "
            "libsimavr-dev and libelf-dev (scripts/test installs them)"
        )
    if not quiet and p.stdout:
        print(p.stdout, end="")


def harness_command(
    elf: Path,
    rig: RigConfig,
    *,
    baud: int = 115200,
    dac_log: Path | None = None,
    seed: int = 0,
    noise_kpa: float | None = None,
    stick: Sequence[tuple[int, float]] = (),
    no_supply: Sequence[tuple[int, float]] = (),
    overpressure: Sequence[tuple[int, float]] = (),
) -> list[str]:
    """The harness command line for ``elf``, with the rig's regulator parameters. Faults are
    (0-based channel, simulated seconds): a frozen output, a lost supply, a regulator failed
    open at 105 % of full scale."""
    ch = rig.channels[0]
    if rig.n_channels != 6 or any(c.max_kpa != ch.max_kpa for c in rig.channels):
        raise InputError(
            "the reference firmware drives six regulators of one model", field="channels"
        )
    sim = rig.sim
    cmd = [
        str(HARNESS),
        str(elf),
        "--baud", str(baud),
        "--max-kpa", f"{ch.max_kpa:g}",
        "--min-kpa", f"{ch.min_kpa:g}",
        "--tau-s", f"{sim.tau_s:g}",
        "--dead-band-fs", f"{sim.dead_band_fs:g}",
        "--hysteresis-fs", f"{sim.hysteresis_fs:g}",
        "--noise-kpa", f"{sim.noise_kpa if noise_kpa is None else noise_kpa:g}",
        "--seed", str(seed),
    ]  # fmt: skip
    if dac_log is not None:
        cmd += ["--dac-log", str(dac_log)]
    faults = {"--stick": stick, "--no-supply": no_supply, "--overpressure": overpressure}
    for flag, items in faults.items():
        for ch, t_s in items:
            cmd += [flag, f"{ch + 1}@{t_s:g}"]
    return cmd


def serve(cmd: list[str], *, as_json: bool = False, info: dict | None = None) -> int:
    """Run the harness until it stops: its first line (the pty path) goes to stdout first
    (as JSON with ``as_json``), SIGTERM/SIGINT are passed on; returns its exit code."""
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)

    def forward(signum, frame) -> None:  # noqa: ARG001
        if proc.poll() is None:
            proc.send_signal(signum)

    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, forward)
    first = proc.stdout.readline().strip() if proc.stdout else ""
    if not first:
        rc = proc.wait()
        raise ArmctlError(f"the firmware simulator did not start (exit {rc})")
    if as_json:
        first = json.dumps({"url": first, "mode": "pty", "pid": proc.pid, **(info or {})})
    sys.stdout.write(first + "\n")
    sys.stdout.flush()
    return proc.wait()
