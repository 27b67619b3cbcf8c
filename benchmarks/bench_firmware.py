"""The board firmware in simavr: sustained SET_READ rate against the line's limit at 115200 and
1,000,000 baud, CPU cycles per SET_READ from the simulator's cycle counter, headroom at
1 kHz, and flash/RAM use.

For each baud rate it starts ``armctl emulate --firmware --baud B`` (simulated time locked
to the wall clock, UART bytes paced at the line rate), opens the itv0030 backend on the pty
and runs back-to-back exchanges with new random setpoints on every channel (the worst case
for the DACs) for ``--seconds``. The harness's stats line (on SIGTERM) gives:

- ``busy_max_cycles``: the worst case, over every frame, of the cycles from a frame's last
  byte being parsed to its reply being queued (the firmware holds PB7 high meanwhile;
  interrupts taken during it included);
- active cycles per exchange: the cycles the AVR was not asleep (every interrupt included),
  less the idle load (ADC and timer interrupts, measured with no traffic), divided by the
  exchanges; the load at 1 kHz = idle load + 1000 x that / 16e6, the headroom 1 - load.

Targets (issue 12): >= 80 % of the limit at 115200 baud and >= 1000 exchanges/s at 1 Mbaud
(the 1 Mbaud ratio is printed too). simavr 1.6 frames UART bytes as 11 bits (it always
counts a parity bit), so the simulated board sends 10 % slower than real 8N1 hardware.

    .venv/bin/python benchmarks/bench_firmware.py [--seconds 4] [--json] [--quick]

Figures from one run on a shared machine are noisy (the host side is Python over a pty):
report them as measured.
"""

from __future__ import annotations

import argparse
import json
import re
import signal
import subprocess
import sys
import time

import numpy as np

from armctl.board import firmware as fw
from armctl.hal.registry import create_backend
from armctl.wire import protocol as P

F_CPU = 16_000_000


def harness_stats(err: str) -> dict:
    return json.loads([ln for ln in err.splitlines() if ln.startswith("{")][-1])


