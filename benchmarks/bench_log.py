"""Log writing throughput and the log's cost per run sample.

    .venv/bin/python benchmarks/bench_log.py [--messages 200000] [--samples 20000] [--json]
    .venv/bin/python benchmarks/bench_log.py --quick     # a smoke run: 20,000 and 2,000

Measures, in one run:
1. small-message throughput of LogWriter.write (a PressureCommand per message), against the
   50,000 msg/s target, and the same messages through the mcap package's own Writer
   (pre-encoded, so it is the writer alone) for comparison;
2. the runner's per-sample mix (command, measured, tip pose, commanded tip pose, two ArmState,
   tf, and the backbone SceneUpdate every 10th sample): messages/s, microseconds and bytes per
   sample, split into building the messages and logging them;
3. reading the mix back with open_log (messages/s).
Figures are wall-clock on a shared machine: noisy, report them as measured.
"""

from __future__ import annotations

import argparse
import io
import json
import math
import sys
import tempfile
import time
from pathlib import Path

from armctl.log import foxglove as fx
from armctl.log.reader import open_log
from armctl.log.writer import LogWriter, encode_message

TARGET_MSG_S = 50_000
T0 = 1_800_000_000_000_000_000
RATE_HZ = 100.0
BACKBONE_EVERY = 10


def small_message(i: int) -> dict:
    return {
        "sample": i,
        "t_mono_ns": 123_456_789_000 + i * 10_000_000,
        "step_index": i // 500,
        "kpa": [40.0 + (i % 7) * 0.5, 0.0, 0.0, 50.25, 0.0, 12.5],
    }


def bench_small(n: int, out: Path) -> dict:
    msgs = [small_message(i) for i in range(1000)]
    w = LogWriter(out)
    w.register("/pressure/command", "armctl.PressureCommand")
    t = time.perf_counter()
    for i in range(n):
        w.write("/pressure/command", msgs[i % 1000], T0 + i * 10_000_000)
    dt = time.perf_counter() - t
    w.close({"exit_code": "0"})
    size = out.stat().st_size

    # encoding alone
    t = time.perf_counter()
    for i in range(n):
        encode_message(msgs[i % 1000])
    enc = time.perf_counter() - t

    # the mcap package's Writer, messages pre-encoded
    from mcap.writer import Writer

    data = [json.dumps(m, separators=(",", ":")).encode() for m in msgs]
    mw = Writer(io.BytesIO())
    mw.start("armctl", "bench")
    sid = mw.register_schema("armctl.PressureCommand", "jsonschema", b"{}")
    cid = mw.register_channel("/pressure/command", "json", sid)
    t = time.perf_counter()
    for i in range(n):
        mw.add_message(cid, T0 + i * 10_000_000, data[i % 1000], T0 + i * 10_000_000, i + 1)
    mdt = time.perf_counter() - t
    mw.finish()
    return {
        "messages": n,
        "msg_per_s": n / dt,
        "us_per_msg": dt / n * 1e6,
        "encode_us_per_msg": enc / n * 1e6,
        "bytes_per_msg": size / n,
        "target_msg_per_s": TARGET_MSG_S,
        "ratio_to_target": n / dt / TARGET_MSG_S,
        "mcap_writer_add_message_us": mdt / n * 1e6,
        "mcap_writer_msg_per_s_without_encoding": n / mdt,
    }


def _frame(a: float, z: float) -> list[list[float]]:
    c, s = math.cos(a), math.sin(a)
    return [[c, 0.0, s, 10.0 * s], [0.0, 1.0, 0.0, 0.0], [-s, 0.0, c, z], [0.0, 0.0, 0.0, 1.0]]


def build_sample(i: int, t: int) -> list[tuple[str, dict]]:
    """The messages the runner writes for one sample (synthetic values, real builders)."""
    kpa = [40.0 + (i % 40), 0.0, 0.0, 55.0, 0.0, 0.0]
    meas = [k + 0.37 for k in kpa]
    seg = {
        "kappa_per_mm": 0.0021,
        "phi_rad": 0.52,
        "theta_rad": 0.31,
        "length_mm": 150.4,
        "chamber_lengths_mm": [150.1, 151.7, 149.9],
        "end_mm": [12.3, 4.5, 147.8],
    }
    tip = [24.1, 8.2, 291.3]
    frames = [_frame(0.3, 150.0), _frame(0.6, 300.0)]
    out = [
        ("/pressure/command", {"sample": i, "t_mono_ns": t, "step_index": 3, "kpa": kpa}),
        (
            "/pressure/measured",
            {
                "sample": i,
                "t_mono_ns": t,
                "kpa": meas,
                "lateness_ns": 41_000,
                "faults": [],
                "retries": 0,
            },
        ),
        ("/prediction/tip", fx.pose_in_frame(t, "base", tip)),
        ("/prediction/commanded/tip", fx.pose_in_frame(t, "base", tip)),
        (
            "/prediction/state",
            {
                "sample": i,
                "t_mono_ns": t,
                "source": "measured",
                "tip_mm": tip,
                "segments": [seg, seg],
            },
        ),
        (
            "/prediction/state",
            {
                "sample": i,
                "t_mono_ns": t,
                "source": "commanded",
                "tip_mm": tip,
                "segments": [seg, seg],
            },
        ),
        ("/tf", fx.frame_transforms(t, fx.chain_transforms(frames))),
    ]
    if i % BACKBONE_EVERY == 0:
        pts = [(0.0, 0.0, 0.0)] + [(0.1 * k * k, 0.0, 9.4 * k) for k in range(1, 33)]
        out.append(("/prediction/backbone", fx.scene_update_line_strip(t, pts)))
    return out


