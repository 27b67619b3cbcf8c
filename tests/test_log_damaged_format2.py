"""Damaged format 2 logs (binary CDR pressure topics) are handled as issue 9 handles format 1:
a damaged chunk is skipped with a warning, never a traceback; a damaged index is read front to
back; a record that is not its topic's fixed-size record is left out and counted; and what is
read is exactly what was written (no row ever holds another sample's values)."""

from __future__ import annotations

import math
import random
import struct
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_log_damaged import KINDS, damaged

from armctl.cli.info_cmd import log_info
from armctl.errors import InputError
from armctl.log import cdr, topics
from armctl.log.reader import open_log
from armctl.log.writer import LogWriter

N = 1500
BINARY = ("/pressure/command", "/pressure/measured")


def _kpa(i: np.ndarray) -> np.ndarray:
    """The kPa written for samples ``i`` (n, 3): NaN and -0.0 among them."""
    k = np.stack([i * 0.5, -(i % 2) * 0.0, np.where(i % 7 == 0, math.nan, i / 3.0)], axis=1)
    return k.astype("<f8")


def _write(path: Path, compression: str = "zstd") -> Path:
    w = LogWriter(path, chunk_size=4096, compression=compression)
    lc, lm = topics.pressure_command(3), topics.pressure_measured(3)
    w.register_layout("/pressure/command", lc)
    w.register_layout("/pressure/measured", lm)
    w.register("/log", "foxglove.Log")
    w.metadata("run", {"backend": "fake"})
    w.attach("rig/x.yaml", b"a: 1\n", "application/yaml")
    kpa = _kpa(np.arange(N))
    for i in range(N):
        t = 1_000 + i * 5_000_000
        w.write_encoded("/pressure/command", lc.packer.pack(cdr.HEADER, i, t, 0, *kpa[i]), t)
        m = lm.packer.pack(cdr.HEADER, i, t, 0, *kpa[i], 0, i % 3, 0, 1, True)
        w.write_encoded("/pressure/measured", m, t)
        if i % 100 == 0:
            w.write_encoded("/log", b'{"message":"m%d"}' % i, t)
    w.close({"exit_code": "0", "reason": "done"})
    return path


@pytest.fixture(scope="module")
def good(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _write(tmp_path_factory.mktemp("f2damaged") / "good.mcap")


def _exact(t: np.ndarray) -> None:
    """Every row read holds its own sample's values, bit for bit."""
    want = _kpa(t["sample"].astype(np.int64))
    assert np.array_equal(t["kpa"].view("<u8"), want.view("<u8"))
    assert np.array_equal(t["log_time_ns"], 1_000 + t["sample"].astype(np.int64) * 5_000_000)


def _read_all(p: Path) -> tuple[object, dict[str, np.ndarray]]:
    log = open_log(p)
    log.topics()
    log.metadata()
    log.attachments()
    for _ in log.iter_messages():
        pass
    got = {t: log.table(t) for t in BINARY if t in log.topics() and log.layout(t) is not None}
    for t in got.values():
        _exact(t)
    log_info(p)
    return log, got


@pytest.mark.parametrize("kind", KINDS)
def test_damaged_format_2_logs_are_read_with_warnings(good: Path, tmp_path: Path, kind: str):
    for seed in range(3):
        bad = damaged(good, tmp_path / "bad.mcap", kind, random.Random(seed))
        before = bad.read_bytes()
        try:
            log, got = _read_all(bad)
        except InputError as e:
            assert kind == "wrong magic" and "\n" not in str(e)
            continue
        assert bad.read_bytes() == before  # never modified
        assert all(len(t) <= N for t in got.values())
        if kind in ("bit flips in a chunk", "chunk claims a huge size"):
            assert len(got["/pressure/command"]) < N
            assert any("chunk at offset" in w for w in log.warnings), log.warnings
            assert len(got["/pressure/measured"]) == N  # the other topic's chunks are whole


def test_a_damaged_index_is_read_front_to_back(good: Path, tmp_path: Path) -> None:
    log = open_log(good)
    ci = log._summary.chunk_indexes[5]
    data = bytearray(good.read_bytes())
    # the ChunkIndex record in the summary: its times, then the chunk's offset (made absurd)
    key = struct.pack("<QQQ", ci.message_start_time, ci.message_end_time, ci.chunk_start_offset)
    at = data.rindex(key)
    data[at + 16 : at + 24] = struct.pack("<Q", 2**50)
    bad = tmp_path / "index.mcap"
    bad.write_bytes(bytes(data))
    log, got = _read_all(bad)
    assert not log.indexed and any("index is damaged" in w for w in log.warnings), log.warnings
    assert all(len(t) == N for t in got.values())  # every chunk is still there


def _first_plain_chunk(tmp_path: Path, topic: str) -> tuple[bytearray, int]:
    """An uncompressed log's bytes with the CRC of ``topic``'s first chunk zeroed (none, so
    damage inside shows), and where that chunk's first Message record starts."""
    p = _write(tmp_path / "plain.mcap", compression="none")
    log = open_log(p)
    cid = log.topics()[topic].channel_id
    ci = next(c for c in log._summary.chunk_indexes if cid in c.message_index_offsets)
    data = bytearray(p.read_bytes())
    body = ci.chunk_start_offset + 9
    data[body + 24 : body + 28] = bytes(4)  # the chunk's CRC: 0 (none)
    clen = struct.unpack_from("<I", data, body + 28)[0]
    return data, body + 32 + clen + 8  # after the compression name and the records' length


def test_a_record_that_is_not_its_topics_record_is_left_out(tmp_path: Path) -> None:
    data, records = _first_plain_chunk(tmp_path, "/pressure/command")
    rec_len = 31 + topics.pressure_command(3).length
    data[records + 2 * rec_len + 31] ^= 0xFF  # the third record's CDR header
    bad = tmp_path / "record.mcap"
    bad.write_bytes(bytes(data))
    log = open_log(bad)
    t = log.table("/pressure/command")
    assert len(t) == N - 1 and 2 not in t["sample"]
    _exact(t)
    assert any("wrong shape" in w for w in log.warnings), log.warnings


@settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(st.data())
def test_fuzz_format_2_tables(good: Path, tmp_path: Path, data: st.DataObject) -> None:
    b = bytearray(good.read_bytes())
    for _ in range(data.draw(st.integers(1, 4))):
        i = data.draw(st.integers(8, len(b) - 1))
        op = data.draw(st.sampled_from(["flip", "zero", "u64"]))
        if op == "flip":
            b[i] ^= 1 << data.draw(st.integers(0, 7))
        elif op == "zero":
            b[i : i + 512] = bytes(len(b[i : i + 512]))
        else:
            b[i : i + 8] = struct.pack("<Q", data.draw(st.integers(0, 2**64 - 1)))
    p = tmp_path / "fuzz.mcap"
    p.write_bytes(bytes(b))
    try:
        _read_all(p)
    except InputError as e:
        assert str(e).startswith(str(p))


def test_json_that_does_not_decode_is_left_out_and_counted(tmp_path: Path) -> None:
    data, records = _first_plain_chunk(tmp_path, "/log")
    first = records + 31  # the first message's JSON
    assert data[first : first + 1] == b"{"
    data[first] = ord("x")
    bad = tmp_path / "json.mcap"
    bad.write_bytes(bytes(data))
    log = open_log(bad)
    got = [o["message"] for _, _, o in log.iter_messages(["/log"])]
    assert got == [f"m{i}" for i in range(100, N, 100)] and log.undecoded == 1