def idle_load(seconds: float = 1.5) -> float:
    """Fraction of the AVR's cycles not asleep with no traffic at all."""
    emu = subprocess.Popen(
        [sys.executable, "-m", "armctl", "emulate", "--firmware"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    emu.stdout.readline()
    time.sleep(seconds)
    emu.send_signal(signal.SIGTERM)
    st = harness_stats(emu.communicate(timeout=10)[1])
    return 1.0 - st["sleep_cycles"] / st["cycles"]


def measure(baud: int, seconds: float, idle: float) -> dict:
    emu = subprocess.Popen(
        [sys.executable, "-m", "armctl", "emulate", "--firmware", "--baud", str(baud)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        port = emu.stdout.readline().strip()
        b = create_backend("itv0030", port=port, options={"baud": str(baud), "heartbeat": "0"})
        b.open()
        n = b.n_channels
        req = P.OVERHEAD + P.request_length(P.SET_READ, n)
        rep = P.OVERHEAD + P.reply_length(P.SET_READ | P.REPLY_BIT, n)
        limit = baud / 10.0 / (req + rep)
        rng = np.random.default_rng(0)
        cmds = np.round(rng.uniform(0.0, 100.0, size=(1024, n)), 1)
        for k in range(50):  # warm up
            b.exchange(cmds[k])
        lat, retries, k = [], 0, 0
        t0 = time.perf_counter()
        end = t0 + seconds
        while (t := time.perf_counter()) < end:
            r = b.exchange(cmds[k & 1023])
            lat.append(time.perf_counter() - t)
            retries += r.retries
            k += 1
        elapsed = time.perf_counter() - t0
        b.vent()
        total = b.stats["exchanges"] + 4  # handshake frames and the final vent
        b.close()
    finally:
        emu.send_signal(signal.SIGTERM)
        _, err = emu.communicate(timeout=10)
    stats = harness_stats(err)
    active = stats["cycles"] - stats["sleep_cycles"] - idle * stats["cycles"]
    per_exchange = active / max(1, total)
    load_1khz = idle + 1000.0 * per_exchange / F_CPU
    lat_ms = np.array(lat) * 1e3
    rate = k / elapsed
    return {
        "baud": baud,
        "bytes_per_exchange": req + rep,
        "theoretical_exchanges_per_s": round(limit, 1),
        "exchanges_per_s": round(rate, 1),
        "ratio": round(rate / limit, 3),
        "latency_ms_p50": round(float(np.percentile(lat_ms, 50)), 3),
        "latency_ms_p99": round(float(np.percentile(lat_ms, 99)), 3),
        "retries": retries,
        "frames": stats["frames"],
        "busy_max_cycles": stats["busy_max_cycles"],
        "busy_mean_cycles": round(stats["busy_mean_cycles"], 1),
        "active_cycles_per_exchange": round(per_exchange, 1),
        "cpu_load": round(1.0 - stats["sleep_cycles"] / stats["cycles"], 3),
        "cpu_load_at_1khz": round(load_1khz, 3),
        "headroom_at_1khz": round(1.0 - load_1khz, 3),
        "dac_updates": stats["dac_updates"],
        "sim_max_lag_ms": stats["max_lag_ms"],
    }


def sizes() -> dict:
    fw.build()
    out = subprocess.run(
        ["avr-size", "-A", str(fw.ELF)], capture_output=True, text=True, check=True
    ).stdout
    sec = {m[1]: int(m[2]) for m in re.finditer(r"^(\.\w+)\s+(\d+)", out, re.M)}
    flash = sec[".text"] + sec.get(".data", 0)
    ram = sec.get(".data", 0) + sec.get(".bss", 0) + sec.get(".noinit", 0)
    return {
        "flash_bytes": flash,
        "flash_of_256k": round(flash / (256 * 1024), 4),
        "ram_bytes": ram,
        "ram_of_8k": round(ram / 8192, 3),
    }


def missing_toolchain() -> str | None:
    """What the firmware build needs and this machine lacks (None: all there). Only then may
    ``--quick`` skip the simavr part: a build that fails with the tools present is an error."""
    import shutil
    from pathlib import Path

    need = {"avr-gcc": "gcc-avr", "avr-size": "binutils-avr", "make": "make"}
    absent = [f"{tool} ({pkg})" for tool, pkg in need.items() if shutil.which(tool) is None]
    if not Path("/usr/include/simavr/sim_avr.h").is_file() and not fw.HARNESS.is_file():
        absent.append("simavr headers (libsimavr-dev)")
    return ", ".join(absent) or None


def line_limits() -> list[dict]:
    """The wire protocol's SET_READ exchange and the line's limit, without the firmware."""
    n = 6
    req = P.OVERHEAD + P.request_length(P.SET_READ, n)
    rep = P.OVERHEAD + P.reply_length(P.SET_READ | P.REPLY_BIT, n)
    return [
        {"baud": b, "bytes_per_exchange": req + rep, "limit_per_s": round(b / 10 / (req + rep), 1)}
        for b in (115200, 1_000_000)
    ]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=4.0)
    ap.add_argument("--json", action="store_true")
    ap.add_argument(
        "--quick", action="store_true",
        help="a few seconds: 0.4 s per baud rate; without the AVR toolchain, the line limits "
        "only (the reason is printed)",
    )  # fmt: skip
    a = ap.parse_args()
    if a.quick:
        a.seconds = 0.4
        absent = missing_toolchain()
        if absent is not None:
            for r in line_limits():
                print(f"{r['baud']} baud: {r['bytes_per_exchange']} bytes per SET_READ "
                      f"exchange, line limit {r['limit_per_s']:.1f} exchanges/s")  # fmt: skip
            print(f"skipped the simavr measurement: not installed: {absent}")
            return
    idle = idle_load(0.3 if a.quick else 1.5)
    runs = [measure(b, a.seconds, idle) for b in (115200, 1_000_000)]
    res = {"size": sizes(), "idle_cpu_load": round(idle, 3), "runs": runs}
    fast = res["runs"][1]
    res["targets_met"] = bool(runs[0]["ratio"] >= 0.8 and fast["exchanges_per_s"] >= 1000)
    if a.json:
        print(json.dumps(res))
        return
    s = res["size"]
    print(f"firmware: flash {s['flash_bytes']} B ({s['flash_of_256k']:.1%} of 256 KiB), "
          f"RAM {s['ram_bytes']} B ({s['ram_of_8k']:.1%} of 8 KiB) static; idle CPU load "
          f"{res['idle_cpu_load']:.1%}")  # fmt: skip
    for r in res["runs"]:
        print(f"{r['baud']} baud, {r['bytes_per_exchange']} bytes per SET_READ exchange")
        print(f"  limit {r['theoretical_exchanges_per_s']:8.1f}/s  measured "
              f"{r['exchanges_per_s']:8.1f}/s  ratio {r['ratio']:.1%}  "
              f"(round trip p50 {r['latency_ms_p50']} ms, p99 {r['latency_ms_p99']} ms, "
              f"retries {r['retries']})")  # fmt: skip
        print(f"  cycles per frame: worst {r['busy_max_cycles']}, mean {r['busy_mean_cycles']}; "
              f"{r['active_cycles_per_exchange']:.0f} per exchange with its interrupts "
              f"(CPU load {r['cpu_load']:.1%})")  # fmt: skip
    print(f"at 1 kHz (1 Mbaud figures): CPU load {fast['cpu_load_at_1khz']:.1%}, headroom "
          f"{fast['headroom_at_1khz']:.1%}")  # fmt: skip
    print("targets met" if res["targets_met"] else "targets NOT met")


if __name__ == "__main__":
    main()
