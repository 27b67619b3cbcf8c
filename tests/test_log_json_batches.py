"""Log.read_json on a finished log reads a chunk at a time (armctl.log.indexed.indexed_texts):
the same messages, times and order as the message-by-message read (iter_raw), on chunks of
one channel (batched), chunks of many (walked), overlapping chunks, undecodable messages and
damaged chunks."""

from __future__ import annotations

from pathlib import Path

import pytest
from _log_helpers import garble_chunk

from armctl.log import indexed
from armctl.log.json_reads import decode_topics
from armctl.log.reader import open_log
from armctl.log.writer import LogWriter

T0 = 1_700_000_000_000_000_000
FIXTURE = Path(__file__).parent / "fixtures" / "small_sweep.mcap"


def _one_by_one(path: Path, topics: list[str]) -> tuple[dict, int]:
    """What read_json gave before: every message through iter_raw, one orjson call a topic."""
    log = open_log(path)
    return decode_topics(log.iter_raw(topics), topics)


def _same_as_one_by_one(path: Path, topics: list[str]) -> dict:
    log = open_log(path)
    got = log.read_json(topics)
    want, bad = _one_by_one(path, topics)
    assert log.undecoded == bad
    for t in topics:
        assert got[t][0] == want[t][0], t  # the times, in the same order
        assert got[t][1] == want[t][1], t  # the objects
    return got


def _overlapping(path: Path) -> list[tuple[str, int, int]]:
    """Two topics, one written late (150 ms in the past): chunks overlap in time; log times
    repeat (ties in file order)."""
    w = LogWriter(path, chunk_size=2048)
    w.register("/a", "armctl.RunEvent")
    w.register("/late", "armctl.RunEvent")
    written = []
    for i in range(3000):
        t = T0 + (i // 2) * 1_000_000  # two messages a time: ties
        w.write("/a", {"t_mono_ns": i, "event": "a"}, t)
        written.append(("/a", t, i))
        if i % 7 == 0 and i >= 200:
            tl = t - 150_000_000
            w.write("/late", {"t_mono_ns": i, "event": "late"}, tl)
            written.append(("/late", tl, i))
    w.close({"exit_code": "0"})
    return written


def test_overlapping_chunks_and_ties_read_as_message_by_message(tmp_path: Path) -> None:
    p = tmp_path / "ooo.mcap"
    written = _overlapping(p)
    got = _same_as_one_by_one(p, ["/late", "/a"])
    pairs = [(tp, t, o["t_mono_ns"]) for tp in got for t, o in zip(*got[tp], strict=True)]
    assert sorted(pairs) == sorted(written)
    times = got["/late"][0]
    assert times == sorted(times) and len(times) == len({w for w in written if w[0] == "/late"})
    # ties of /a: in the order written
    assert [o["t_mono_ns"] for o in got["/a"][1]] == list(range(3000))


def test_one_channel_chunks_are_batched_and_others_walked(tmp_path: Path, monkeypatch) -> None:
    walked: list[int] = []
    real = indexed._walk

    def counting(raw, at, ids, warn):  # noqa: ANN001, ANN202
        walked.append(at)
        return real(raw, at, ids, warn)

    monkeypatch.setattr(indexed, "_walk", counting)
    p = tmp_path / "ooo.mcap"
    _overlapping(p)
    log = open_log(p)
    n_chunks = len(log.chunk_index())
    _same_as_one_by_one(p, ["/a", "/late"])
    assert n_chunks > 20 and not walked  # armctl's one-channel chunks: no record walked
    # an older writer's chunk holding every topic: walked, the same messages
    topics = [t for t, i in open_log(FIXTURE).topics().items() if i.count]
    topics = [t for t in topics if open_log(FIXTURE).layout(t) is None]
    got = _same_as_one_by_one(FIXTURE, topics)
    assert walked and sum(len(got[t][0]) for t in topics) > 500


def test_undecodable_messages_are_left_out_and_counted(tmp_path: Path) -> None:
    p = tmp_path / "events.mcap"
    w = LogWriter(p, chunk_size=4096)
    w.register("/run/event", "armctl.RunEvent")
    for i in range(600):
        data = b"{broken" if i % 97 == 5 else b'{"t_mono_ns":%d,"event":"e"}' % i
        if i == 300:
            data = b"1, 2"  # a comma list: valid inside an array, not as a message
        w.write_encoded("/run/event", data, T0 + i * 10_000_000)
    w.close({"exit_code": "0"})
    log = open_log(p)
    times, objs = log.read_json(["/run/event"])["/run/event"]
    bad = [i for i in range(600) if i % 97 == 5 or i == 300]
    assert log.undecoded == len(bad) and len(objs) == 600 - len(bad)
    assert [o["t_mono_ns"] for o in objs] == [i for i in range(600) if i not in bad]
    assert times == [T0 + o["t_mono_ns"] * 10_000_000 for o in objs]  # still paired
    _same_as_one_by_one(p, ["/run/event"])


@pytest.mark.parametrize("where", ["data", "size"])
def test_a_damaged_chunk_is_skipped_once_with_a_warning(tmp_path: Path, where: str) -> None:
    p = tmp_path / "ooo.mcap"
    _overlapping(p)
    # the middle of its data, or its uncompressed size (after opcode, length and two times)
    bad = garble_chunk(p, "/a", 5, tmp_path / "bad.mcap", at=None if where == "data" else 25)
    log = open_log(bad)
    times, objs = log.read_json(["/a"])["/a"]
    assert 0 < len(objs) < 3000 and log.skipped == 1 and len(log.warnings) == 1, log.warnings
    assert times == sorted(times)
    _same_as_one_by_one(bad, ["/a", "/late"])