MIX_TOPICS = {
    "/pressure/command": "armctl.PressureCommand",
    "/pressure/measured": "armctl.PressureMeasured",
    "/prediction/tip": "foxglove.PoseInFrame",
    "/prediction/commanded/tip": "foxglove.PoseInFrame",
    "/prediction/state": "armctl.ArmState",
    "/tf": "foxglove.FrameTransforms",
    "/prediction/backbone": "foxglove.SceneUpdate",
}


def bench_mix(n: int, out: Path) -> dict:
    dt_ns = int(1e9 / RATE_HZ)
    t = time.perf_counter()
    samples = [build_sample(i, T0 + i * dt_ns) for i in range(n)]
    build = time.perf_counter() - t
    n_msgs = sum(len(s) for s in samples)
    w = LogWriter(out)
    for topic, schema in MIX_TOPICS.items():
        w.register(topic, schema)
    t = time.perf_counter()
    for i, msgs in enumerate(samples):
        ts = T0 + i * dt_ns
        for topic, obj in msgs:
            w.write(topic, obj, ts)
    write = time.perf_counter() - t
    w.close({"exit_code": "0"})
    size = out.stat().st_size
    raw = sum(len(encode_message(obj)) for msgs in samples[:1000] for _, obj in msgs)
    raw_per_sample = raw / min(n, 1000)

    t = time.perf_counter()
    log = open_log(out)
    read_n = sum(1 for _ in log.iter_messages())
    read = time.perf_counter() - t
    assert read_n == n_msgs, (read_n, n_msgs)
    return {
        "samples": n,
        "messages": n_msgs,
        "messages_per_sample": n_msgs / n,
        "write_msg_per_s": n_msgs / write,
        "write_ratio_to_target": n_msgs / write / TARGET_MSG_S,
        "write_us_per_sample": write / n * 1e6,
        "build_us_per_sample": build / n * 1e6,
        "bytes_per_sample_on_disk": size / n,
        "json_bytes_per_sample": raw_per_sample,
        "compression_ratio": raw_per_sample / (size / n),
        "mb_per_hour_at_100hz": size / n * RATE_HZ * 3600 / 1e6,
        "max_sample_rate_hz_log_only": n / write,
        "read_msg_per_s": read_n / read,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--messages", type=int, default=200_000)
    ap.add_argument("--samples", type=int, default=20_000)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--quick", action="store_true", help="a few seconds: 20,000 and 2,000")
    a = ap.parse_args(argv)
    if a.quick:
        a.messages, a.samples = 20_000, 2_000
    with tempfile.TemporaryDirectory() as d:
        small = bench_small(a.messages, Path(d) / "small.mcap")
        mix = bench_mix(a.samples, Path(d) / "mix.mcap")
    res = {"small_messages": small, "run_mix": mix, "python": sys.version.split()[0]}
    if a.json:
        print(json.dumps(res))
        return 0
    s, m = small, mix
    print(f"small messages ({s['messages']} x armctl.PressureCommand)")
    print(
        f"  LogWriter.write         {s['msg_per_s']:>10,.0f} msg/s  "
        f"({s['us_per_msg']:.2f} us/msg, of which JSON encoding {s['encode_us_per_msg']:.2f} us)"
    )
    print(f"  target                  {TARGET_MSG_S:>10,} msg/s  ratio {s['ratio_to_target']:.2f}x")
    print(
        f"  mcap Writer.add_message {s['mcap_writer_msg_per_s_without_encoding']:>10,.0f} msg/s"
        f"  ({s['mcap_writer_add_message_us']:.2f} us/msg, pre-encoded: writer alone)"
    )
    print(f"  on disk                 {s['bytes_per_msg']:.1f} bytes/msg (zstd)")
    print(
        f"run mix ({m['samples']} samples, {m['messages_per_sample']:.1f} msg/sample; "
        f"backbone every {BACKBONE_EVERY}th)"
    )
    print(
        f"  write                   {m['write_msg_per_s']:>10,.0f} msg/s  ratio "
        f"{m['write_ratio_to_target']:.2f}x target"
    )
    print(
        f"  cost per sample         {m['write_us_per_sample']:.1f} us logging + "
        f"{m['build_us_per_sample']:.1f} us building messages"
    )
    print(
        f"  size per sample         {m['bytes_per_sample_on_disk']:.0f} bytes on disk "
        f"({m['json_bytes_per_sample']:.0f} bytes JSON, zstd {m['compression_ratio']:.1f}x); "
        f"{m['mb_per_hour_at_100hz']:.0f} MB/hour at 100 Hz"
    )
    print(f"  logging alone sustains  {m['max_sample_rate_hz_log_only']:,.0f} samples/s")
    print(f"  read back (open_log)    {m['read_msg_per_s']:>10,.0f} msg/s")
    print("(wall-clock on a shared machine: noisy)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
