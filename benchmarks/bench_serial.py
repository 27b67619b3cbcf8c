"""Sustained SET_READ rate of the itv0030 backend over a real pty against the line's limit.

Starts ``armctl emulate --pty`` (bytes paced at the baud rate, as a UART would), opens the
backend on it and runs back-to-back exchanges for ``--seconds``. The theoretical limit is
one request frame plus one reply frame per exchange at 10 bit-times per byte (8N1):
for six channels 19 + 26 = 45 bytes, 256 exchanges/s at 115200 baud. Target: >= 80 %.

    .venv/bin/python benchmarks/bench_serial.py [--seconds 5] [--baud 115200] [--json] [--quick]

Figures from one run on a shared machine are noisy: report them as measured.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time

import numpy as np

from armctl.hal.registry import create_backend
from armctl.wire import protocol as P


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--baud", type=int, default=115200)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--quick", action="store_true", help="a few seconds: 1 s of exchanges")
    a = ap.parse_args()
    if a.quick:
        a.seconds = 1.0

    emu = subprocess.Popen(
        [sys.executable, "-m", "armctl", "emulate", "--pty", "--baud", str(a.baud)],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    try:
        port = emu.stdout.readline().strip()
        b = create_backend("itv0030", port=port, options={"baud": str(a.baud)})
        b.open()
        n = b.n_channels
        req = P.OVERHEAD + P.request_length(P.SET_READ, n)
        rep = P.OVERHEAD + P.reply_length(P.SET_READ | P.REPLY_BIT, n)
        limit = a.baud / 10.0 / (req + rep)
        rng = np.random.default_rng(0)
        cmds = rng.uniform(0.0, 100.0, size=(1024, n))
        for k in range(20):  # warm up
            b.exchange(cmds[k])
        lat = []
        retries = 0
        t0 = time.perf_counter()
        end = t0 + a.seconds
        k = 0
        while True:
            t = time.perf_counter()
            if t >= end:
                break
            r = b.exchange(cmds[k & 1023])
            lat.append(time.perf_counter() - t)
            retries += r.retries
            k += 1
        elapsed = time.perf_counter() - t0
        b.vent()
        b.close()
    finally:
        emu.terminate()
        emu.wait(timeout=10)
    lat_ms = np.array(lat) * 1e3
    rate = k / elapsed
    res = {
        "baud": a.baud,
        "channels": n,
        "bytes_per_exchange": req + rep,
        "theoretical_exchanges_per_s": round(limit, 1),
        "exchanges": k,
        "seconds": round(elapsed, 3),
        "exchanges_per_s": round(rate, 1),
        "ratio": round(rate / limit, 3),
        "target_ratio": 0.8,
        "wire_time_ms": round((req + rep) * 10.0 / a.baud * 1e3, 3),
        "latency_ms_p50": round(float(np.percentile(lat_ms, 50)), 3),
        "latency_ms_p99": round(float(np.percentile(lat_ms, 99)), 3),
        "latency_ms_max": round(float(lat_ms.max()), 3),
        "retries": retries,
    }
    if a.json:
        print(json.dumps(res))
        return
    print(f"itv0030 over a pty at {a.baud} baud, {n} channels, {req}+{rep} bytes per exchange")
    print(f"  theoretical limit   {limit:8.1f} exchanges/s ({res['wire_time_ms']} ms on the wire)")
    print(f"  measured            {rate:8.1f} exchanges/s over {elapsed:.1f} s ({k} exchanges)")
    ok = "meets" if rate / limit >= 0.8 else "misses"
    print(f"  ratio               {rate / limit:8.1%}  ({ok} the 80 % target)")
    print(
        f"  round trip          p50 {res['latency_ms_p50']:.3f} ms  "
        f"p99 {res['latency_ms_p99']:.3f} ms  max {res['latency_ms_max']:.3f} ms"
    )
    print(f"  retries             {retries}")


if __name__ == "__main__":
    main()
