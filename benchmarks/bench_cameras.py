"""Camera benchmarks (issue 6): control-loop timing with cameras streaming, frame write speed.

    .venv/bin/python benchmarks/bench_cameras.py [--duration 10] [--no-basler] [--json] [--quick]

1. Runner lateness at 100 Hz on the fake rig, measured by the runner itself (RunResult p50,
   p99, max, missed samples) for: no cameras; two fake cameras free-running at 30 fps
   (1600 x 1200 Mono8, TIFF files, previews on); two emulated Basler cameras (PYLON_CAMEMU=2)
   at 30 fps. Ratios are against the run without cameras, measured in this same invocation.
2. Frame write throughput for 1600 x 1200 Mono8: encode + SHA-256 + write + rename, one
   thread and through FrameWriter with 2 threads; frames/s, MB/s of image data (raw pixels)
   and of files.

Figures depend on the machine and on what else runs on it: report them as measured.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import tempfile
import threading
import time
from pathlib import Path

os.environ.setdefault("PYLON_CAMEMU", "2")  # before pypylon can be imported

PROTOCOL = """\
name: bench-cameras
rate_hz: 100
limits: {{max_pressure_kpa: 100, max_slew_kpa_s: 400}}
steps:
  - kind: ramp
    target_kpa: {{s1c1: 20}}
    duration_s: 0.5
  - kind: hold
    duration_s: {hold}
  - kind: vent
