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


# -- the prediction topics: nested types, constant strings, generated from the arm ----------
def test_nested_types_align_each_primitive_from_the_end_of_the_header() -> None:
    lay = topics.pose_in_frame("base")
    off = {k: v - 4 for k, v in lay.offsets.items()}
    # int32 sec at 0, uint32 nanosec at 4, the string's uint32 length at 8 and "base\0" at
    # 12..16, then the first float64 aligned to 8 (24), seven doubles back to back
    assert off["timestamp.sec"] == 0 and off["timestamp.nanosec"] == 4 and off["frame_id"] == 8
    assert off["pose.position.x"] == 24 and off["pose.orientation.w"] == 24 + 6 * 8
    assert lay.length == 4 + 24 + 7 * 8
    data = lay.pack(**{"timestamp.sec": 7, "pose.orientation.w": 1.0})
    assert data == cdr.HEADER + struct.pack("<iII5s7x7d", 7, 0, 5, b"base\0", *[0.0] * 6, 1.0)
    # a longer frame name moves the doubles (still aligned to 8), the layout says where
    assert topics.pose_in_frame("world_frame_x").offsets["pose.position.x"] - 4 == 32
    assert "MSG: geometry_msgs/Quaternion" in lay.msg_text


def test_parse_msg_reads_nested_types_and_fixed_strings_back() -> None:
    for lay in (topics.pose_in_frame("base"), topics.arm_state(3, 9)):
        back = cdr.parse_msg(lay.name, lay.msg_text)
        assert back.offsets == lay.offsets and back.length == lay.length
        assert back.strings == lay.strings and back.dtype() == lay.dtype()
    # a string with no fixed value, an undefined nested type: not columns
    text = topics.pose_in_frame().msg_text
    for bad in (text.replace('; fixed: "base"', ""), text.split("=" * 80)[0]):
        with pytest.raises(cdr.SchemaError):
            cdr.parse_msg("foxglove_msgs/msg/PoseInFrame", bad)


def _decoded_leaf(msg: object, path: str) -> object:
    for part in path.split("."):
        msg = getattr(msg, part)
    return msg


def _prediction_log(path: Path) -> None:
    """A run's prediction topics through the runner's Publisher: known, unknown (NaN) and
    clipped pressures, -0.0 commands."""
    from types import SimpleNamespace

    from armctl.hal.base import Reading
    from armctl.model import load_arm
    from armctl.runner.publish import Publisher

    arm = load_arm(None)
    w = LogWriter(path, chunk_size=4096)
    pub = Publisher(w, arm, SimpleNamespace(n_channels=6, rate_hz=100.0))
    pub.register()
    rng = np.random.default_rng(5)
    lo, hi = arm.pressure_range_kpa()
    for i in range(120):
        cmd = rng.uniform(lo, hi)
        cmd[i % 6] = -0.0
        meas = cmd + rng.normal(0, 0.3, 6)
        if i % 9 == 0:
            meas[2] = math.nan
        if i % 13 == 0:
            meas[4] = hi[4] + 10.0
        t = 10**18 + i * 10_000_000
        pub.write_sample(i, 5000 + i, t, 0, 0, cmd, Reading(meas, 5000 + i), True)
    w.close({"exit_code": "0", "reason": "done"})


