"""The live view's cost to the loop (issue 22), measured in one run of this script: each rate
runs without --live, with one subscribed client, and with one connected client that never
reads, in each scheduling; the subscribed client's share of /pressure/measured and its
sample-to-client latency.

    .venv/bin/python benchmarks/bench_live.py              # 20 s per case at 100 Hz and 1 kHz
    .venv/bin/python benchmarks/bench_live.py --seconds 60
    .venv/bin/python benchmarks/bench_live.py --sched default,realtime
    .venv/bin/python benchmarks/bench_live.py --json       # one JSON object
    .venv/bin/python benchmarks/bench_live.py --quick      # a smoke run: 1 s per case, default

Schedulings (--sched, all three by default): ``normal``, the loop at normal priority (as
where SCHED_FIFO is not permitted: CI, a user without CAP_SYS_NICE); ``default``, what a run
does by itself (SCHED_FIFO at >= 500 Hz when permitted, else normal); ``realtime``, as
``--realtime`` (SCHED_FIFO at every rate when permitted). Each case prints the scheduling the
run reports and the process's CPU use (CPU time over wall time, all threads).

Each case is the real run loop (run_schedule, real monotonic clock, predictions on, fake rig)
logging to an MCAP file; with --live the log is mirrored to a Foxglove WebSocket server
(armctl.live) on loopback. The clients are separate processes (as Foxglove is): the
subscribed one subscribes to every channel as it is advertised and measures, for every
/pressure/measured frame, its arrival (CLOCK_REALTIME) minus the frame's log time (the
sample's wall time); the idle one subscribes to everything and never reads a byte.
Targets: 100 Hz 0 missed; 1 kHz <= 0.1 % missed; p99 lateness within 0.1 ms of the run
without --live; the subscribed client gets >= 99 % of /pressure/measured at 100 Hz with
<= 50 ms p99 latency; the idle client changes none of these. Last, the log thread's cost of
handing one message to the server (nobody connected, one subscribed client). Figures depend
on the machine's load (printed with them).
"""

from __future__ import annotations

import argparse
import json
import os
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_runner import make_schedule  # noqa: E402 - the runner benchmark's schedule

TARGET_MISSED = {100.0: 0.0, 1000.0: 0.001}
TARGET_P99_DELTA_MS = 0.1
TARGET_SHARE = 0.99
TARGET_LATENCY_P99_MS = 50.0
SUB = "foxglove.sdk.v1"


# ---------------------------------------------------------------------- client processes
def client_main(port: int, mode: str) -> int:
    """A client in its own process: prints "ready" once connected, then (subscribed) a JSON
    line of what it received when the run's exit status arrives."""
    from websockets.sync.client import connect

    ws = connect(f"ws://127.0.0.1:{port}", subprotocols=[SUB], max_queue=4)
    ws.__enter__()
    topics: dict[int, str] = {}
    counts: dict[str, int] = {}
    samples: set[int] = set()
    lat: list[int] = []
    print("ready", flush=True)
    while True:
        msg = ws.recv()
        if isinstance(msg, bytes):
            now = time.time_ns()
            sub, t = struct.unpack_from("<xIQ", msg)
            topic = topics[sub]
            counts[topic] = counts.get(topic, 0) + 1
            if topic == "/pressure/measured":
                samples.add(struct.unpack_from("<Q", msg, 13 + 4)[0])
                lat.append(now - t)
            continue
        obj = json.loads(msg)
        if obj.get("op") == "advertise":
            subs = []
            for ch in obj["channels"]:
                sid = len(topics) + 1
                topics[sid] = ch["topic"]
                subs.append({"id": sid, "channelId": ch["id"]})
            ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
            if mode == "idle":
                break  # subscribed to everything, never reads again
        elif obj.get("op") == "status" and obj.get("id") == "exit":
            break
    if mode == "idle":
        time.sleep(3600)  # killed by the benchmark
        return 0
    a = np.asarray(lat, dtype=float) / 1e6
    print(json.dumps({
        "samples": len(samples),
        "frames": counts,
        "latency_p50_ms": float(np.percentile(a, 50)) if a.size else None,
        "latency_p99_ms": float(np.percentile(a, 99)) if a.size else None,
        "latency_max_ms": float(a.max()) if a.size else None,
    }), flush=True)
    ws.close()
    return 0


