"""/markers/measured and /camera/<name>/frame as binary topics (log format 2): what the
trackers and the camera observer write decodes with mcap-ros2-support and with Foxglove's
decoder (tests/js/read.mjs) to the values Log.table gives, NaN and -0.0 included; the frame
readers give the same rows from both log formats."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from _analysis_helpers import synthetic_log
from _log_helpers import run_js
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from armctl.analysis.markers import import_markers
from armctl.cameras.frame_messages import FrameInfo, frame_record, read_frames
from armctl.errors import InputError
from armctl.log import topics
from armctl.log.reader import open_log
from armctl.log.writer import LogWriter
from armctl.vision.track import TrackResult, markers_record

NAMES = ["base", "s1_end", "tip"]
PATTERN = "cameras/left/left-{frame_index:06d}.png"
SHA = "ab" * 32
NAN3 = [math.nan] * 3


def _same(a: object, b: object) -> bool:
    """Equal as the bytes of the doubles (NaN and -0.0 included)."""
    x, y = np.asarray(a, "<f8").ravel(), np.asarray(b, "<f8").ravel()
    return x.shape == y.shape and np.array_equal(x.view("<u8"), y.view("<u8"))


def _frame(i: int, **kw: object) -> dict:
    """An observer frame dict (the format-1 fields) for frame ``i``."""
    d = {
        "camera": "left", "serial": "FAKE-0000", "frame_index": i, "block_id": 100 + i,
        "trigger_id": i // 2 if i % 2 == 0 else None, "label": f"pose {i // 2}" if i % 2 == 0
        else None, "sample": 10 * i if i % 2 == 0 else None, "t_receive_mono_ns": 5_000 + i,
        "t_receive_wall_ns": 1_800_000_000_000_000_000 + i, "t_trigger_mono_ns": None,
        "device_ticks": 2**40 + i, "t_device_mono_ns": 4_000 + i, "t_frame_mono_ns": 4_000 + i,
        "t_frame_wall_ns": 1_799_999_999_999_999_000 + i, "t_source": "device",
        "exposure_us": 10000.0, "gain_db": -0.0, "width": 400, "height": 300,
        "pixel_format": "Mono8", "file": PATTERN.format(frame_index=i), "sha256": SHA,
        "file_bytes": 1234 + i, "dropped": False,
    }  # fmt: skip
    d.update(kw)
    return d


FRAMES = [
    _frame(0),
    _frame(1, t_source="receive", device_ticks=None, t_device_mono_ns=None, block_id=None),
    _frame(2, dropped=True, file=None, sha256=None, file_bytes=None, t_source="trigger",
           t_trigger_mono_ns=3_990),
]  # fmt: skip
TRIGGERS = [{"trigger_id": 0, "label": "pose 0"}, {"trigger_id": 1, "label": "pose 1"}]


def _track_results() -> list[TrackResult]:
    pos = np.array([[0.0, -0.0, 0.0], [1.5, 2.5, 90.0], [3.0, -4.0, 190.25]])
    res = np.array([0.125, 0.5, 1.25])
    hidden = pos.copy()
    hidden[2] = math.nan  # the tip not seen
    return [
        TrackResult(NAMES, hidden, res, []),  # the first (the one JS prints) holds a NaN
        TrackResult(NAMES, pos, res, []),
        TrackResult(NAMES, np.full((3, 3), math.nan), np.full(3, math.nan), []),
    ]


def _binary_log(path: Path) -> None:
    w = LogWriter(path)
    mk = topics.markers(NAMES, "stereo")
    fr = topics.camera_frame("left", "FAKE-0000", "Mono8", PATTERN)
    w.register_layout(topics.TOPIC_MARKERS, mk)
    w.register_layout("/camera/left/frame", fr)
    w.register("/camera/trigger", "armctl.CameraTrigger", schema={"type": "object"})
    for i, r in enumerate(_track_results()):
        w.write_encoded(topics.TOPIC_MARKERS, markers_record(mk, i, 1000 + i, r), 100 + i)
    for i, f in enumerate(FRAMES):
        w.write_encoded("/camera/left/frame", frame_record(fr, f), 200 + i)
    for t in TRIGGERS:
        w.write("/camera/trigger", t, 300)
    w.close({"exit_code": "0", "reason": "done"})


def _leaf(msg: object, name: str) -> object:
    v = getattr(msg, name)
    return list(v) if isinstance(v, bytes) else v


def test_markers_and_frames_decode_independently_to_the_tables_values(tmp_path: Path) -> None:
    p = tmp_path / "f2.mcap"
    _binary_log(p)
    log = open_log(p)
    wanted = [topics.TOPIC_MARKERS, "/camera/left/frame"]
    with open(p, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        decoded: dict[str, list] = {}
        for _s, ch, _m, d in reader.iter_decoded_messages(topics=wanted):
            decoded.setdefault(ch.topic, []).append(d)
    for topic in wanted:
        lay, table = log.layout(topic), log.table(topic)
        assert lay is not None and len(table) == len(decoded[topic]) == 3, topic
        for row, d in zip(table, decoded[topic], strict=True):
            for fld in lay.fields:
                if fld.type == "float64":
                    assert _same(_leaf(d, fld.name), row[fld.name]), (topic, fld.name)
                else:
                    assert np.array_equal(np.asarray(_leaf(d, fld.name)), row[fld.name])
            for name, value in lay.strings.items():
                assert getattr(d, name) == value
    # what the tracker measured, NaN where not seen (the residual too)
    mk = log.table(topics.TOPIC_MARKERS)
    assert topics.marker_names(topics.markers_layout(log)) == NAMES
    for row, r in zip(mk, _track_results(), strict=True):
        assert _same(row["position_mm"], r.position_mm)
        seen = np.isfinite(r.position_mm).all(axis=1)
        assert _same(row["residual_px"], np.where(seen, r.residual_px, math.nan))
    assert np.signbit(mk["position_mm"][1, 1])  # -0.0 kept
    # what the camera observer knew, "none" as -1, the SHA-256 as its 32 bytes
    fr = log.table("/camera/left/frame")
    assert fr["block_id"].tolist() == [100, -1, 102]
    assert fr["trigger_id"].tolist() == [0, -1, 1] and fr["sample"].tolist() == [0, -1, 20]
    assert fr["t_source"].tolist() == [topics.FRAME_TIME_SOURCE[k] for k in
                                       ("device", "receive", "trigger")]  # fmt: skip
    assert bytes(fr["sha256"][0]).hex() == SHA and not fr["sha256"][2].any()
    assert fr["dropped"].tolist() == [False, False, True] and fr["file_bytes"][2] == 0
    assert int(fr["device_ticks"][0]) == 2**40 and np.signbit(fr["gain_db"][0])


def test_foxglove_s_decoder_reads_markers_and_frames(tmp_path: Path) -> None:
    p = tmp_path / "f2.mcap"
    _binary_log(p)
    log = open_log(p)
    out = run_js("read.mjs", str(p))
    for topic in (topics.TOPIC_MARKERS, "/camera/left/frame"):
        js = out["topics"][topic]
        assert js["decode_errors"] == 0 and js["count"] == 3, topic
        row = log.table(topic)[0]
        for fld in log.layout(topic).fields:
            got, want = js["first"][fld.name], row[fld.name]
            if fld.type == "float64":  # NaN arrives as a string; JSON has no -0.0
                got = [float(v) for v in np.atleast_1d(got)]
                assert np.array_equal(got, np.atleast_1d(want), equal_nan=True), fld.name
            else:
                assert np.array_equal(np.asarray(got, dtype=np.asarray(want).dtype), want)
    assert out["topics"][topics.TOPIC_MARKERS]["first"]["names"] == "base,s1_end,tip"
    assert out["topics"]["/camera/left/frame"]["first"]["file_pattern"] == PATTERN


def _want(f: dict) -> FrameInfo:
    return FrameInfo(
        f["frame_index"], f["trigger_id"], f["label"], f["sample"], f["t_frame_mono_ns"],
        f["t_source"], f["width"], f["height"], f["file"], f["sha256"], f["file_bytes"],
        f["dropped"],
    )  # fmt: skip


def test_read_frames_gives_the_same_rows_from_both_formats(tmp_path: Path) -> None:
    p2, p1 = tmp_path / "f2.mcap", tmp_path / "f1.mcap"
    _binary_log(p2)
    w = LogWriter(p1)  # format 1: the JSON frame messages an older armctl wrote
    w.register("/camera/left/frame", "armctl.CameraFrame", schema={"type": "object"})
    for i, f in enumerate(FRAMES):
        w.write("/camera/left/frame", f, 200 + i)
    w.close({"exit_code": "0", "reason": "done"})
    want = [_want(f) for f in FRAMES]
    assert open_log(p1).format == 1 and open_log(p2).format == 2
    assert read_frames(open_log(p1), "left") == want
    assert read_frames(open_log(p2), "left") == want
    assert want[0].file == "cameras/left/left-000000.png" and want[2].file is None


def test_import_markers_writes_the_binary_topic_in_the_csv_s_order(tmp_path: Path) -> None:
    log = tmp_path / "run.mcap"
    synthetic_log(log, n_samples=50, rate_hz=100.0)
    csv = tmp_path / "m.csv"
    csv.write_text("time_s,marker,x_mm,y_mm,z_mm\n0.0,tip,1,2,3\n0.0,s1_end,4,5,6\n"
                   "0.1,s1_end,7,8,-0.0\n0.2,tip,,,\n")  # fmt: skip
    out = tmp_path / "with.mcap"
    import_markers(log, csv, out, align_to="start")
    got = open_log(out)
    lay = got.layout(topics.TOPIC_MARKERS)
    assert lay is not None and topics.marker_names(lay) == ["tip", "s1_end"]
    assert lay.strings["source"] == "csv" and got.format == 2
    t = got.table(topics.TOPIC_MARKERS)
    assert t["sample"].tolist() == [0, 10, 20]
    assert _same(t["position_mm"], [[1, 2, 3, 4, 5, 6], [*NAN3, 7, 8, -0.0], [*NAN3, *NAN3]])
    assert np.isnan(t["residual_px"]).all()  # a CSV has no residual
    csv.write_text("time_s,marker,x_mm,y_mm,z_mm\n0.0,tip,1,2,3\n0.0,\"s1,end\",4,5,6\n")
    with pytest.raises(InputError, match="comma") as e:
        import_markers(log, csv, tmp_path / "bad.mcap", align_to="start")
    assert (e.value.line, e.value.field) == (3, "marker")
    assert not (tmp_path / "bad.mcap").exists()
