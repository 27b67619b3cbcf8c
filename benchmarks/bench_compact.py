"""What re-chunking a run's log costs when the writer closes it (armctl/log/compact.py).

Writes ``--minutes`` of a 100 Hz run's topics the way ``armctl run`` does (the per-sample
topics at their rates and sizes, taken from a demo run's log; a flush every second, which
leaves chunks of a few KiB), then times :func:`armctl.log.compact.compact` on it, in this
process, and prints the seconds, MB/s, the chunk counts before and after and the median
chunk size doctor judges (``SMALL_CHUNKS`` below 64 KiB).

    .venv/bin/python benchmarks/bench_compact.py [--minutes 10]
    .venv/bin/python benchmarks/bench_compact.py --quick
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

# (topic, messages per second, bytes per message) of a 100 Hz demo run's log
TOPICS = [
    ("/pressure/command", 100, 76),
    ("/pressure/measured", 100, 85),
    ("/prediction/state", 200, 210),
    ("/prediction/tip", 100, 84),
    ("/prediction/commanded/tip", 100, 84),
    ("/prediction/backbone", 50, 1950),
    ("/tf", 50, 470),
    ("/markers/measured", 50, 260),
    ("/run/event", 1, 60),
    ("/log", 1, 60),
]


def write_run(path: Path, seconds: int) -> None:
    """The log as a run leaves it before it is re-chunked."""
    from armctl.log import compact
    from armctl.log.writer import LogWriter

    real, compact.compact = compact.compact, lambda *_a, **_k: False
    try:
        w = LogWriter(path)
        for topic, _, _ in TOPICS:
            w.register(topic, "armctl.RunEvent")
        # digits: about as compressible as the JSON numbers and CDR doubles of a real log
        pool = np.random.default_rng(0).integers(48, 58, 1 << 20, dtype=np.uint8).tobytes()
        t0 = 1_700_000_000_000_000_000
        for s in range(seconds):
            items = []
            for topic, rate, size in TOPICS:
                for k in range(rate):
                    at = (s * 7919 + k * 104729) % (len(pool) - size)
                    t = t0 + s * 10**9 + k * (10**9 // rate)
                    items.append((topic, pool[at : at + size], t, None))
            w.write_encoded_many(items)
            w.flush()
        w.close({"exit_code": "0", "reason": "done"})
    finally:
        compact.compact = real


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--quick", action="store_true", help="one minute of log")
    args = ap.parse_args()
    minutes = 1.0 if args.quick else args.minutes
    from armctl.log.compact import compact
    from armctl.log.reader import open_log

    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "run.mcap"
        write_run(p, int(minutes * 60))
        before = [c.uncompressed_size for c in open_log(p)._summary.chunk_indexes]
        size = p.stat().st_size
        t = time.perf_counter()
        done = compact(p, 1 << 20)
        dt = time.perf_counter() - t
        after = [c.uncompressed_size for c in open_log(p)._summary.chunk_indexes]
    mb = sum(before) / 1e6
    print(f"log: {minutes:g} min at 100 Hz, {size / 1e6:.1f} MB on disk, {mb:.1f} MB of records")
    print(f"re-chunked: {done}, {dt:.2f} s ({mb / dt:.0f} MB/s of records)")
    print(
        f"chunks: {len(before)} -> {len(after)}; median {statistics.median(before) / 1024:.1f}"
        f" -> {statistics.median(after) / 1024:.1f} KiB (doctor: SMALL_CHUNKS below 64 KiB)"
    )
    print(f"an hour's log at this rate: about {dt * 60 / minutes:.1f} s at close")


if __name__ == "__main__":
    main()
