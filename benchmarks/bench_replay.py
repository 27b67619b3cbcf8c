"""Replay timing, analysis and predict-only throughput (area G). Prints figures measured in
this one run; they are noisy on a shared machine.

1. Replay timing error on the fake rig with the real clock: a 20 s 100 Hz log at --rate 1 and
   a 10-minute 100 Hz log at --rate 10 (1 kHz loop). Reported: the runner's lateness
   (sample start after its absolute deadline) p50/p99/max, missed samples, and the achieved
   sample times against the recorded ones scaled by the rate (p50/p99/max, end drift).
   Target: p99 <= 1 ms.
2. Throughput on a synthetic one-hour 100 Hz log (360 000 samples written with the LogWriter:
   commands, measured pressures, protocol steps and captures with level tags, predictions and
   50 Hz tip markers): ``armctl analyze`` and ``armctl replay --predict-only`` in samples/s.

    .venv/bin/python benchmarks/bench_replay.py [--quick] [--out DIR]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def command_log(path: Path, n: int, rate_hz: float = 100.0, seed: int = 0) -> None:
    """A recorded-run-shaped log of commands (10 s blocks: ramp up, hold, ramp down) with a
    little recorded jitter, as a run of the fake rig would leave it."""
    from armctl.log.writer import LogWriter

    rng = np.random.default_rng(seed)
    k = np.arange(n)
    u = ((k / rate_hz) % 10.0)[:, None]
    level = 20.0 + 10.0 * ((k // int(10 * rate_hz)) % 4)[:, None] + np.arange(6) * 2.0
    cmd = np.where(u < 4, level * u / 4, np.where(u < 7, level, level * (10 - u) / 3))
    t0 = 10**12
    mono = (t0 + k * (1e9 / rate_hz) + rng.integers(0, 100_000, n)).astype(np.int64)
    w = LogWriter(path)
    w.register("/pressure/command", "armctl.PressureCommand")
    w.register("/protocol/step", "armctl.ProtocolStep")
    w.metadata(
        "run",
        {
            "rate_hz": rate_hz,
            "n_channels": 6,
            "protocol": "bench",
            "max_pressure_kpa": json.dumps([100.0] * 6),
            "max_samples": n,
        },
    )
    for i in range(n):
        wall = 1_700_000_000_000_000_000 + int(mono[i] - t0)
        if i % int(10 * rate_hz) == 0:
            w.write(
                "/protocol/step",
                {
                    "step_index": i // 1000,
                    "kind": "ramp",
                    "label": f"block {i // 1000}",
                    "sample": i,
                    "n_samples": 1000,
                    "tags": {},
                },
                wall,
            )
        w.write(
            "/pressure/command",
            {
                "sample": i,
                "t_mono_ns": int(mono[i]),
                "step_index": i // 1000,
                "kpa": cmd[i].tolist(),
            },
            wall,
        )
    w.close({"exit_code": "0", "reason": "done"})


def hour_log(path: Path, n: int, rate_hz: float = 100.0) -> None:
    """An analysable run: 10 s sweep points (2 s rise, capture, 6 s hold, 2 s vent) at
    40-80 kPa in the S-motion group, predictions from measured pressures (the built-in arm,
    computed in batches) and 50 Hz tip markers from the true arm."""
    from armctl.log.writer import LogWriter
    from armctl.predict import Predictor
    from armctl.sim.truearm import load_true_arm

    rng = np.random.default_rng(1)
    ta = load_true_arm(None)
    bp = Predictor(ta.arm)
    per = int(10 * rate_hz)
    k = np.arange(n)
    j = k % per
    point = k // per
    level = 40.0 + 10.0 * (point % 5)
    frac = np.clip(j / (2 * rate_hz), 0, 1) * (j < 8 * rate_hz) + np.clip(
        (10 * rate_hz - j) / (2 * rate_hz), 0, 1
    ) * (j >= 8 * rate_hz)
    cmd = np.zeros((n, 6))
    cmd[:, [0, 4, 5]] = (level * frac)[:, None]
    meas = np.clip(cmd + rng.normal(0, 0.2, cmd.shape), 0, None)
    t0 = 10**12
    mono = (t0 + k * (1e9 / rate_hz)).astype(np.int64)
    w = LogWriter(path)
    for tp, sc in (
        ("/pressure/command", "armctl.PressureCommand"),
        ("/pressure/measured", "armctl.PressureMeasured"),
        ("/protocol/step", "armctl.ProtocolStep"),
        ("/protocol/capture", "armctl.Capture"),
        ("/markers/measured", "armctl.Markers"),
    ):
        w.register(tp, sc)
    w.register_layout("/prediction/state", bp.state_layout)  # as a run writes it (CDR)
    w.metadata(
        "run",
        {
            "rate_hz": rate_hz,
            "n_channels": 6,
            "protocol": "bench-hour",
            "max_pressure_kpa": json.dumps([100.0] * 6),
            "max_samples": n,
        },
    )
    B = 20000
    for s0 in range(0, n, B):
        sl = slice(s0, min(n, s0 + B))
        walls = 1_700_000_000_000_000_000 + (mono[sl] - t0)
        items, offsets = bp.encode(k[sl], mono[sl], walls, cmd[sl], meas[sl], k[sl] < 0)
        mk = ta.measure(meas[sl], rng)
        for r, i in enumerate(range(sl.start, sl.stop)):
            wall = 1_700_000_000_000_000_000 + int(mono[i] - t0)
            ji = int(j[i])
            tags = {
                "level_kpa": float(level[i]),
                "repetition": int(point[i] // 5) + 1,
                "sweep": "s-motion",
            }
            for start, kind, phase in (
                (0, "ramp", "rise"),
                (2 * rate_hz, "capture", "capture"),
                (2 * rate_hz + 1, "hold", "hold"),
                (8 * rate_hz, "vent", "vent"),
            ):
                if ji == int(start):
                    w.write(
                        "/protocol/step",
                        {
                            "step_index": int(point[i]),
                            "kind": kind,
                            "label": f"p{point[i]} {phase}",
                            "sample": i,
                            "n_samples": 1,
                            "tags": {**tags, "phase": phase},
                        },
                        wall,
                    )
                    if kind == "capture":
                        w.write(
                            "/protocol/capture",
                            {
                                "sample": i,
                                "t_mono_ns": int(mono[i]),
                                "step_index": int(point[i]),
                                "label": "c",
                                "tags": tags,
                            },
                            wall,
                        )
            w.write(
                "/pressure/command",
                {
                    "sample": i,
                    "t_mono_ns": int(mono[i]),
                    "step_index": int(point[i]),
                    "kpa": cmd[i].tolist(),
                },
                wall,
            )
            w.write(
                "/pressure/measured",
                {
                    "sample": i,
                    "t_mono_ns": int(mono[i]),
                    "kpa": meas[i].tolist(),
                    "lateness_ns": 0,
                    "faults": [],
                    "retries": 0,
                },
                wall,
            )
            for tp, data, t, _ in items[offsets[r] : offsets[r + 1]]:
                if tp == "/prediction/state":
                    w.write_encoded(tp, data, t)
            if i % 2 == 0:
                w.write(
                    "/markers/measured",
                    {
                        "sample": i,
                        "t_mono_ns": int(mono[i]),
                        "source": "bench",
                        "markers": [
                            {"name": nm, "position_mm": mk[r, q].tolist()}
                            for q, nm in enumerate(ta.names)
                        ],
                    },
                    wall,
                )
    w.close({"exit_code": "0", "reason": "done"})


def ms(ns: float | None) -> str:
    return "-" if ns is None else f"{ns / 1e6:.3f} ms"


def bench_replay(tmp: Path, seconds: float, rate: float, predict: bool = True) -> dict:
    from armctl.replay.drive import replay_log

    src = tmp / f"rec_{int(seconds)}s.mcap"
    if not src.exists():
        command_log(src, int(seconds * 100))
    t = time.perf_counter()
    out = tmp / f"replay_{int(seconds)}s_x{rate:g}_{'p' if predict else 'np'}.mcap"
    rep = replay_log(src, rate=rate, out=out, tracker="none", predict=predict)
    wall = time.perf_counter() - t
    late, tm = rep["lateness_ns"], rep["timing"]
    vr = tm.get("vs_recorded_ns", {})
    print(
        f"replay {seconds:g} s log at --rate {rate:g} ({100 * rate:g} Hz loop"
        f"{'' if predict else ', --no-predict'}): exit "
        f"{rep['exit_code']}, {rep['samples']} samples, {rep['missed']} missed, "
        f"{wall:.1f} s wall"
    )
    print(
        f"  lateness vs deadline: p50 {ms(late['p50'])}  p99 {ms(late['p99'])}  "
        f"max {ms(late['max'])}  (target p99 <= 1 ms: "
        f"{'met' if (late['p99'] or 0) <= 1e6 else 'NOT met'})"
    )
    print(
        f"  vs recorded times / rate: p50 {ms(vr.get('p50'))}  p99 {ms(vr.get('p99'))}  "
        f"max {ms(vr.get('max'))}  end drift {ms(tm.get('drift_vs_recorded_ns'))}"
    )
    return {
        "seconds": seconds,
        "predict": predict,
        "rate": rate,
        "samples": rep["samples"],
        "missed": rep["missed"],
        "lateness_ns": late,
        "vs_recorded_ns": vr,
        "drift_vs_recorded_ns": tm.get("drift_vs_recorded_ns"),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--quick", action="store_true",
        help="a few seconds: 1 s and 10 s logs, a 30 s synthetic log (a smoke run)",
    )  # fmt: skip
    ap.add_argument("--out", type=Path, default=None, help="keep the logs here")
    args = ap.parse_args()
    tmpdir = None
    if args.out is None:
        tmpdir = tempfile.TemporaryDirectory()
        tmp = Path(tmpdir.name)
    else:
        tmp = args.out
        tmp.mkdir(parents=True, exist_ok=True)
    results: dict = {"replay": []}
    r1 = 1.0 if args.quick else 20.0
    r10 = 10.0 if args.quick else 600.0
    results["replay"].append(bench_replay(tmp, r1, 1.0))
    results["replay"].append(bench_replay(tmp, r10, 10.0))
    results["replay"].append(bench_replay(tmp, r10, 10.0, predict=False))

    from armctl.analysis.analyze import analyze_log
    from armctl.model import load_arm
    from armctl.replay.predict_only import predict_only

    n = 3_000 if args.quick else 360_000
    hour = tmp / "hour.mcap"
    t = time.perf_counter()
    hour_log(hour, n)
    print(
        f"\nsynthetic {n / 100 / 60:g}-minute 100 Hz log: {n} samples, "
        f"{hour.stat().st_size / 1e6:.1f} MB, written in {time.perf_counter() - t:.1f} s"
    )
    t = time.perf_counter()
    rep = analyze_log(hour)
    dt = time.perf_counter() - t
    print(
        f"analyze: {n / dt:,.0f} samples/s ({dt:.1f} s, {rep['n_trials']} trials, "
        f"{len(rep['groups'])} groups)"
    )
    results["analyze_samples_per_s"] = n / dt
    arm = load_arm(None)
    for vis in (100.0,) if args.quick else (100.0, 10.0):
        t = time.perf_counter()
        pr = predict_only(
            hour, tmp / f"hour_pred_{vis:g}.mcap", arm, source_sha256="bench", visual_rate_hz=vis
        )
        dt = time.perf_counter() - t
        print(
            f"predict-only (backbone and /tf at {vis:g} Hz): {n / dt:,.0f} samples/s "
            f"({dt:.1f} s, {pr['samples']} samples)"
        )
        results[f"predict_only_samples_per_s_visual_{vis:g}hz"] = n / dt
    print("\n" + json.dumps(results, default=float))
    if tmpdir is not None:
        tmpdir.cleanup()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
