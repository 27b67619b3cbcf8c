"""Where the bytes of a format-2 run log go (issue 20: the log at most half its format-1 size).

Writes bench_speed.py's one-hour 100 Hz identification log (format 2, what a run writes; and,
unless ``--no-format1``, the same run as format 1 at the same visual rate) or reads ``--log``,
then walks the file record by record and prints, per topic: messages, the bytes its chunks
take on disk (after compression), uncompressed, of which Message record headers (31 bytes
each) and message data, and its MessageIndex records (16 bytes a message + 15); then the
file's other parts: chunk records' own headers, chunk indexes, schemas/channels,
attachments/metadata, the summary (statistics, summary offsets, footer).

``header share``: an estimate of what the record headers cost after compression: each
topic's headers zstd-compressed alone (at the writer's level) as a share of its chunks'
compressed bytes. It says how much a topic would gain from fewer messages (fewer headers
and index entries) against smaller ones.

    .venv/bin/python benchmarks/bench_log_size.py [--minutes 60] [--log LOG] [--no-format1]
        [--before 39d8a2b]      # also the same run as that tree's writer wrote format 1
    .venv/bin/python benchmarks/bench_log_size.py --quick      # a 30 s log, seconds
"""

from __future__ import annotations

import argparse
import os
import shutil
import struct
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from armctl.log.records import MAGIC, MESSAGE_HEAD, Opcode, chunk_body, decompressor  # noqa: E402

_REC = struct.Struct("<BQ")
_CHUNK = struct.Struct("<QQQII")  # start, end, uncompressed size, crc, compression length


def breakdown(path: Path) -> dict:
    """Bytes of the log ``path`` by topic and by record kind (see the module doc)."""
    import zstandard

    topic_of: dict[int, str] = {}  # from the Channel records (before their chunks)
    data = path.read_bytes()
    decompress = decompressor()
    params = zstandard.ZstdCompressionParameters.from_level(1, hash_log=10)
    zc = zstandard.ZstdCompressor(compression_params=params)
    topics: dict[str, dict[str, int]] = defaultdict(lambda: defaultdict(int))
    kinds: dict[str, int] = defaultdict(int)
    at, end = len(MAGIC), len(data) - len(MAGIC)
    while at < end:
        op, n = _REC.unpack_from(data, at)
        body = memoryview(data)[at + 9 : at + 9 + n]
        rec = 9 + n
        if op == Opcode.CHUNK:
            _, _, usize, _, clen = _CHUNK.unpack_from(body, 0)
            comp = bytes(body[32 : 32 + clen]).decode()
            (rlen,) = struct.unpack_from("<Q", body, 32 + clen)
            raw = chunk_body(body, decompress)
            (cid,) = struct.unpack_from("<H", raw, 9)  # the first record's channel
            t = topics[topic_of[cid]]
            t["chunks"] += 1
            t["disk"] += rlen
            t["raw"] += usize
            kinds["chunk record heads"] += rec - rlen
            # Message records: opcode, length, then channel ... (one topic per chunk)
            heads, i = [], 0
            while i < len(raw):
                (ln,) = struct.unpack_from("<Q", raw, i + 1)
                heads.append(raw[i : i + MESSAGE_HEAD])
                i += 9 + ln
            t["messages"] += len(heads)
            t["headers"] += MESSAGE_HEAD * len(heads)
            t["headers_z"] += len(zc.compress(b"".join(heads)))
            t["disk_z"] += len(zc.compress(raw)) if comp else rlen
        elif op == Opcode.MESSAGE_INDEX:
            (cid,) = struct.unpack_from("<H", body, 0)
            topics[topic_of[cid]]["index"] += rec
            kinds["message indexes"] += rec
        elif op == Opcode.DATA_END:
            kinds["data end"] += rec
            at += rec
            break
        else:
            if op == Opcode.CHANNEL:
                cid, _, ln = struct.unpack_from("<HHI", body, 0)
                topic_of[cid] = bytes(body[8 : 8 + ln]).decode()
            kinds[Opcode(op).name.lower()] += rec
        at += rec
    while at < end:  # the summary section
        op, n = _REC.unpack_from(data, at)
        kinds[f"summary: {Opcode(op).name.lower()}"] += 9 + n
        at += 9 + n
    kinds["magic"] = 2 * len(MAGIC)
    accounted = sum(t["disk"] for t in topics.values()) + sum(kinds.values())
    assert accounted == len(data), f"{accounted} bytes accounted for, the file has {len(data)}"
    return {"size": len(data), "topics": {k: dict(v) for k, v in topics.items()}, "kinds": kinds}