def _client(port: int, mode: str) -> subprocess.Popen:
    proc = subprocess.Popen(
        [sys.executable, __file__, "--client", str(port), "--mode", mode],
        stdout=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout is not None and proc.stdout.readline().strip() == "ready"
    return proc


# ---------------------------------------------------------------------- one case
SCHEDS = ("normal", "default", "realtime")


def run_case(
    rate_hz: float, seconds: float, mode: str, out_dir: Path, sched: str = "default"
) -> dict:
    from armctl.hal.registry import create_backend
    from armctl.live import parse_address, start_live
    from armctl.log.writer import LogWriter
    from armctl.model import load_arm
    from armctl.runner.engine import run_schedule

    sch = make_schedule(rate_hz, seconds)
    path = out_dir / f"{mode}-{sched}-{rate_hz:g}.mcap"
    log = LogWriter(path)
    live = client = None
    if mode != "off":
        live = start_live(parse_address("127.0.0.1:0"))
        live.attach(log)
        client = _client(live.port, "subscribed" if mode == "subscribed" else "idle")
    load0 = os.getloadavg()[0]
    auto = {} if sched == "default" else {"auto_realtime_hz": None}
    try:
        cpu0, wall0 = time.process_time(), time.perf_counter()
        res = run_schedule(sch, create_backend("fake"), arm=load_arm(None), log=log,
                           run_dir=out_dir, realtime=sched == "realtime", **auto)
        cpu, wall = time.process_time() - cpu0, time.perf_counter() - wall0
        got = None
        if client is not None and mode == "subscribed":
            out, _ = client.communicate(timeout=30)
            got = json.loads(out.strip().splitlines()[-1])
    finally:
        if client is not None and client.poll() is None:
            client.kill()
            client.wait()
        if live is not None:
            live.stop()
    total = res.samples + res.missed
    r = {
        "rate_hz": rate_hz,
        "mode": mode,
        "seconds": seconds,
        "exit_code": res.exit_code,
        "samples": res.samples,
        "missed": res.missed,
        "missed_fraction": res.missed / total if total else 0.0,
        "lateness_p50_ms": (res.lateness_p50_ns or 0) / 1e6,
        "lateness_p99_ms": (res.lateness_p99_ns or 0) / 1e6,
        "lateness_max_ms": (res.lateness_max_ns or 0) / 1e6,
        "predictions_dropped": res.predictions_dropped,
        "live_messages": live.messages if live is not None else 0,
        "loadavg_1min_before": round(load0, 2),
        "sched": sched,
        "scheduling": res.extra.get("scheduling", {}).get("policy", "?"),
        "cpu_percent": round(100 * cpu / wall, 1) if wall > 0 else 0.0,
        "notes": res.extra.get("notes", []),
    }
    if got is not None:
        r["client"] = got
        r["client_share"] = got["samples"] / res.samples if res.samples else 0.0
    path.unlink(missing_ok=True)
    return r


def sink_cost(n: int) -> dict:
    """The log thread's cost of handing one /pressure/measured-sized message to the server,
    with nobody connected and with one subscribed client (a separate process)."""
    from armctl.live import parse_address, start_live
    from armctl.log import topics as lt

    lay = lt.pressure_measured(6)
    data = b"\x00\x01\x00\x00" + bytes(lay.length - 4)
    live = start_live(parse_address("127.0.0.1:0"))
    out = {}
    try:
        live.on_channel("/pressure/measured", lay.name, "ros2msg", lay.msg_text.encode(), "cdr",
                        {})
        for label in ("no_client", "subscribed"):
            client = _client(live.port, "subscribed") if label == "subscribed" else None
            time.sleep(0.3 if client else 0.0)  # its subscription is in
            t = time.perf_counter()
            for i in range(n):
                live.on_message("/pressure/measured", data, i)
            out[f"{label}_us_per_message"] = (time.perf_counter() - t) / n * 1e6
            if client is not None:
                live.on_close({"exit_code": "0"})
                got, _ = client.communicate(timeout=30)
                out["client_got"] = json.loads(got.strip().splitlines()[-1])["frames"]
    finally:
        live.stop()
    out["messages"] = n
    return out


def judge(cases: list[dict]) -> list[str]:
    """The targets, each as a line "ok ..." or "MISSED ..."."""
    lines = []
    for sched in [s for s in SCHEDS if any(c["sched"] == s for c in cases)]:
        for rate in sorted({c["rate_hz"] for c in cases if c["sched"] == sched}):
            by = {c["mode"]: c for c in cases if c["rate_hz"] == rate and c["sched"] == sched}
            lines += _judge_rate(rate, f"{sched} ({by['off']['scheduling']})", by)
    return lines


def _judge_rate(rate: float, sched: str, by: dict[str, dict]) -> list[str]:
    lines = []
    off = by["off"]
    for mode in ("off", "subscribed", "idle"):
        c = by[mode]
        want = TARGET_MISSED.get(rate, 0.001)
        ok = c["missed_fraction"] <= want
        lines.append(f"{'ok' if ok else 'MISSED'}: {sched} {rate:g} Hz {mode}: missed "
                     f"{100 * c['missed_fraction']:.3f} % (target <= {100 * want:.1f} %)")
        if mode != "off":
            d = c["lateness_p99_ms"] - off["lateness_p99_ms"]
            lines.append(f"{'ok' if d <= TARGET_P99_DELTA_MS else 'MISSED'}: {sched} "
                         f"{rate:g} Hz {mode}: p99 lateness {c['lateness_p99_ms']:.3f} ms, "
                         f"{d:+.3f} ms vs without --live (target <= +{TARGET_P99_DELTA_MS} ms)")
    sub = by["subscribed"]
    if rate == 100.0 and "client" in sub:
        share, p99 = sub["client_share"], sub["client"]["latency_p99_ms"] or float("inf")
        lines.append(f"{'ok' if share >= TARGET_SHARE else 'MISSED'}: {sched} 100 Hz client "
                     f"got {100 * share:.2f} % of /pressure/measured (target >= 99 %)")
        lines.append(f"{'ok' if p99 <= TARGET_LATENCY_P99_MS else 'MISSED'}: {sched} 100 Hz "
                     f"sample-to-client p99 {p99:.2f} ms (target <= 50 ms)")
    return lines


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="length of each case (20)")
    ap.add_argument("--rates", default="100,1000", help="rates in Hz (100,1000)")
    ap.add_argument("--json", action="store_true", help="one JSON object on stdout")
    ap.add_argument("--quick", action="store_true", help="a few seconds: 1 s per case")
    ap.add_argument("--sched", default=None,
                    help="schedulings to run, of normal,default,realtime (all three; --quick: "
                    "default)")
    ap.add_argument("--realtime", action="store_true",
                    help="only --sched realtime: SCHED_FIFO (root or CAP_SYS_NICE; else a note)")
    ap.add_argument("--client", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--mode", default="subscribed", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.client is not None:
        return client_main(args.client, args.mode)
    if args.quick:
        args.seconds = 1.0
    sched = args.sched or ("default" if args.quick else ",".join(SCHEDS))
    scheds = ["realtime"] if args.realtime else [s.strip() for s in sched.split(",")]
    bad = [s for s in scheds if s not in SCHEDS]
    if bad:
        ap.error(f"--sched: unknown {', '.join(bad)} (of {', '.join(SCHEDS)})")
    cases = []
    with tempfile.TemporaryDirectory(prefix="bench_live_") as tmp:
        for rate in (float(r) for r in args.rates.split(",") if r.strip()):
            for sched in scheds:
                for mode in ("off", "subscribed", "idle"):  # interleaved: the same load
                    cases.append(run_case(rate, args.seconds, mode, Path(tmp), sched))
                    if not args.json:
                        _print(cases[-1])
    cost = sink_cost(2000 if args.quick else 50_000)
    verdict = judge(cases)
    if args.json:
        print(json.dumps({"benchmark": "live", "cpu_count": os.cpu_count(), "cases": cases,
                          "sink_cost": cost, "targets": verdict}))
    else:
        print(f"handing one message to the server: {cost['no_client_us_per_message']:.2f} us "
              f"with no client, {cost['subscribed_us_per_message']:.2f} us with one subscribed "
              f"client ({cost['messages']} messages)")
        print("\n".join(verdict))
    failed = [f"{c['sched']} {c['rate_hz']:g} Hz {c['mode']}" for c in cases
              if c["exit_code"] != 0]
    if failed:
        print(f"runs failed: {', '.join(failed)}", file=sys.stderr)
        return 1
    return 0


def _print(c: dict) -> None:
    line = (
        f"{c['sched']:>8} ({c['scheduling']}) {c['rate_hz']:>6g} Hz {c['mode']:>10}: "
        f"{c['samples']} samples, missed {c['missed']} "
        f"({100 * c['missed_fraction']:.3f} %); lateness p50 {c['lateness_p50_ms']:.3f} ms, "
        f"p99 {c['lateness_p99_ms']:.3f} ms, max {c['lateness_max_ms']:.3f} ms; "
        f"CPU {c['cpu_percent']:.0f} %; live messages {c['live_messages']}; "
        f"load {c['loadavg_1min_before']}"
        + (f"; notes: {'; '.join(c['notes'])}" if c.get("notes") else "")
    )
    if "client" in c:
        g = c["client"]
        line += (f"; client got {g['samples']} samples ({100 * c['client_share']:.2f} %), "
                 f"latency p50 {g['latency_p50_ms']:.2f} ms p99 {g['latency_p99_ms']:.2f} ms")
    print(line, flush=True)


if __name__ == "__main__":
    sys.exit(main())
