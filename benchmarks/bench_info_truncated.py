"""``armctl info`` on a truncated one-hour log, BEFORE and AFTER in one run (issues 9 and 11).

    .venv/bin/python benchmarks/bench_info_truncated.py [--before 2be9daa] [--minutes 60] [--quick]

Writes a log shaped like a one-hour 100 Hz run (every message of a real fake-rig run of
protocols/demo.yaml, repeated with shifted times: the runner's message mix and sizes), cuts it
in the middle of a chunk near its end (what a crash or a full disk leaves: no footer, no
summary), then times the whole command ``python -m armctl info LOG --json`` with the package
at git revision ``--before`` and with this tree. Target: at most 2 s. Wall-clock on a shared
machine: best of ``--repeat`` runs.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench_speed import _tree  # the package at a git revision, in tmp/before

ROOT = Path(__file__).resolve().parents[1]
PY = sys.executable


def hour_log(path: Path, tmp: Path, minutes: float) -> int:
    """A long log from one real run's messages; returns its message count."""
    from armctl.log.reader import open_log
    from armctl.log.writer import LogWriter

    seed = tmp / "seed.mcap"
    r = subprocess.run(
        [PY, "-m", "armctl", "run", str(ROOT / "protocols" / "demo.yaml"), "--time-scale", "0.2",
         "--out", str(seed), "-q", "--json"],
        capture_output=True, text=True, cwd=ROOT,
    )
    assert r.returncode == 0, r.stderr
    src = open_log(seed)
    msgs = [(m.topic, m.data, m.log_time_ns) for m in src.iter_raw()]
    t0, t1 = msgs[0][2], msgs[-1][2]
    span = t1 - t0 + 10_000_000
    w = LogWriter(path)
    for tp in src.topics():
        w.copy_channel(src, tp)
    for a in src.attachments():
        w.attach(a.name, a.data or b"", a.media_type)
    w.metadata("run", src.metadata()["run"])
    reps = max(1, round(minutes * 60e9 / span))
    n = 0
    for k in range(reps):
        shift = k * span
        w.write_encoded_many([(tp, d, t + shift, None) for tp, d, t in msgs])
        n += len(msgs)
    w.close({"exit_code": "0", "reason": "done"})
    return n


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--before", default="2be9daa", help="git revision to compare with")
    ap.add_argument("--minutes", type=float, default=60.0)
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--json", type=Path, default=None, help="also write the figures here")
    ap.add_argument(
        "--quick", action="store_true",
        help="a few seconds: a 12 s log, one run, this tree against itself (no build)",
    )  # fmt: skip
    args = ap.parse_args()
    if args.quick:
        args.minutes, args.repeat = 0.2, 1
    sys.path.insert(0, str(ROOT))
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        full = tmp / "hour.mcap"
        t = time.perf_counter()
        n = hour_log(full, tmp, args.minutes)
        size = full.stat().st_size
        cut = tmp / "hour-truncated.mcap"
        with open(full, "rb") as f, open(cut, "wb") as g:
            g.write(f.read(int(size * 0.97)))  # inside a chunk near the end
        print(f"log: {n} messages, {size / 1e6:.0f} MB, cut to 97 % "
              f"(written in {time.perf_counter() - t:.0f} s)")
        if args.quick:  # extracting and building --before takes longer than the quick run
            print("quick: 'before' is this tree too (no git extraction, no build)")
            trees = {"before": ROOT, "after": ROOT}
        else:
            trees = {"before": _tree(args.before, tmp), "after": ROOT}
        res: dict[str, dict] = {}
        for tag, tree in trees.items():
            env = {**os.environ, "PYTHONPATH": str(tree)}
            best = None
            for _ in range(args.repeat):
                t = time.perf_counter()
                r = subprocess.run([PY, "-m", "armctl", "info", str(cut), "--json"],
                                   capture_output=True, text=True, env=env, cwd=tree)
                dt = time.perf_counter() - t
                assert r.returncode == 0, r.stderr
                best = dt if best is None else min(best, dt)
            out = json.loads(r.stdout)
            res[tag] = {"seconds": round(best, 3), "messages": out["message_count"],
                        "truncated": out["truncated"]}
            print(f"{tag:6s} info: {best:6.2f} s, {out['message_count']} messages recovered, "
                  f"truncated={out['truncated']}")
        ratio = res["before"]["seconds"] / res["after"]["seconds"]
        print(f"speed-up {ratio:.1f}x; target <= 2 s: "
              f"{'met' if res['after']['seconds'] <= 2.0 else 'NOT met'}")
        if res["before"]["messages"] != res["after"]["messages"]:
            print("note: message counts differ (the message index counts what the index lists)")
        if args.json:
            args.json.write_text(json.dumps({"size_mb": size / 1e6, "messages": n, **res}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
