"""Binary per-sample topics (log format 2): fixed-size CDR layouts defined once
(armctl.log.cdr, armctl.log.topics), written by the LogWriter, read back as columns without
a parser (Log.table) and message by message, and decoded identically by an independent
decoder (mcap-ros2-support, the official ROS 2 CDR decoder for MCAP)."""

from __future__ import annotations

import math
import struct
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from armctl.log import cdr, topics
from armctl.log.reader import open_log
from armctl.log.writer import LogWriter

SPECIAL = [math.nan, -0.0, 0.0, math.inf, -math.inf, 5e-324, 1.7976931348623157e308]


def test_offsets_follow_cdr_alignment_from_the_end_of_the_header() -> None:
    lay = topics.pressure_measured(6)
    off = lay.offsets
    # uint64 at 0, int64 at 8, int64 at 16, float64[6] at 24, uint8[6] at 72, uint16 at 78
    # (aligned to 2), bool at 80; counted after the 4-byte encapsulation header
    assert [off[k] - 4 for k in ("sample", "t_mono_ns", "lateness_ns", "kpa")] == [0, 8, 16, 24]
    assert off["channel_faults"] - 4 == 72 and off["retries"] - 4 == 78
    assert off["confirmed"] - 4 == 80 and lay.length == 4 + 81
    odd = cdr.Layout("t/msg/Odd", (cdr.Field("a", "uint8"), cdr.Field("b", "float64")))
    assert odd.offsets == {"a": 4, "b": 12} and odd.length == 20
    assert "float64[6] kpa" in lay.msg_text and lay.msg_text.count("\n") >= 7


def test_the_struct_packer_and_the_numpy_layout_write_the_same_bytes() -> None:
    lay = topics.pressure_command(6)
    kpa = [1.5, -0.0, math.nan, 80.0, 1e-300, 3.0]
    a = lay.packer.pack(cdr.HEADER, 7, -5, -1, *kpa)
    b = lay.pack(sample=7, t_mono_ns=-5, step_index=-1, kpa=kpa)
    assert a == b and len(a) == lay.length
    # the bytes themselves, laid out by hand: header, u64, i64, i32, 4 pad bytes, 6 doubles
    assert a == cdr.HEADER + struct.pack("<Qqi4x6d", 7, -5, -1, *kpa)


def test_parse_msg_reads_back_every_layout_and_refuses_the_rest() -> None:
    for lay in (topics.pressure_command(3), topics.pressure_measured(9)):
        back = cdr.parse_msg(lay.name, lay.msg_text)
        assert back.offsets == lay.offsets and back.length == lay.length
        assert [(f.name, f.type, f.count) for f in back.fields] == [
            (f.name, f.type, f.count) for f in lay.fields
        ]
    for text in ("string label\n", "float64[] kpa\n", "int32 X=3\n", "geometry_msgs/Pose p\n"):
        with pytest.raises(cdr.SchemaError):
            cdr.parse_msg("bad", text)


