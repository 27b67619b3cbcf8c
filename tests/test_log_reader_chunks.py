"""The chunk policy readers see (armctl.log.compact, armctl.log.mcap_file): a closed log has no
chunks doctor would call small (pymcap-cli's SMALL_CHUNKS rule: a median uncompressed size
below 64 KiB over at least 10 chunks), one topic per chunk (but the quiet topics of a short
log, which share one), compression only where it makes a chunk smaller, statistics naming
only channels with messages; the messages, metadata and attachments are exactly those
written, and a log that cannot be re-chunked stays as it is."""

from __future__ import annotations

import statistics
from pathlib import Path

import numpy as np
from mcap.reader import make_reader

from armctl.log import compact, topics
from armctl.log.reader import open_log
from armctl.log.writer import LogWriter

T0 = 1_700_000_000_000_000_000


def _run_like(
    path: Path, *, chunk_size: int = 1 << 20, seconds: int = 30, quiet: int = 0
) -> list[tuple]:
    """A 100 Hz run's shape: per-sample binary and JSON topics, rare events, a flush every
    "second" (as the writer's timer does); returns what was written."""
    w = LogWriter(path, chunk_size=chunk_size)
    lay = topics.pressure_command(6)
    w.register_layout("/pressure/command", lay)
    w.register("/prediction/tip", "foxglove.PoseInFrame")
    w.register("/run/event", "armctl.RunEvent")
    w.register("/protocol/capture", "armctl.Capture")  # never written: no messages
    for q in range(quiet):  # low-rate topics (a camera's clock, triggers, ...)
        w.register(f"/quiet/{q}", "armctl.RunEvent")
    w.attach("rig/r.yaml", b"r: 1\n", "application/yaml")
    w.metadata("run", {"rate_hz": "100"})
    rng = np.random.default_rng(0)
    written = []
    for s in range(seconds):
        for k in range(100):
            i = s * 100 + k
            t = T0 + i * 10_000_000
            data = lay.pack(sample=i, t_mono_ns=t, step_index=s, kpa=rng.uniform(0, 80, 6))
            w.write_encoded("/pressure/command", data, t)
            tip = b'{"frame_id":"base","pose":{"x":%.7f},"i":%d}' % (rng.uniform(), i)
            w.write_encoded("/prediction/tip", tip, t)
            written += [("/pressure/command", t, data), ("/prediction/tip", t, tip)]
        ev = b'{"t_mono_ns":%d,"event":"step"}' % s
        w.write_encoded("/run/event", ev, t)
        written.append(("/run/event", t, ev))
        for q in range(quiet):
            w.write_encoded(f"/quiet/{q}", ev, t)
            written.append((f"/quiet/{q}", t, ev))
        w.flush()
    w.close({"exit_code": "0", "reason": "done"})
    return written


def test_a_closed_run_log_has_no_small_chunks_and_the_same_messages(tmp_path: Path) -> None:
    p = tmp_path / "run.mcap"
    written = _run_like(p)
    log = open_log(p)
    chunks = log._summary.chunk_indexes
    sizes = [c.uncompressed_size for c in chunks]
    assert not compact.too_small(sizes), sizes
    assert len(chunks) < 10 or statistics.median(sizes) >= compact.SMALL_CHUNK_BYTES
    assert all(len(c.message_index_offsets) == 1 for c in chunks)  # one topic per chunk
    assert all(c.uncompressed_size <= 2 << 20 for c in chunks)
    for c in chunks:  # compressed only where that made the chunk smaller
        assert c.compression in ("zstd", "")
        assert c.compressed_size < c.uncompressed_size if c.compression else True
    got = [(m.topic, m.log_time_ns, m.data) for m in log.iter_raw()]
    assert sorted(got) == sorted(written) and len(got) == len(written)
    assert [t for _, t, _ in got] == sorted(t for _, t, _ in written)  # log-time order
    seqs = [m.sequence for m in log.iter_raw("/pressure/command")]
    assert seqs == list(range(1, 3001))  # the records' bytes as written: sequence numbers too
    stats = log._summary.statistics
    ids = {t: i.channel_id for t, i in log.topics().items()}
    assert ids["/protocol/capture"] not in stats.channel_message_counts
    assert all(n > 0 for n in stats.channel_message_counts.values())
    assert log.metadata()["run"] == {"rate_hz": "100"}
    assert list(log.metadata())[-1] == "run_status"
    assert [a.name for a in log.attachments()] == ["rig/r.yaml"]
    with open(p, "rb") as f:  # mcap's own reader, CRCs checked
        n = sum(1 for _ in make_reader(f, validate_crcs=True).iter_messages())
    assert n == len(written)
    assert [q.name for q in tmp_path.iterdir()] == ["run.mcap"]  # nothing left beside it


