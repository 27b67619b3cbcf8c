"""Log.table(topic, fields): a few columns of a wide per-sample topic, the same values as the
whole table's, read the same ways (index, stream, damaged chunks, format 1); and
Log.chunk_index(), the public chunk index of an indexed log."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from _log_helpers import garble_chunk

from armctl.log import cdr, topics
from armctl.log.reader import open_log
from armctl.log.records import Opcode
from armctl.log.writer import LogWriter

FIXTURE = Path(__file__).parent / "fixtures" / "small_sweep.mcap"


def _write(path: Path, n: int, *, chunk: int = 2048) -> np.ndarray:
    """Both pressure topics in CDR, 6 channels; returns the kPa written (n, 6)."""
    rng = np.random.default_rng(2)
    kpa = rng.uniform(0, 80, (n, 6))
    kpa[::5, 2] = math.nan
    kpa[4] = [-0.0, math.inf, -math.inf, 5e-324, 0.0, 1.5]
    w = LogWriter(path, chunk_size=chunk)
    lc, lm = topics.pressure_command(6), topics.pressure_measured(6)
    w.register_layout("/pressure/command", lc)
    w.register_layout("/pressure/measured", lm)
    for i in range(n):
        t = 1_000 + i * 10_000_000
        w.write_encoded("/pressure/command", lc.packer.pack(cdr.HEADER, i, t, i // 9, *kpa[i]), t)
        data = lm.packer.pack(cdr.HEADER, i, t + 1, -i, *kpa[i], *[i % 3] * 6, i % 7, i % 2 == 0)
        w.write_encoded("/pressure/measured", data, t)
    w.close({"exit_code": "0", "reason": "done"})
    return kpa


def _bits(a: np.ndarray) -> np.ndarray:
    """Doubles as their bytes (NaN, -0.0 and inf compared exactly)."""
    return np.ascontiguousarray(a, "<f8").view("<u8")


def _check_subset(log_path: Path, topic: str, fields: list[str]) -> np.ndarray:
    full = open_log(log_path).table(topic)
    part = open_log(log_path).table(topic, fields)
    assert part.dtype.names == ("log_time_ns", *[f for f in full.dtype.names if f in fields])
    assert len(part) == len(full) > 0
    assert np.array_equal(part["log_time_ns"], full["log_time_ns"])
    for f in fields:
        if full[f].dtype.kind == "f":
            assert np.array_equal(_bits(part[f]), _bits(full[f])), f
        else:
            assert np.array_equal(part[f], full[f]), f
    return part


def test_a_few_columns_hold_the_whole_tables_values(tmp_path: Path) -> None:
    p = tmp_path / "f2.mcap"
    kpa = _write(p, 1500)
    # asked in another order: the table keeps the layout's order
    part = _check_subset(p, "/pressure/measured", ["kpa", "sample", "retries"])
    assert np.array_equal(_bits(part["kpa"]), _bits(kpa)) and part.itemsize == 8 + 8 + 48 + 2
    assert np.array_equal(part["retries"], np.arange(1500) % 7)
    _check_subset(p, "/pressure/command", ["step_index"])
    with pytest.raises(KeyError, match="nope"):
        open_log(p).table("/pressure/measured", ["sample", "nope"])


def test_a_few_columns_of_a_truncated_and_of_a_damaged_log(tmp_path: Path) -> None:
    p = tmp_path / "f2.mcap"
    kpa = _write(p, 3000)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(p.read_bytes()[: p.stat().st_size // 2])
    log = open_log(cut)
    assert log.truncated and not log.indexed and log.chunk_index() == []
    part = log.table("/pressure/command", ["sample", "kpa"])
    assert 0 < len(part) < 3000
    assert np.array_equal(_bits(part["kpa"]), _bits(kpa[part["sample"].astype(int)]))
    _check_subset(cut, "/pressure/command", ["kpa", "t_mono_ns"])
    # one chunk of /pressure/measured garbled: skipped, the rest read, said so
    log = open_log(garble_chunk(p, "/pressure/measured", 2, tmp_path / "bad.mcap", n=16))
    part = log.table("/pressure/measured", ["sample", "kpa"])
    assert 0 < len(part) < 3000 and log.warnings
    assert np.array_equal(_bits(part["kpa"]), _bits(kpa[part["sample"].astype(int)]))


def test_a_few_columns_of_a_format_1_log() -> None:
    log = open_log(FIXTURE)
    assert log.format == 1
    _check_subset(FIXTURE, "/pressure/measured", ["sample", "kpa"])
    with pytest.raises(KeyError):
        log.table("/pressure/command", ["sample", "nope"])


def test_the_chunk_index_is_the_files_chunks_in_file_order(tmp_path: Path) -> None:
    p = tmp_path / "f2.mcap"
    _write(p, 2000)
    log = open_log(p)
    chunks = log.chunk_index()
    ids = {t.channel_id for t in log.topics().values()}
    offsets = [c.chunk_start_offset for c in chunks]
    assert len(chunks) > 4 and offsets == sorted(offsets)
    raw = p.read_bytes()
    seen: set[int] = set()
    for c in chunks:
        assert raw[c.chunk_start_offset] == Opcode.CHUNK
        for off in c.message_index_offsets.values():
            assert raw[off] == Opcode.MESSAGE_INDEX
        seen |= set(c.message_index_offsets)
    assert seen == ids  # both topics' messages are in the chunks indexed
    # the records are the reader's: a caller's copy of the list leaves the next call's intact
    chunks.clear()
    assert len(log.chunk_index()) == len(offsets)


def _check_columns(log_path: Path, topic: str, fields: list[str] | None) -> dict:
    """Log.columns: the table's columns, the same values, each its own array; an array
    field column-major (each element's column contiguous)."""
    full = open_log(log_path).table(topic, fields)
    cols = open_log(log_path).columns(topic, fields)
    assert list(cols) == list(full.dtype.names)
    for f, col in cols.items():
        assert col.dtype == full[f].dtype, f
        if col.ndim == 1:
            assert col.flags.c_contiguous, f
        else:
            assert col.strides[0] == col.itemsize, f  # an element's values side by side
            assert all(col[:, j].flags.c_contiguous for j in range(col.shape[1])), f
        assert col.shape == full[f].shape, f
        same = _bits(col) == _bits(full[f]) if col.dtype.kind == "f" else col == full[f]
        assert np.all(same), f
    return cols


def test_columns_are_the_tables_columns_each_its_own_array(tmp_path: Path) -> None:
    p = tmp_path / "f2.mcap"
    kpa = _write(p, 2500)
    cols = _check_columns(p, "/pressure/measured", ["kpa", "sample", "confirmed"])
    assert np.array_equal(_bits(cols["kpa"]), _bits(kpa)) and len(cols["sample"]) == 2500
    _check_columns(p, "/pressure/command", None)  # every field
    cut = tmp_path / "cut.mcap"  # read as a stream
    cut.write_bytes(p.read_bytes()[: p.stat().st_size // 2])
    assert 0 < len(_check_columns(cut, "/pressure/command", ["kpa"])["kpa"]) < 2500
    bad = garble_chunk(p, "/pressure/measured", 1, tmp_path / "bad.mcap", n=16)
    got = _check_columns(bad, "/pressure/measured", ["sample", "kpa"])
    assert 0 < len(got["sample"]) < 2500
    assert np.array_equal(_bits(got["kpa"]), _bits(kpa[got["sample"].astype(int)]))
    _check_columns(FIXTURE, "/pressure/measured", ["sample", "kpa"])  # format 1
    with pytest.raises(KeyError, match="nope"):
        open_log(p).columns("/pressure/measured", ["nope"])


def test_columns_come_in_log_time_order(tmp_path: Path) -> None:
    """Messages written out of log-time order: every column sorted by it, as the table's
    rows are."""
    p = tmp_path / "late.mcap"
    lc = topics.pressure_command(6)
    w = LogWriter(p, chunk_size=1024)
    w.register_layout("/pressure/command", lc)
    times = np.random.default_rng(4).permutation(300) * 1000
    for i, t in enumerate(times.tolist()):
        w.write_encoded("/pressure/command", lc.packer.pack(cdr.HEADER, i, t, 0, *[i] * 6), t)
    w.close({"exit_code": "0", "reason": "done"})
    cols = _check_columns(p, "/pressure/command", ["sample", "kpa"])
    order = np.argsort(times, kind="stable")
    assert np.array_equal(cols["log_time_ns"], times[order])
    assert np.array_equal(cols["sample"], order) and np.array_equal(cols["kpa"][:, 3], order)


def test_a_span_gives_its_rows_and_reads_only_its_chunks(tmp_path: Path) -> None:
    # table, columns and iter_raw with span=(lo, hi): the rows whose log time is in it, the
    # whole table's values; the chunks outside it are not read: one garbled there goes
    # unnoticed (read without the span, it is skipped with a warning)
    p = tmp_path / "p.mcap"
    _write(p, 600)  # 6 s at 100 Hz, chunks of 2 kB
    full = open_log(p).table("/pressure/measured")
    t = full["log_time_ns"]
    span = (int(t[200]), int(t[399]))  # both ends included
    part = open_log(p).table("/pressure/measured", span=span)
    assert np.array_equal(part["log_time_ns"], t[200:400])
    for f in full.dtype.names:
        a, b = full[f][200:400], part[f]
        assert np.array_equal(_bits(b), _bits(a)) if a.dtype.kind == "f" else np.array_equal(b, a)
    cols = open_log(p).columns("/pressure/command", span=span)
    whole = open_log(p).columns("/pressure/command")
    assert cols.keys() == whole.keys()
    for k, v in whole.items():
        assert (
            np.array_equal(_bits(cols[k]), _bits(v[200:400]))
            if v.dtype.kind == "f"
            else (np.array_equal(cols[k], v[200:400]))
        ), k
        assert cols[k].flags.f_contiguous or cols[k].ndim == 1, k  # as Log.columns gives them
    got = [m.log_time_ns for m in open_log(p).iter_raw("/pressure/measured", span=span)]
    assert got == t[200:400].tolist()
    assert len(open_log(p).table("/pressure/measured", span=(0, int(t[0]) - 1))) == 0

    log = open_log(p)
    cid = log.topics()["/pressure/measured"].channel_id
    chunks = [c for c in log.chunk_index() if cid in c.message_index_offsets]
    before = [k for k, c in enumerate(chunks) if c.message_end_time < span[0]]
    assert len(before) >= 2 and len(chunks) > len(before) + 2  # the log has chunks on both sides
    bad = garble_chunk(p, "/pressure/measured", before[-1], tmp_path / "bad.mcap", n=16)
    windowed = open_log(bad)
    assert windowed.table("/pressure/measured", span=span).tobytes() == part.tobytes()
    assert windowed.warnings == []
    whole_bad = open_log(bad)
    assert len(whole_bad.table("/pressure/measured")) < len(full)
    assert any("skipped" in w for w in whole_bad.warnings), whole_bad.warnings
