"""LogWriter: round trips through armctl's reader and mcap's own reader, schemas, threads."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import threading
import time
from collections import Counter

import numpy as np
import pytest
from _log_helpers import T0, TOPICS, normalised, validation_errors, write_sample_log
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import NonSeekingReader, make_reader

from armctl.log.reader import open_log
from armctl.log.schemas import SCHEMAS
from armctl.log.writer import LogWriter, encode_message


def test_round_trip_through_armctl_reader(tmp_path):
    p = tmp_path / "runs" / "deep" / "a.mcap"  # parent folders are created
    w = write_sample_log(p, 300)
    log = open_log(p)
    assert not log.truncated and log.error is None and log.complete
    assert log.profile == "armctl"
    topics = log.topics()
    assert {t: i.count for t, i in topics.items()} == w["counts"]
    assert {t: i.schema_name for t, i in topics.items() if t in TOPICS} == TOPICS
    assert topics["/never/written"].count == 0
    assert topics["/tf"].metadata == {"unit": "mm"}
    assert log.start_ns == w["start_ns"] and log.end_ns == w["end_ns"]
    assert log.duration_s == pytest.approx(2.99)
    assert topics["/pressure/command"].rate_hz == pytest.approx(100.0)
    assert topics["/prediction/backbone"].rate_hz == pytest.approx(10.0)
    got: dict[str, list] = {t: [] for t in w["counts"]}
    last_t = -1
    for topic, t, obj in log.iter_messages():
        assert t >= last_t  # indexed read is in log-time order
        last_t = t
        got[topic].append(obj)
    for topic, objs in w["written"].items():
        assert got[topic] == [normalised(o) for o in objs], topic
    assert log.metadata() == {
        "run": w["metadata"]["run"],
        "run_status": {**w["metadata"]["run_status"], "closed_utc": ANY_UTC},
    }
    atts = {a.name: (a.data, a.media_type) for a in log.attachments()}
    assert atts == w["attachments"]
    idx = {a.name: a.size for a in log.attachment_index()}
    assert idx == {k: len(v[0]) for k, v in w["attachments"].items()}


class _AnyUtc:
    def __eq__(self, other: object) -> bool:
        return isinstance(other, str) and other.endswith("Z") and other[:2] == "20"


ANY_UTC = _AnyUtc()


def test_round_trip_through_mcap_package_reader(tmp_path):
    p = tmp_path / "a.mcap"
    w = write_sample_log(p, 200)
    with open(p, "rb") as f:
        r = make_reader(f, validate_crcs=True)
        summary = r.get_summary()
        assert summary is not None and summary.statistics is not None
        assert summary.statistics.message_count == sum(w["counts"].values())
        assert len(summary.chunk_indexes) > 1  # 64 KiB chunks: several
        counts: Counter[str] = Counter()
        seqs: dict[str, list[int]] = {}
        for schema, channel, msg in r.iter_messages(log_time_order=True):
            assert schema is not None and schema.encoding == "jsonschema"
            assert channel.message_encoding == "json"
            counts[channel.topic] += 1
            seqs.setdefault(channel.topic, []).append(msg.sequence)
            json.loads(msg.data)
        assert {k: v for k, v in w["counts"].items() if v} == dict(counts)
        for topic, s in seqs.items():  # per-channel sequence numbers 1, 2, 3, ...
            assert s == list(range(1, len(s) + 1)), topic
        assert sorted(a.name for a in r.iter_attachments()) == sorted(w["attachments"])
        assert {m.name for m in r.iter_metadata()} == {"run", "run_status"}
    # The same file read linearly, CRCs checked, gives the same messages.
    with open(p, "rb") as f:
        n = sum(
            1 for _ in NonSeekingReader(f, validate_crcs=True).iter_messages(log_time_order=False)
        )
    assert n == sum(w["counts"].values())


def test_every_message_validates_against_its_stored_schema(tmp_path):
    p = tmp_path / "a.mcap"
    w = write_sample_log(p, 120)
    log = open_log(p)
    stored = log.schemas()
    # The stored schemas are exactly the built-in ones.
    for name, schema in stored.items():
        assert schema == SCHEMAS[name], name
    by_topic = {t: i.schema_name for t, i in log.topics().items()}
    n = 0
    for topic, _, obj in log.iter_messages():
        errs = validation_errors(stored[by_topic[topic]], obj)
        assert not errs, (topic, errs[:3])
        n += 1
    assert n == sum(w["counts"].values()) > 600


def test_schemas_reject_bad_messages():
    cmd = SCHEMAS["armctl.PressureCommand"]
    good = {"sample": 1, "t_mono_ns": 5, "step_index": 0, "kpa": [1.0, 2.0]}
    assert not validation_errors(cmd, good)
    assert validation_errors(cmd, {**good, "extra": 1})  # additionalProperties false
    assert validation_errors(cmd, {k: v for k, v in good.items() if k != "kpa"})
    assert validation_errors(cmd, {**good, "kpa": [None]})  # commands are never unknown
    meas = SCHEMAS["armctl.PressureMeasured"]
    ok = {
        "sample": 1,
        "t_mono_ns": 5,
        "kpa": [None, 3.0],
        "lateness_ns": 0,
        "faults": [],
        "retries": 0,
    }
    assert not validation_errors(meas, ok)
    assert validation_errors(
        SCHEMAS["armctl.ArmState"],
        {"sample": 1, "source": "guess", "tip_mm": [0, 0, 0], "segments": []},
    )


def test_nan_becomes_null_and_numpy_is_converted():
    obj = {
        "a": float("nan"),
        "b": [1.0, float("inf")],
        "c": np.array([1.5, np.nan]),
        "d": np.float32(2.5),
        "e": np.int64(3),
        "f": (1, 2),
    }
    data = encode_message(obj)
    assert json.loads(data) == {
        "a": None,
        "b": [1.0, None],
        "c": [1.5, None],
        "d": 2.5,
        "e": 3,
        "f": [1, 2],
    }
    assert b" " not in data  # compact
    assert json.loads(encode_message({"x": "é"})) == {"x": "é"}
    with pytest.raises(TypeError):
        encode_message({"x": object()})


def test_register_rules(tmp_path):
    w = LogWriter(tmp_path / "a.mcap")
    a = w.register("/x", "armctl.PressureCommand")
    assert w.register("/x", "armctl.PressureCommand") == a
    with pytest.raises(ValueError, match="already registered"):
        w.register("/x", "armctl.Capture")
    with pytest.raises(KeyError, match="no built-in schema"):
        w.register("/y", "armctl.NoSuchThing")
    custom = {"type": "object", "properties": {"v": {"type": "number"}}, "required": ["v"]}
    w.register("/cam/info", "cameras.FrameInfo", custom)
    w.register("/cam2/info", "cameras.FrameInfo", custom)  # schema shared, not duplicated
    with pytest.raises(KeyError, match="not registered"):
        w.write("/nope", {}, T0)
    w.write("/cam/info", {"v": 1.0}, T0)
    w.close({"exit_code": "0"})
    log = open_log(tmp_path / "a.mcap")
    assert log.schemas()["cameras.FrameInfo"] == custom
    with open(tmp_path / "a.mcap", "rb") as f:
        assert len(make_reader(f).get_summary().schemas) == 2


def test_close_is_idempotent_and_always_writes_run_status(tmp_path):
    p = tmp_path / "a.mcap"
    w = LogWriter(p)
    w.register("/x", "armctl.RunEvent")
    w.write("/x", {"t_mono_ns": 1, "event": "start"}, T0)
    w.close({"exit_code": 143, "reason": "SIGTERM"})
    w.close({"exit_code": "0", "reason": "second close ignored"})
    assert w.closed
    w.write("/x", {"t_mono_ns": 2, "event": "late"}, T0 + 1)  # dropped, counted
    assert w.dropped_after_close == 1
    with pytest.raises(RuntimeError):
        w.attach("late.txt", b"x", "text/plain")
    log = open_log(p)
    st = log.metadata()["run_status"]
    assert st["exit_code"] == "143" and st["reason"] == "SIGTERM"
    assert log.topics()["/x"].count == 1
    # An empty log (no messages) is still a valid file with run_status.
    q = tmp_path / "empty.mcap"
    LogWriter(q).close()
    e = open_log(q)
    assert not e.truncated and e.message_count == 0 and "run_status" in e.metadata()


def test_context_manager_records_the_exception(tmp_path):
    p = tmp_path / "a.mcap"
    with pytest.raises(ZeroDivisionError), LogWriter(p) as w:
        w.register("/x", "armctl.RunEvent")
        raise ZeroDivisionError("boom")
    st = open_log(p).metadata()["run_status"]
    assert st["exit_code"] == "1" and "boom" in st["reason"]


def test_flush_interval_puts_messages_on_disk_while_open(tmp_path):
    p = tmp_path / "a.mcap"
    w = LogWriter(p, flush_interval_s=0.2)
    w.register("/x", "armctl.RunEvent")
    w.attach("protocol.yaml", b"a: 1\n", "application/yaml")
    for i in range(5):
        w.write("/x", {"t_mono_ns": i, "event": "e"}, T0 + i)
    # No further writes: the background flusher must still push the chunk out.
    deadline = time.monotonic() + 3.0
    while w.flush_count == 0 and time.monotonic() < deadline:
        time.sleep(0.05)
    assert w.flush_count >= 1
    snap = tmp_path / "snap.mcap"
    shutil.copyfile(p, snap)  # what a crash right now would leave
    log = open_log(snap)
    assert log.truncated and log.topics()["/x"].count == 5
    assert [a.name for a in log.attachments()] == ["protocol.yaml"]
    w.close({"exit_code": "0"})


def test_flush_on_write_path_bounds_the_loss(tmp_path):
    p = tmp_path / "a.mcap"
    w = LogWriter(p, flush_interval_s=0.05, chunk_size=1 << 30)
    w.register("/x", "armctl.RunEvent")
    t_end = time.monotonic() + 0.6
    i = 0
    while time.monotonic() < t_end:
        w.write("/x", {"t_mono_ns": i, "event": "e"}, T0 + i)
        i += 1
        time.sleep(0.002)
    snap = tmp_path / "snap.mcap"
    shutil.copyfile(p, snap)
    recovered = open_log(snap).topics()["/x"].count
    w.close()
    # at most ~0.05 s (about 25 writes at 2 ms) plus scheduling noise can be missing
    assert recovered >= i - 200 and recovered > 0
    assert w.flush_count >= 5


def test_threads_write_concurrently(tmp_path):
    p = tmp_path / "a.mcap"
    w = LogWriter(p, chunk_size=16 * 1024, flush_interval_s=0.05)
    topics = [f"/t{k}" for k in range(4)]
    for t in topics:
        w.register(t, "armctl.RunEvent")
    n = 2000

    def work(topic: str) -> None:
        for i in range(n):
            w.write(topic, {"t_mono_ns": i, "event": topic}, T0 + i)

    threads = [threading.Thread(target=work, args=(t,)) for t in topics]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    w.close({"exit_code": "0"})
    log = open_log(p)
    assert {t: i.count for t, i in log.topics().items()} == dict.fromkeys(topics, n)
    per: dict[str, list[int]] = {t: [] for t in topics}
    for m in log.iter_raw():
        per[m.topic].append(m.sequence)
        assert json.loads(m.data)["event"] == m.topic
    for t in topics:
        assert sorted(per[t]) == list(range(1, n + 1))


_json_leaf = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(min_value=-(2**63), max_value=2**63 - 1),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=20),
)
_json = st.recursive(
    _json_leaf,
    lambda inner: st.one_of(
        st.lists(inner, max_size=5), st.dictionaries(st.text(max_size=8), inner, max_size=5)
    ),
    max_leaves=30,
)


@settings(max_examples=40)
@given(
    objs=st.lists(st.dictionaries(st.text(max_size=8), _json, max_size=6), min_size=1, max_size=20),
    times=st.lists(st.integers(min_value=0, max_value=2**63 - 1), min_size=20, max_size=20),
)
def test_any_json_object_round_trips(tmp_path_factory, objs, times):
    p = tmp_path_factory.mktemp("h") / "h.mcap"
    w = LogWriter(p, chunk_size=512)
    w.register("/any", "any", {"type": "object"})
    for obj, t in zip(objs, times, strict=False):
        w.write("/any", obj, t)
    w.close()
    got = list(open_log(p).iter_messages())
    want = sorted(zip(times, range(len(objs)), objs, strict=False), key=lambda x: (x[0], x[1]))
    assert [o for _, _, o in got] == [normalised(o) for _, _, o in want]
    assert [t for _, t, _ in got] == [t for t, _, _ in want]


def test_log_modules_import_without_mcap():
    code = (
        "import sys, armctl.cli.info_cmd, armctl.log.foxglove, armctl.log.schemas, "
        "armctl.log.writer, armctl.log.reader; "
        "bad = [m for m in ('mcap', 'numpy', 'zstandard') if m in sys.modules]; "
        "assert not bad, bad"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr


def test_write_encoded_passes_bytes_through(tmp_path):
    p = tmp_path / "a.mcap"
    w = LogWriter(p)
    w.register("/x", "armctl.RunEvent")
    raw = b'{"t_mono_ns":7,"event":"copied"}'
    w.write_encoded("/x", raw, T0, publish_time_ns=T0 - 5)
    w.write("/x", {"t_mono_ns": 8, "event": "normal"}, T0 + 1)
    w.close()
    msgs = list(open_log(p).iter_raw())
    assert msgs[0].data == raw and msgs[0].publish_time_ns == T0 - 5 and msgs[0].sequence == 1
    assert msgs[1].sequence == 2 and msgs[1].publish_time_ns == T0 + 1


def test_uncompressed_logs_read_the_same(tmp_path):
    a, b = tmp_path / "z.mcap", tmp_path / "n.mcap"
    for p, comp in ((a, "zstd"), (b, "none")):
        w = LogWriter(p, compression=comp, chunk_size=4096)
        w.register("/x", "armctl.RunEvent")
        for i in range(500):
            w.write("/x", {"t_mono_ns": i, "event": "e", "message": "m" * 20}, T0 + i)
        w.close()
    assert list(open_log(a).iter_messages()) == list(open_log(b).iter_messages())
    assert a.stat().st_size < b.stat().st_size / 3
    with pytest.raises(ValueError, match="compression"):
        LogWriter(tmp_path / "c.mcap", compression="lz4")


def test_add_messages_writes_the_records_add_message_writes():
    """The bulk path (numpy-assembled record headers) writes the records one add_message
    per record writes (sequence, times, bytes), across calls and chunk boundaries."""
    import io

    from armctl.log.mcap_file import McapFileWriter

    data = [b'{"sample":%d}' % i + b" " * (i % 7) for i in range(3000)]
    times = [1_700_000_000_000_000_000 + 10_000_000 * i for i in range(3000)]

    def written(bulk: bool, background: bool = False) -> bytes:
        out = io.BytesIO()
        w = McapFileWriter(
            out, profile="armctl", library="t", chunk_size=16_384, background=background
        )
        sid = w.add_schema("s", "jsonschema", b"{}")
        cid = w.add_channel("/a", "json", sid, {})
        if bulk:
            for a in range(0, 3000, 700):
                w.add_messages(cid, a + 1, times[a : a + 700], data[a : a + 700])
        else:
            for i, (t, d) in enumerate(zip(times, data, strict=True)):
                w.add_message(cid, i + 1, t, t, d)
        w.finish()
        return out.getvalue()

    bulk, single = written(True), written(False)
    assert len(bulk) > 50_000
    # the chunks may be cut at other records (the bulk path checks the size per call), so
    # compare the message records as a reader sees them
    def records(b: bytes) -> list[tuple[int, int, int, bytes]]:
        return [
            (m.sequence, m.log_time, m.publish_time, m.data)
            for _, _, m in make_reader(io.BytesIO(b)).iter_messages(log_time_order=False)
        ]

    assert records(bulk) == records(single)
    assert len(records(bulk)) == 3000
    # chunks compressed by the worker threads: the same file, byte for byte
    assert written(True, background=True) == bulk
    assert written(False, background=True) == single


def test_record_groups_cut_every_channel_at_the_same_rows():
    """add_record_groups (predict-only's bulk path): the records of several channels, batch
    after batch, come back as written (independent reader); every chunk is closed at a row
    where the others are closed too, and none exceeds the chunk size by more than one row."""
    import io

    from mcap.records import Chunk, MessageIndex
    from mcap.stream_reader import StreamReader

    from armctl.log.mcap_file import McapFileWriter, message_headers

    t0 = 1_700_000_000_000_000_000
    rows_total, chunk_size = 3000, 16_384
    # per channel: how many messages per row (0 on odd rows: 1, 2 on some) and their size
    shapes = {"/a": (lambda r: 1, 90), "/b": (lambda r: 1 - r % 2, 700), "/c": (lambda r: 2, 40)}

    def batch(name: str, lo: int, hi: int, seq0: int, cid: int):
        per, size = shapes[name]
        rows = np.array([r for r in range(lo, hi) for _ in range(per(r))], dtype=np.int64)
        data = [b'{"row":%d,"pad":"%s"}' % (r, b"x" * (size + r % 5)) for r in rows.tolist()]
        times = t0 + 1_000_000 * rows
        heads = message_headers(cid, seq0 + np.arange(len(rows)), times, [len(d) for d in data])
        recs = [h + d for h, d in zip(heads, data, strict=True)]
        offsets = np.concatenate([[0], np.cumsum([len(x) for x in recs])]).astype(np.int64)
        return (cid, b"".join(recs), offsets, times, rows - lo), data, times

    out = io.BytesIO()
    w = McapFileWriter(out, profile="armctl", library="t", chunk_size=chunk_size, background=True)
    sid = w.add_schema("s", "jsonschema", b"{}")
    cids = {name: w.add_channel(name, "json", sid, {}) for name in shapes}
    want: dict[int, list[tuple[int, bytes]]] = {c: [] for c in cids.values()}
    seq = dict.fromkeys(cids.values(), 1)
    for lo in range(0, rows_total, 700):  # batches, the last one short
        hi = min(lo + 700, rows_total)
        groups = []
        for name, cid in cids.items():
            g, data, times = batch(name, lo, hi, seq[cid], cid)
            seq[cid] += len(data)
            want[cid] += list(zip(times.tolist(), data, strict=True))
            groups.append(g)
        w.add_record_groups(groups, hi - lo)
    w.finish()
    raw = out.getvalue()

    got: dict[int, list[tuple[int, bytes]]] = {c: [] for c in cids.values()}
    seqs: dict[int, list[int]] = {c: [] for c in cids.values()}
    for _, ch, m in make_reader(io.BytesIO(raw)).iter_messages(log_time_order=False):
        got[ch.id].append((m.log_time, m.data))
        seqs[ch.id].append(m.sequence)
    assert got == want
    assert all(s == list(range(1, len(s) + 1)) for s in seqs.values())

    # the chunks in file order with the rows they hold (first, last)
    spans = []
    for rec in StreamReader(io.BytesIO(raw), emit_chunks=True).records:
        if isinstance(rec, Chunk):
            spans.append([rec.uncompressed_size, None, rec])
        elif isinstance(rec, MessageIndex):
            rows = [(t - t0) // 1_000_000 for t, _ in rec.records]
            spans[-1][1] = (rec.channel_id, min(rows), max(rows))
    assert len(spans) > 20
    biggest_row = max(size + 60 for _, size in shapes.values()) * 2
    assert all(size <= chunk_size + biggest_row for size, _, _ in spans)
    # chunks closed together come one after another, one per channel in channel order; every
    # row of such a group comes before every row of the next group (the same cut for all)
    closes: list[list[tuple[int, int, int]]] = []
    for _, (cid, first, last), _ in spans:
        if not closes or cid <= closes[-1][-1][0]:
            closes.append([])
        closes[-1].append((cid, first, last))
    assert len(closes) > 8
    assert sum(len(c) > 1 for c in closes) > 8
    for now, nxt in zip(closes[:-1], closes[1:], strict=True):
        assert max(last for _, _, last in now) < min(first for _, first, _ in nxt)


def test_chunk_crcs_are_zlibs_and_come_from_isal_where_it_installs():
    """armctl.log.crc gives zlib's CRC-32 (what MCAP readers check), from ISA-L on the
    machines its wheel installs on (pyproject's marker), so a missing speed-up shows."""
    import platform
    import random
    import zlib

    from armctl.log import crc

    rng = random.Random(7)
    for n in (0, 1, 15, 16, 17, 255, 4096, 1 << 20):
        data = rng.randbytes(n)
        assert crc.crc32(data) == zlib.crc32(data)
        assert crc.crc32(data[n // 2 :], crc.crc32(data[: n // 2])) == zlib.crc32(data)
    if platform.machine() in ("x86_64", "AMD64", "aarch64", "arm64"):
        assert crc.fast()
