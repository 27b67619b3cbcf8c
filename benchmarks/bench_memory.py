"""Memory of a long run: RSS over a run at 1 kHz on the fake rig with fake cameras.

    .venv/bin/python benchmarks/bench_memory.py                # 3 minutes
    .venv/bin/python benchmarks/bench_memory.py --minutes 60   # the full hour
    .venv/bin/python benchmarks/bench_memory.py --quick        # a smoke run: ~5 s
    .venv/bin/python benchmarks/bench_memory.py --trace        # + what grows (tracemalloc)
    .venv/bin/python benchmarks/bench_memory.py --json         # one JSON object

One real run (``execute_protocol``: the fake backend, ``--cameras fake``, the fake marker
tracker, predictions on, an MCAP log) of an s-motion-like sweep (rise 2 s, capture, hold 2 s,
vent 2 s, rest 2 s per point at 40-80 kPa) repeated to last ``--minutes``. A thread samples
the process's RSS (``/proc/self/status``) every ``--every`` seconds. Printed: RSS at the start,
after the warm-up (the first minute; 1 s with ``--quick``) and at the end, the slope after
the warm-up (least squares), and that slope extrapolated to an hour. Target (issue 24): after
the first minute a run holds its memory flat, within 20 MB over an hour at 1 kHz.
``--trace`` also diffs tracemalloc snapshots taken at the warm-up and at the end (top lines;
it slows the loop, so samples are missed: use it to find a leak, not for the figures).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import tempfile
import threading
import time
from pathlib import Path

TARGET_MB_PER_HOUR = 20.0
POINT_S = 8.0  # rise + hold + vent + rest of one sweep point
LEVELS = [40, 50, 60, 70, 80]


def protocol_text(points: int) -> str:
    levels = LEVELS if points >= len(LEVELS) else LEVELS[:points]
    reps = max(1, math.ceil(points / len(levels)))
    return f"""name: bench-memory
rate_hz: 100
limits: {{max_pressure_kpa: 100, max_slew_kpa_s: 50}}
steps:
  - kind: vent
  - kind: sweep
    name: s-motion
    chambers:
      - [s1c1, s2c2, s2c3]
    levels_kpa: {levels}
    repetitions: {reps}
    order: [level, repetition, group]
    rise_s: 2.0
    hold_s: 2.0
    vent_s: 2.0
    rest_s: 2.0