"""


def run_lateness(tmp: Path, duration_s: float, cameras: str, opts: dict[str, str]) -> dict:
    from armctl.runner.execute import execute_protocol

    proto = tmp / "bench.yaml"
    proto.write_text(PROTOCOL.format(hold=duration_s))
    out = tmp / f"run-{cameras}-{time.monotonic_ns()}.mcap"
    r = execute_protocol(
        proto,
        cameras=cameras,
        camera_opts=opts if cameras != "none" else {},
        out=out,
        install_signals=False,
        tracker="none",
    )
    if r.exit_code != 0:
        raise SystemExit(f"the {cameras} run failed: exit {r.exit_code}, {r.reason}")
    row = {
        "cameras": cameras,
        "exit_code": r.exit_code,
        "samples": r.samples,
        "missed": r.missed,
        "lateness_p50_ms": r.lateness_p50_ns / 1e6,
        "lateness_p99_ms": r.lateness_p99_ns / 1e6,
        "lateness_max_ms": (r.lateness_max_ns or 0) / 1e6,
    }
    if cameras != "none":
        from armctl.log.reader import open_log

        log = open_log(out)
        st = log.metadata().get("camera_status", {})
        row["frames"] = sum(int(v) for k, v in st.items() if k.endswith("_frames"))
        row["files_dropped"] = int(st.get("camera_files_dropped", 0))
        row["previews_dropped"] = int(st.get("camera_previews_dropped", 0))
    return row


def write_throughput(tmp: Path, fmt: str, n: int, threads: int, png_level: int = 1) -> dict:
    from armctl.cameras.fake import synth_image
    from armctl.cameras.writer import FrameJob, FrameWriter, encode_frame

    frames = [synth_image(0, i, 1600, 1200, "Mono8") for i in range(8)]
    folder = tmp / f"w-{fmt}-{threads}-{time.monotonic_ns()}"
    folder.mkdir()
    nbytes = 0
    if threads == 0:  # plain loop, one thread
        t0 = time.perf_counter()
        for i in range(n):
            parts = encode_frame(frames[i % 8], "Mono8", fmt, png_level)
            h = hashlib.sha256()
            p = folder / f"f{i:05d}.{fmt}"
            tmpp = p.with_name(p.name + ".part")
            with open(tmpp, "wb") as f:
                for part in parts:
                    h.update(part)
                    f.write(part)
                    nbytes += memoryview(part).nbytes
            h.hexdigest()
            os.replace(tmpp, p)
        dt = time.perf_counter() - t0
    else:
        done = threading.Semaphore(0)
        sizes: list[int] = []

        def on_frame(job: FrameJob) -> None:
            sizes.append(job.meta["file_bytes"])
            done.release()

        w = FrameWriter(
            image_format=fmt,
            png_level=png_level,
            queue_size=n + 1,
            threads=threads,
            on_frame=on_frame,
            on_preview=None,
            on_error=lambda m: print(m, file=sys.stderr),
        )
        w.start()
        t0 = time.perf_counter()
        for i in range(n):
            p = folder / f"f{i:05d}.{fmt}"
            w.submit(FrameJob("c", frames[i % 8], "Mono8", p, p.name, {}, 0))
        for _ in range(n):
            done.acquire()
        dt = time.perf_counter() - t0
        w.close()
        nbytes = sum(sizes)
    raw = 1600 * 1200 * n
    for f in folder.iterdir():
        f.unlink()
    folder.rmdir()
    return {
        "format": fmt if fmt == "tiff" else f"png(level {png_level})",
        "threads": max(threads, 1),
        "frames": n,
        "frames_per_s": n / dt,
        "raw_MB_per_s": raw / dt / 1e6,
        "file_MB_per_s": nbytes / dt / 1e6,
        "mean_file_MB": nbytes / n / 1e6,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=10.0, help="hold length of each run, s")
    ap.add_argument("--frames", type=int, default=60, help="frames per throughput case")
    ap.add_argument("--no-basler", action="store_true", help="skip the pylon emulation run")
    ap.add_argument("--dir", type=Path, default=None, help="scratch folder (default: a temp dir)")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--quick", action="store_true", help="a few seconds: 0.3 s holds, 4 frames")
    a = ap.parse_args()
    if a.quick:
        a.duration, a.frames = 0.3, 4
    stream = {"trigger": "free_run", "fps": "30", "image_format": "tiff"}
    with tempfile.TemporaryDirectory(dir=a.dir) as d:
        tmp = Path(d)
        runs = [run_lateness(tmp, a.duration, "none", {})]
        runs.append(run_lateness(tmp, a.duration, "fake", stream))
        if not a.no_basler:
            try:
                runs.append(run_lateness(tmp, a.duration, "basler", stream))
            except Exception as e:  # noqa: BLE001 - reported, the other figures still count
                print(f"basler run failed: {e}", file=sys.stderr)
        base = runs[0]["lateness_p99_ms"]
        for r in runs:
            r["p99_ratio_vs_none"] = r["lateness_p99_ms"] / base if base else None
        writes = [
            write_throughput(tmp, "tiff", a.frames, 0),
            write_throughput(tmp, "tiff", a.frames, 2),
            write_throughput(tmp, "png", a.frames, 0, 1),
            write_throughput(tmp, "png", a.frames, 2, 1),
            write_throughput(tmp, "png", max(a.frames // 3, 5), 2, 6),
        ]
    if a.json:
        print(json.dumps({"lateness": runs, "write": writes}))
        return 0
    print(
        f"Runner lateness at 100 Hz, {a.duration:g} s hold, fake rig (cameras 1600x1200 @ 30 fps)"
    )
    print(
        f"{'cameras':8} {'samples':>7} {'missed':>6} {'p50 ms':>7} {'p99 ms':>7} {'max ms':>7}"
        f" {'p99/none':>8} {'frames':>6} {'dropped':>7}"
    )
    for r in runs:
        print(
            f"{r['cameras']:8} {r['samples']:7d} {r['missed']:6d} {r['lateness_p50_ms']:7.3f}"
            f" {r['lateness_p99_ms']:7.3f} {r['lateness_max_ms']:7.2f}"
            f" {r['p99_ratio_vs_none']:8.2f} {r.get('frames', 0):6d}"
            f" {r.get('files_dropped', 0):7d}"
        )
    print("\nFrame write throughput, 1600x1200 Mono8 (encode + SHA-256 + write)")
    print(
        f"{'format':14} {'threads':>7} {'frames/s':>9} {'raw MB/s':>9} {'file MB/s':>9}"
        f" {'file MB':>8}"
    )
    for w in writes:
        print(
            f"{w['format']:14} {w['threads']:7d} {w['frames_per_s']:9.1f}"
            f" {w['raw_MB_per_s']:9.1f} {w['file_MB_per_s']:9.1f} {w['mean_file_MB']:8.3f}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