def test_every_binary_topic_decodes_independently_to_the_tables_values(tmp_path: Path) -> None:
    p = tmp_path / "pred.mcap"
    _prediction_log(p)
    log = open_log(p)
    binary = {t: log.layout(t) for t in log.topics() if log.layout(t) is not None}
    assert set(binary) >= {"/pressure/command", "/pressure/measured", topics.TOPIC_STATE,
                           topics.TOPIC_TIP, topics.TOPIC_COMMANDED_TIP}  # fmt: skip
    with open(p, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        decoded: dict[str, list] = {}
        for _s, ch, _m, d in reader.iter_decoded_messages(topics=list(binary)):
            decoded.setdefault(ch.topic, []).append(d)
    checked = 0
    for topic, lay in binary.items():
        ours = log.table(topic)
        assert len(ours) == len(decoded[topic]) == log.topics()[topic].count > 0, topic
        for row, d in zip(ours, decoded[topic], strict=True):
            for f in lay.fields:
                got = _decoded_leaf(d, f.name)
                if f.type in ("float64", "float32"):
                    assert _same(np.atleast_1d(np.asarray(got, float)), np.atleast_1d(row[f.name]))
                else:  # uint8[] decodes as bytes
                    got = list(got) if isinstance(got, bytes) else got
                    assert np.array_equal(np.asarray(got), row[f.name]), (topic, f.name)
                checked += 1
            for name, value in lay.strings.items():
                assert _decoded_leaf(d, name) == value
    assert checked > 2500
    st = log.table(topics.TOPIC_STATE)
    unknown = (st["flags"] & topics.STATE_FLAGS["pressure_unknown"]) != 0
    assert unknown.sum() == 14 and np.isnan(st["tip_mm"][unknown]).all()  # NaN decoded too
    assert not st["ok"][unknown].any() and st["ok"][~unknown].all()
    # the commanded -0.0 went through the model: the tip of a -0.0 chamber is finite
    assert np.isfinite(st["tip_mm"][~unknown]).all()


def test_special_values_decode_independently(tmp_path: Path) -> None:
    """NaN, +-0.0, infinities and the extremes, in nested and array fields alike."""
    p = tmp_path / "special.mcap"
    pose, state = topics.pose_in_frame(), topics.arm_state(2, 6)
    w = LogWriter(p)
    w.register_layout("/pose", pose)
    w.register_layout("/state", state)
    values = SPECIAL * 3
    for i in range(len(SPECIAL)):
        v = dict(zip((f.name for f in pose.fields[2:]), values[i : i + 7], strict=True))
        w.write_encoded("/pose", pose.pack(**v), i)
        a = state.empty(1)
        a["tip_mm"] = values[i : i + 3]
        a["end_mm"] = values[i + 1 : i + 7]
        w.write_encoded("/state", a.tobytes(), i)
    w.close({"exit_code": "0", "reason": "done"})
    log = open_log(p)
    with open(p, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        got = [(ch.topic, d) for _s, ch, _m, d in reader.iter_decoded_messages()]
    tp, tst = log.table("/pose"), log.table("/state")
    poses = [d for t, d in got if t == "/pose"]
    states = [d for t, d in got if t == "/state"]
    for row, d in zip(tp, poses, strict=True):
        for f in pose.fields[2:]:
            assert _same(np.array([_decoded_leaf(d, f.name)]), np.array([row[f.name]]))
    for row, d in zip(tst, states, strict=True):
        assert _same(np.array(d.tip_mm), row["tip_mm"]) and _same(np.array(d.end_mm), row["end_mm"])
    assert len(poses) == len(states) == len(SPECIAL)
    assert np.signbit(tp["pose.position.x"][1]) and math.isnan(tp["pose.position.x"][0])


def test_foxglove_s_decoder_reads_the_prediction_topics(tmp_path: Path) -> None:
    """@foxglove/rosmsg2-serialization (what Foxglove itself runs, tests/js/read.mjs) decodes
    every message of the states and tips, the first one to the values of Log.table."""
    from _log_helpers import run_js

    p = tmp_path / "pred.mcap"
    _prediction_log(p)
    log = open_log(p)
    out = run_js("read.mjs", str(p))
    for topic in (topics.TOPIC_STATE, topics.TOPIC_TIP, topics.TOPIC_COMMANDED_TIP):
        js = out["topics"][topic]
        assert js["decode_errors"] == 0 and js["count"] == log.topics()[topic].count > 0
        row = log.table(topic)[0]
        for f in log.layout(topic).fields:
            got = _decoded_leaf(_namespace(js["first"]), f.name)
            want = row[f.name].tolist()
            if f.type == "float64":
                assert _same(np.atleast_1d(np.asarray(got, float)), np.atleast_1d(want)), f.name
            else:
                assert np.array_equal(np.asarray(got, dtype=np.asarray(want).dtype), want), f.name
        if topic != topics.TOPIC_STATE:
            assert js["first"]["frame_id"] == "base"


def _namespace(d: object) -> object:
    """A decoded JSON object as attributes (as mcap-ros2-support gives them)."""
    from types import SimpleNamespace

    if isinstance(d, dict):
        return SimpleNamespace(**{k: _namespace(v) for k, v in d.items()})
    return d


def test_marker_topics_read_as_columns_with_their_names(tmp_path: Path) -> None:
    """Log.table on a JSON marker topic: the fake tracker leaves unseen markers out, the
    stereo tracker gives them as null; both become NaN in the marker's columns."""
    p = tmp_path / "markers.mcap"
    w = LogWriter(p)
    w.register("/markers/measured", "armctl.Markers")
    msgs = [
        {"sample": 0, "t_mono_ns": 5, "source": "stereo", "markers": [
            {"name": "s1_end", "position_mm": [1.0, -0.0, 3.0], "residual_px": 0.25, "seen": True},
            {"name": "tip", "position_mm": None, "residual_px": None, "seen": False}]},
        {"sample": 2, "t_mono_ns": 7, "source": "stereo", "markers": [
            {"name": "tip", "position_mm": [4.0, 5.0, 6.5], "residual_px": 1.5, "seen": True}]},
        {"sample": 3, "t_mono_ns": 9, "source": "stereo", "markers": "not a list"},
    ]  # fmt: skip
    for i, m in enumerate(msgs):
        w.write("/markers/measured", m, 100 + i)
    w.close({"exit_code": "0", "reason": "done"})
    log = open_log(p)
    t = log.table("/markers/measured")
    lay = topics.markers_layout(log)
    assert lay is not None and topics.marker_names(lay) == ["s1_end", "tip"]
    assert lay.strings["source"] == "stereo"
    # a message of the wrong shape is left out and counted
    assert t["sample"].tolist() == [0, 2] and t["log_time_ns"].tolist() == [100, 101]
    assert log.undecoded == 1
    assert _same(t["position_mm"][0], [1.0, -0.0, 3.0, math.nan, math.nan, math.nan])
    assert _same(t["position_mm"][1], [math.nan, math.nan, math.nan, 4.0, 5.0, 6.5])
    assert _same(t["residual_px"][:2], np.array([[0.25, math.nan], [math.nan, 1.5]]))
    # the same columns a binary marker topic would have
    assert t.dtype.names == ("log_time_ns", *(f.name for f in lay.fields))
    assert cdr.parse_msg(lay.name, lay.msg_text).strings == lay.strings