"""


def rss_mb() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    raise RuntimeError("no VmRSS in /proc/self/status")


class RssSampler(threading.Thread):
    def __init__(self, every_s: float, warmup_s: float, trace: bool) -> None:
        super().__init__(name="bench-rss", daemon=True)
        self.every_s = every_s
        self.warmup_s = warmup_s
        self.trace = trace
        self.samples: list[tuple[float, float]] = []  # (seconds since start, MB)
        self.snap_warm = None
        self._done = threading.Event()
        self.started = threading.Event()  # set at the run's first progress report
        self.t0 = time.monotonic()

    def progress(self, _info: object) -> None:
        if not self.started.is_set():
            self.t0 = time.monotonic()
            self.started.set()

    def run(self) -> None:
        while not self.started.wait(0.05):
            if self._done.is_set():
                return
        while True:
            t = time.monotonic() - self.t0
            self.samples.append((t, rss_mb()))
            if self.trace and self.snap_warm is None and t >= self.warmup_s:
                import tracemalloc

                self.snap_warm = tracemalloc.take_snapshot()
            if self._done.wait(self.every_s):
                break

    def stop(self) -> None:
        self._done.set()
        self.join(5)
        self.samples.append((time.monotonic() - self.t0, rss_mb()))


def slope_mb_per_s(points: list[tuple[float, float]]) -> float | None:
    if len(points) < 2:
        return None
    n = len(points)
    mt = sum(t for t, _ in points) / n
    mr = sum(r for _, r in points) / n
    var = sum((t - mt) ** 2 for t, _ in points)
    if var <= 0:
        return None
    return sum((t - mt) * (r - mr) for t, r in points) / var


def at(points: list[tuple[float, float]], t: float) -> float:
    """RSS of the first sample at or after ``t`` (the last one if none)."""
    return next((r for s, r in points if s >= t), points[-1][1])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=3.0, help="run length (3; 60 = an hour)")
    ap.add_argument("--rate", type=float, default=1000.0, help="sample rate in Hz (1000)")
    ap.add_argument("--every", type=float, default=None, help="RSS sample period, s (5)")
    ap.add_argument("--cameras", default="fake", help="cameras: fake or none (fake)")
    ap.add_argument("--quick", action="store_true", help="a smoke run of ~5 s")
    ap.add_argument("--trace", action="store_true", help="tracemalloc: the top growing lines")
    ap.add_argument("--json", action="store_true", help="one JSON object on stdout")
    args = ap.parse_args()

    if args.quick:
        points, time_scale, warmup_s, every = 1, 0.6, 1.0, args.every or 0.25
    else:
        points = max(1, math.ceil(args.minutes * 60.0 / POINT_S))
        time_scale, warmup_s, every = 1.0, 60.0, args.every or 5.0

    import armctl.cameras  # noqa: F401 - imported before the run: not counted as growth
    from armctl.runner.execute import execute_protocol

    out: dict = {}
    with tempfile.TemporaryDirectory(prefix="bench-memory-") as d:
        proto = Path(d) / "bench-memory.yaml"
        proto.write_text(protocol_text(points))
        if args.trace:
            import tracemalloc

            tracemalloc.start(1)
        sampler = RssSampler(every, warmup_s, args.trace)
        sampler.start()  # times from the run's first sample (setup and imports excluded)
        res = execute_protocol(
            proto,
            out=Path(d) / "run.mcap",
            rate_hz=args.rate,
            time_scale=time_scale,
            cameras=None if args.cameras == "none" else args.cameras,
            install_signals=False,
            progress=sampler.progress,
        )
        sampler.stop()
        log_bytes = (Path(d) / "run.mcap").stat().st_size
        frames = sum(1 for _ in Path(d).rglob("*") if _.is_file()) - 2
        top: list[str] = []
        if args.trace and sampler.snap_warm is not None:
            import tracemalloc

            end = tracemalloc.take_snapshot()
            top = [str(s) for s in end.compare_to(sampler.snap_warm, "lineno")[:15]]
    pts = sampler.samples
    t_end = pts[-1][0]
    after = [(t, r) for t, r in pts if t >= warmup_s]
    slope = slope_mb_per_s(after)
    out = {
        "minutes": round(t_end / 60.0, 3),
        "rate_hz": args.rate,
        "cameras": args.cameras,
        "quick": args.quick,
        "exit_code": res.exit_code,
        "samples": res.samples,
        "missed": res.missed,
        "log_mb": round(log_bytes / 1e6, 2),
        "camera_files": frames,
        "rss_samples": len(pts),
        "warmup_s": warmup_s,
        "rss_start_mb": round(pts[0][1], 2),
        "rss_after_warmup_mb": round(at(pts, warmup_s), 2),
        "rss_end_mb": round(pts[-1][1], 2),
        "rss_max_mb": round(max(r for _, r in pts), 2),
        "growth_after_warmup_mb": round(pts[-1][1] - at(pts, warmup_s), 2),
        "slope_kb_per_s": None if slope is None else round(slope * 1024.0, 3),
        "extrapolated_mb_per_hour": None if slope is None else round(slope * 3600.0, 2),
        "target_mb_per_hour": TARGET_MB_PER_HOUR,
        "meets_target": None if slope is None else slope * 3600.0 <= TARGET_MB_PER_HOUR,
        "loadavg_1min": round(os.getloadavg()[0], 2),
        "trace_top": top,
    }
    if args.json:
        print(json.dumps(out))
        return 0
    print(
        f"run: {out['minutes']:.2f} min at {args.rate:g} Hz, cameras {args.cameras}, "
        f"exit {res.exit_code}, {res.samples} samples ({res.missed} missed), "
        f"log {out['log_mb']} MB, {frames} camera files, load {out['loadavg_1min']}"
    )
    print(
        f"RSS: start {out['rss_start_mb']:.1f} MB, after {warmup_s:g} s "
        f"{out['rss_after_warmup_mb']:.1f} MB, end {out['rss_end_mb']:.1f} MB "
        f"(+{out['growth_after_warmup_mb']:.2f} MB after the warm-up)"
    )
    if slope is None:
        print("slope: too few samples after the warm-up")
    else:
        print(
            f"slope after the warm-up: {out['slope_kb_per_s']:.2f} KB/s = "
            f"{out['extrapolated_mb_per_hour']:.1f} MB an hour (target <= "
            f"{TARGET_MB_PER_HOUR:g} MB an hour: {'met' if out['meets_target'] else 'MISSED'})"
        )
    if args.quick:
        print("(--quick: a smoke run; its slope is the warm-up's, not a steady state's)")
    for line in top:
        print("  " + line)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