def before_log(rev: str, out: Path, protocol: Path) -> int:
    """The same run as format 1 written by the tree at git revision ``rev`` (its armctl and
    its bench_speed.run_log, given the protocol file this tree's run_log wrote; C extensions
    not built: they wrote the same bytes as their Python fallbacks), e.g. 39d8a2b, whose
    predictor wrote the 3D topics at 50 Hz and the tips every sample. Returns its sample
    count."""
    dest = out.parent / "before"
    shutil.rmtree(dest, ignore_errors=True)
    dest.mkdir(parents=True)
    arch = subprocess.run(
        ["git", "-C", str(ROOT), "archive", rev, "armctl", "benchmarks"],
        capture_output=True, check=True,
    ).stdout  # fmt: skip
    subprocess.run(["tar", "-x", "-C", str(dest)], input=arch, check=True)
    # that tree's log maker drew continuous readings; a run's are the rig's ADC codes: give it
    # this tree's readings (the same values in both logs)
    old_bench = dest / "benchmarks" / "bench_speed.py"
    noisy = "    meas = np.clip(cmd + rng.normal(0, 0.2, cmd.shape), 0, None)\n"
    text = old_bench.read_text()
    if noisy in text:
        ours = "    from bench_speed_now import readings\n    meas = readings(cmd, rng)\n"
        old_bench.write_text(text.replace(noisy, ours))
        shutil.copy(ROOT / "benchmarks" / "bench_speed.py", old_bench.with_stem("bench_speed_now"))
    code = (
        "import sys; from pathlib import Path; sys.path[:0] = [sys.argv[1] + '/benchmarks'];"
        " import bench_speed as b; b._protocol = lambda tmp, reps: Path(sys.argv[2]);"
        " print(b.run_log(Path(sys.argv[3]), 1.0, fmt=1))"
    )  # every repetition count gives this protocol: the run of this tree's log
    env = {**os.environ, "PYTHONPATH": str(dest)}
    r = subprocess.run(
        [sys.executable, "-c", code, str(dest), str(protocol), str(out)],
        capture_output=True, text=True, env=env, cwd=dest,
    )  # fmt: skip
    if r.returncode != 0:
        raise SystemExit(f"--before {rev}: {r.stderr.strip()[-500:]}")
    return int(r.stdout.split()[-1])


def show(title: str, got: dict) -> None:
    mb = 1e6
    size = got["size"]
    print(f"\n{title}: {size / mb:.2f} MB")
    print(f"{'topic':34s} {'messages':>10s} {'chunks MB':>10s} {'raw MB':>9s} {'headers':>8s}"
          f" {'hdr share':>9s} {'B/msg':>6s} {'index MB':>9s} {'share':>6s}")  # fmt: skip
    rows = sorted(got["topics"].items(), key=lambda kv: -(kv[1].get("disk", 0) + kv[1]["index"]))
    for topic, t in rows:
        n = t.get("messages", 0)
        disk = t.get("disk", 0)
        share = t.get("headers_z", 0) / t["disk_z"] if t.get("disk_z") else 0.0
        print(
            f"{topic:34s} {n:>10,d} {disk / mb:>10.2f} {t.get('raw', 0) / mb:>9.2f}"
            f" {t.get('headers', 0) / mb:>8.2f} {share:>8.0%} {disk / max(n, 1):>6.1f}"
            f" {t['index'] / mb:>9.2f} {(disk + t['index']) / size:>6.1%}"
        )
    tot = {k: sum(t.get(k, 0) for t in got["topics"].values()) for k in ("disk", "raw", "index")}
    print(f"{'all topics':34s} {'':>10s} {tot['disk'] / mb:>10.2f} {tot['raw'] / mb:>9.2f}"
          f" {'':>8s} {'':>9s} {'':>6s} {tot['index'] / mb:>9.2f}"
          f" {(tot['disk'] + tot['index']) / size:>6.1%}")  # fmt: skip
    for kind, b in sorted(got["kinds"].items(), key=lambda kv: -kv[1]):
        if kind != "message indexes":
            print(f"  {kind:32s} {b / mb:>10.3f} MB")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=60.0, help="log length [60]")
    ap.add_argument("--log", type=Path, default=None, help="break down this log instead")
    ap.add_argument("--no-format1", action="store_true", help="skip writing the format-1 log")
    ap.add_argument("--out", type=Path, default=None, help="keep the logs here")
    ap.add_argument(
        "--before", default=None, help="also the same run as format 1 by this git revision"
    )
    ap.add_argument("--quick", action="store_true", help="a 30 s log (a smoke run)")
    args = ap.parse_args()
    if args.log is not None:
        show(str(args.log), breakdown(args.log))
        return 0
    if args.quick:
        args.minutes = 0.5
    tmpdir = tempfile.TemporaryDirectory() if args.out is None else None
    tmp = Path(tmpdir.name) if tmpdir is not None else args.out
    tmp.mkdir(parents=True, exist_ok=True)
    from bench_speed import run_log

    t = time.perf_counter()
    log2 = tmp / "hour.mcap"
    for f in ("hour.mcap", "hour-format1.mcap", "hour-before.mcap"):  # an earlier run's (--out)
        (tmp / f).unlink(missing_ok=True)
    n = run_log(log2, args.minutes, short=args.quick)
    print(f"format 2: {n} samples written in {time.perf_counter() - t:.0f} s")
    protocol = tmp / "before-protocol.yaml"  # the protocol run_log wrote (for --before)
    shutil.copyfile(tmp / "identification-long.yaml", protocol)
    got = breakdown(log2)
    show(f"format 2 ({n} samples)", got)
    if not args.no_format1:
        log1 = tmp / "hour-format1.mcap"
        run_log(log1, args.minutes, fmt=1, short=args.quick)
        s1 = log1.stat().st_size
        show(f"format 1, the same run ({n} samples)", breakdown(log1))
        print(f"\nformat 2 / format 1: {got['size'] / 1e6:.1f} MB / {s1 / 1e6:.1f} MB"
              f" = {got['size'] / s1:.3f}x")  # fmt: skip
    if args.before:
        log0 = tmp / "hour-before.mcap"
        n0 = before_log(args.before, log0, protocol)
        s0 = log0.stat().st_size
        show(f"format 1 by {args.before}'s writer ({n0} samples)", breakdown(log0))
        print(f"\nformat 2 / {args.before}'s format 1: {got['size'] / 1e6:.1f} MB /"
              f" {s0 / 1e6:.1f} MB = {got['size'] / s0:.3f}x"
              f" ({n0} samples there, {n} here)")  # fmt: skip
    if tmpdir is not None:
        tmpdir.cleanup()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