def _write(path: Path, n: int, n_ch: int = 6, *, chunk: int = 4096) -> np.ndarray:
    """A log with both pressure topics in CDR; returns the commanded kPa (n, n_ch)."""
    rng = np.random.default_rng(1)
    kpa = rng.uniform(0, 80, (n, n_ch))
    kpa[::7, 1] = math.nan
    kpa[3, :] = SPECIAL[:n_ch] if n_ch <= len(SPECIAL) else kpa[3, :]
    w = LogWriter(path, chunk_size=chunk)
    lc, lm = topics.pressure_command(n_ch), topics.pressure_measured(n_ch)
    w.register_layout("/pressure/command", lc, metadata={"channels": "a,b,c,d,e,f"})
    w.register_layout("/pressure/measured", lm)
    w.register("/log", "foxglove.Log")
    for i in range(n):
        t = 1_000_000 + i * 10_000_000
        w.write_encoded("/pressure/command", lc.packer.pack(cdr.HEADER, i, t, i // 50, *kpa[i]), t)
        faults = [0] * n_ch
        faults[i % n_ch] = 2 if i % 11 == 0 else 0
        data = lm.packer.pack(cdr.HEADER, i, t + 1, -i, *kpa[i], *faults, i % 3, i % 5 != 0)
        w.write_encoded("/pressure/measured", data, t)
    w.close({"exit_code": "0", "reason": "done"})
    return kpa


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    """Equal as the bytes of the doubles (NaN, -0.0 and inf included)."""
    return np.array_equal(np.asarray(a, "<f8").view("<u8"), np.asarray(b, "<f8").view("<u8"))


def test_table_reads_exactly_what_was_written(tmp_path: Path) -> None:
    p = tmp_path / "f2.mcap"
    kpa = _write(p, 1000)
    log = open_log(p)
    assert log.format == 2 and log.indexed
    t = log.table("/pressure/command")
    assert len(t) == 1000 and _same(t["kpa"], kpa)  # exact floats, no parsing
    assert np.array_equal(t["sample"], np.arange(1000))
    assert np.array_equal(t["log_time_ns"], 1_000_000 + np.arange(1000) * 10_000_000)
    m = log.table("/pressure/measured")
    assert np.array_equal(m["confirmed"], np.arange(1000) % 5 != 0)
    assert np.array_equal(m["retries"], np.arange(1000) % 3)
    assert m["channel_faults"][11, 11 % 6] == 2 and m["channel_faults"][12].sum() == 0
    # message by message, the same values
    msgs = [o for _, _, o in log.iter_messages(["/pressure/measured"])]
    assert msgs[3]["sample"] == 3 and _same(msgs[3]["kpa"], kpa[3])
    assert msgs[5]["confirmed"] is False and msgs[6]["confirmed"] is True
    with pytest.raises(Exception, match="not a per-sample topic"):
        log.table("/log")


def test_an_independent_decoder_reads_the_same_values(tmp_path: Path) -> None:
    p = tmp_path / "f2.mcap"
    _write(p, 300)
    ours = open_log(p).table("/pressure/measured")
    with open(p, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        got = [d for _s, ch, _m, d in reader.iter_decoded_messages(topics=["/pressure/measured"])]
    assert len(got) == len(ours) == 300
    for row, d in zip(ours, got, strict=True):
        assert d.sample == row["sample"] and d.t_mono_ns == row["t_mono_ns"]
        assert d.lateness_ns == row["lateness_ns"] and d.retries == row["retries"]
        assert bool(d.confirmed) == bool(row["confirmed"])
        assert _same(list(d.kpa), row["kpa"])
        assert list(d.channel_faults) == row["channel_faults"].tolist()


def test_a_truncated_log_reads_its_complete_chunks_as_columns(tmp_path: Path) -> None:
    p = tmp_path / "f2.mcap"
    kpa = _write(p, 2000, chunk=2048)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(p.read_bytes()[: p.stat().st_size * 2 // 3])
    log = open_log(cut)
    assert log.truncated and not log.indexed
    t = log.table("/pressure/command")
    assert 0 < len(t) < 2000
    assert _same(t["kpa"], kpa[t["sample"].astype(int)])


def test_a_damaged_chunk_is_skipped_with_a_warning(tmp_path: Path) -> None:
    p = tmp_path / "f2.mcap"
    kpa = _write(p, 2000, chunk=2048)
    log = open_log(p)
    cid = log.topics()["/pressure/command"].channel_id
    mine = [c for c in log._summary.chunk_indexes if cid in c.message_index_offsets]
    ci = sorted(mine, key=lambda c: c.chunk_start_offset)[3]
    raw = bytearray(p.read_bytes())
    mid = ci.chunk_start_offset + ci.chunk_length // 2
    raw[mid : mid + 8] = b"\xff" * 8
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(raw))
    log = open_log(bad)
    t = log.table("/pressure/command")
    assert 0 < len(t) < 2000 and log.warnings, log.warnings
    assert _same(t["kpa"], kpa[t["sample"].astype(int)])


def test_format_1_logs_give_the_same_columns(tmp_path: Path) -> None:
    from armctl.analysis.logdata import load_run

    fixture = Path(__file__).parent / "fixtures" / "small_sweep.mcap"
    log = open_log(fixture)
    assert log.format == 1
    data, _ = load_run(fixture)
    t = log.table("/pressure/measured")
    # the general orjson path gives the columns load_run gives (each sample once)
    _, first = np.unique(t["sample"], return_index=True)
    np.testing.assert_allclose(t["kpa"][first], data.measured.values, rtol=0, atol=0)
    c = log.table("/pressure/command")
    assert (c["step_index"] == -1).sum() == 1  # the final safe-state zeros


def test_a_chunk_zstd_cannot_shrink_is_stored_uncompressed(tmp_path: Path) -> None:
    lay = cdr.Layout("t/msg/Noise", (cdr.Field("noise", "uint8", 20_000),))
    rng = np.random.default_rng(3)
    noise = rng.integers(0, 256, (40, 20_000), dtype=np.uint8)  # a chunk a message
    p = tmp_path / "noise.mcap"
    w = LogWriter(p, chunk_size=8192)
    w.register_layout("/noise", lay)
    w.register("/log", "foxglove.Log")
    for i, row in enumerate(noise):
        w.write_encoded("/noise", lay.pack(noise=row), i)
    w.close({"exit_code": "0"})
    log = open_log(p)
    assert {c.compression for c in log._summary.chunk_indexes} == {""}  # never inflated
    assert np.array_equal(log.table("/noise")["noise"], noise)
    with open(p, "rb") as f:  # mcap's own reader, CRCs checked
        got = [m.data for _s, _c, m in make_reader(f).iter_messages()]
    assert len(got) == 40 and all(len(d) == lay.length for d in got)