def test_the_rule_is_doctors_and_small_chunk_sizes_are_kept(tmp_path: Path) -> None:
    assert compact.too_small([1000] * 10) and not compact.too_small([1000] * 9)
    assert not compact.too_small([1000] * 5 + [70_000] * 6)
    p = tmp_path / "small.mcap"
    _run_like(p, chunk_size=16_384, seconds=4)  # a chunk size asked for: kept
    sizes = [c.uncompressed_size for c in open_log(p)._summary.chunk_indexes]
    assert len(sizes) >= 10 and max(sizes) <= 16_384 + 200


def test_a_log_that_cannot_be_rechunked_stays_as_it_is(tmp_path: Path) -> None:
    p = tmp_path / "run.mcap"
    _run_like(p, chunk_size=16_384, seconds=4)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(p.read_bytes()[:-100])  # no footer: not finished
    before = cut.read_bytes()
    assert compact.compact(cut, 1 << 20) is False and cut.read_bytes() == before
    assert compact.compact(p, 1 << 20) is True  # the same log, finished: re-chunked
    assert not compact.too_small([c.uncompressed_size for c in open_log(p)._summary.chunk_indexes])
    assert sorted(q.name for q in tmp_path.iterdir()) == ["cut.mcap", "run.mcap"]


def test_a_short_log_with_many_quiet_topics_has_no_small_chunks(tmp_path: Path) -> None:
    p = tmp_path / "quiet.mcap"
    written = _run_like(p, seconds=60, quiet=8)  # 9 topics with a small chunk each, 2 big
    log = open_log(p)
    sizes = [c.uncompressed_size for c in log._summary.chunk_indexes]
    assert len(sizes) >= 10 and not compact.too_small(sizes), sorted(sizes)
    assert sum(s < compact.SMALL_CHUNK_BYTES for s in sizes) == 9  # the quiet ones: whole
    assert sorted((m.topic, m.log_time_ns, m.data) for m in log.iter_raw()) == sorted(written)
    targets = compact.chunk_targets({1: 10 * compact.FLOOR, 2: 100, 3: 100, 4: 100}, 1 << 20)
    assert targets[1] >= compact.FLOOR and 10 * compact.FLOOR / targets[1] == 4  # 4 > 3 small


def test_a_short_log_s_quiet_topics_share_one_chunk(tmp_path: Path) -> None:
    """12 s: the two big topics cannot be cut into more chunks than the nine quiet ones
    (each under FLOOR), so those share one chunk (a MessageIndex each): fewer than 10
    chunks, the same messages, read by mcap (CRCs checked), @mcap/core and Log.table."""
    from _log_helpers import run_js

    p = tmp_path / "short.mcap"
    written = _run_like(p, seconds=12, quiet=8)
    log = open_log(p)
    chunks = log.chunk_index()
    assert not compact.too_small([c.uncompressed_size for c in chunks]) and len(chunks) < 10
    ids = {i.channel_id: t for t, i in log.topics().items()}
    shared = [c for c in chunks if len(c.message_index_offsets) > 1]
    assert len(shared) == 1 and {ids[c] for c in shared[0].message_index_offsets} == {
        "/run/event", *(f"/quiet/{q}" for q in range(8))
    }
    got = [(m.topic, m.log_time_ns, m.data) for m in log.iter_raw()]
    assert sorted(got) == sorted(written) and len(got) == len(written)
    assert [t for _, t, _ in got] == sorted(t for _, t, _ in written)  # log-time order
    assert [m.sequence for m in log.iter_raw("/quiet/3")] == list(range(1, 13))
    with open(p, "rb") as f:
        n = sum(1 for _ in make_reader(f, validate_crcs=True).iter_messages())
    assert n == len(written) and len(log.table("/pressure/command")) == 1200
    counts = {t: v["count"] for t, v in run_js("read.mjs", str(p))["topics"].items()}
    assert counts == {t: i.count for t, i in log.topics().items()}


def test_always_rechunks_a_log_whose_chunks_are_not_small(tmp_path: Path) -> None:
    p = tmp_path / "run.mcap"
    _run_like(p, chunk_size=16_384, seconds=4)
    assert compact.compact(p, 1 << 20) is True  # as the writer's close does
    before = [(m.topic, m.log_time_ns, m.data) for m in open_log(p).iter_raw()]
    assert compact.compact(p, 1 << 20) is False  # nothing small left: as it is
    assert compact.compact(p, 1 << 18, always=True) is True  # rewritten all the same
    assert [(m.topic, m.log_time_ns, m.data) for m in open_log(p).iter_raw()] == before
    assert sorted(q.name for q in tmp_path.iterdir()) == ["run.mcap"]
