"""Format-1 (JSON) per-sample topics read as columns: odd rows are left out and counted, or
read as documented (null and NaN -> NaN, absent defaults), the same as the per-message
checks of armctl.log.shapes."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from armctl.log.reader import open_log
from armctl.log.topics import STATE_FLAGS, marker_names, markers_layout
from armctl.log.writer import LogWriter

NAN = math.nan


def _log(tmp_path: Path, topic: str, schema: str, msgs: list[Any]) -> Path:
    path = tmp_path / "odd.mcap"
    w = LogWriter(path)
    w.register(topic, schema)
    for i, m in enumerate(msgs):
        w.write(topic, m, 1000 + i)
    w.close()
    return path


def _table(path: Path, topic: str) -> tuple[np.ndarray, int]:
    log = open_log(path)
    before = log.undecoded
    t = log.table(topic)
    return t, log.undecoded - before


def test_measured_pressures_odd_rows(tmp_path: Path) -> None:
    good = {"sample": 0, "t_mono_ns": 10, "kpa": [1.5, None], "lateness_ns": 5}
    msgs = [
        {**good, "faults": ["ch2:stuck"], "retries": 70000, "confirmed": False},
        {"sample": 1, "t_mono_ns": 11, "kpa": [NAN, 2]},  # NaN is written as null; defaults
        {"sample": 2, "kpa": [1.0, 2.0]},  # no t_mono_ns
        {**good, "kpa": [1.0]},  # wrong length
        {**good, "kpa": ["1.0", 2.0]},  # text is not a number
        {**good, "kpa": [True, 2.0]},  # nor is a boolean
        {**good, "kpa": [1e301, 2.0]},  # out of range
        {**good, "sample": -1},
        {**good, "sample": True},
        {**good, "retries": -1},
        {**good, "faults": 3},  # not a list of names
        [1, 2],  # not an object
        {**good, "sample": 3, "kpa": [0, -2]},
    ]
    path = _log(tmp_path, "/pressure/measured", "armctl.PressureMeasured", msgs)
    t, bad = _table(path, "/pressure/measured")
    assert bad == 10
    assert t["sample"].tolist() == [0, 1, 3]
    assert t["log_time_ns"].tolist() == [1000, 1001, 1012]
    assert t["t_mono_ns"].tolist() == [10, 11, 10]
    np.testing.assert_array_equal(t["kpa"], [[1.5, NAN], [NAN, 2.0], [0.0, -2.0]])
    assert t["channel_faults"].tolist() == [[0, 0x02], [0, 0], [0, 0]]
    assert t["retries"].tolist() == [0xFFFF, 0, 0]
    assert t["confirmed"].tolist() == [False, True, True]
    assert t["lateness_ns"].tolist() == [5, 0, 5]


def test_commanded_pressures_default_step(tmp_path: Path) -> None:
    msgs = [
        {"sample": 0, "t_mono_ns": 1, "kpa": [1.0, 2.0, 3.0]},
        {"sample": 1, "t_mono_ns": 2, "kpa": [1.0, 2.0, 3.0], "step_index": 4},
        {"sample": 2, "t_mono_ns": 3, "kpa": [1.0, 2.0, 3.0], "step_index": 1.5},
        {"sample": 3, "t_mono_ns": 4, "kpa": None},
    ]
    path = _log(tmp_path, "/pressure/command", "armctl.PressureCommand", msgs)
    t, bad = _table(path, "/pressure/command")
    assert bad == 2
    assert t["step_index"].tolist() == [0, 4]
    assert t["kpa"].shape == (2, 3)


def _segment(k: float) -> dict[str, Any]:
    return {
        "kappa_per_mm": k,
        "phi_rad": 0.5,
        "theta_rad": 0.25,
        "length_mm": 80.0,
        "chamber_lengths_mm": [79.0, 80.0, 81.0],
        "end_mm": [1.0, 2.0, 3.0 + k],
    }


def test_states_odd_rows(tmp_path: Path) -> None:
    base = {"t_mono_ns": 5, "source": "measured", "tip_mm": [1.0, 2.0, 3.0]}
    no_kappa = _segment(0.0)
    del no_kappa["kappa_per_mm"]
    no_end = _segment(0.0)
    del no_end["end_mm"]
    msgs = [
        {**base, "sample": 0, "segments": [_segment(0.1), _segment(0.2)], "error": "clipped x"},
        {**base, "sample": 1, "tip_mm": [1.0, None, 3.0], "error": "pressures unknown"},
        {**base, "sample": 2, "tip_mm": [None, None, None], "segments": "not looked at"},
        {**base, "sample": 3, "segments": []},  # a tip alone: segment columns NaN
        {**base, "sample": 4, "segments": [no_kappa, _segment(0.2)], "source": "commanded"},
        {**base, "sample": 5, "segments": [_segment(0.1)]},  # one segment of two
        {**base, "sample": 6, "segments": [no_end, _segment(0.2)]},
        {**base, "sample": 7, "segments": [1, _segment(0.2)]},
        {**base, "sample": 8, "source": "other"},
        {"sample": 9, "source": "measured"},  # no tip
        {**base, "sample": 10, "tip_mm": [1.0, 2.0]},
        {**base, "sample": 11, "segments": [_segment(0.1), {**_segment(0.2), "phi_rad": "x"}]},
    ]
    path = _log(tmp_path, "/prediction/state", "armctl.ArmState", msgs)
    t, bad = _table(path, "/prediction/state")
    assert bad == 7
    assert t["sample"].tolist() == [0, 1, 2, 3, 4]
    assert t["source"].tolist() == [1, 1, 1, 1, 2]
    assert t["ok"].tolist() == [True, False, False, True, True]
    fl = STATE_FLAGS
    assert t["flags"].tolist() == [fl["clipped"], fl["pressure_unknown"], fl["failed"], 0, 0]
    np.testing.assert_array_equal(t["tip_mm"][1:3], np.full((2, 3), NAN))
    np.testing.assert_array_equal(t["tip_mm"][[0, 3, 4]], [[1.0, 2.0, 3.0]] * 3)
    np.testing.assert_array_equal(
        t["kappa_per_mm"], [[0.1, 0.2], [NAN] * 2, [NAN] * 2, [NAN] * 2, [NAN, 0.2]]
    )
    assert t["phi_rad"][0].tolist() == [0.5, 0.5]
    assert t["chamber_lengths_mm"][0].tolist() == [79.0, 80.0, 81.0] * 2
    assert t["end_mm"][0].tolist() == [1.0, 2.0, 3.1, 1.0, 2.0, 3.2]
    assert np.isnan(t["end_mm"][1:4]).all() and not np.isnan(t["end_mm"][4]).any()


def test_tips_odd_rows(tmp_path: Path) -> None:
    def pose(**kw: Any) -> dict[str, Any]:
        p = {
            "timestamp": {"sec": 7, "nsec": 8},
            "frame_id": "base",
            "pose": {
                "position": {"x": 0.1, "y": 0.2, "z": 0.3},
                "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1},
            },
        }
        p.update(kw)
        return p

    msgs = [
        pose(),
        pose(pose={"position": {"x": 0.1, "y": None, "z": 0.3}, "orientation": {"w": 1.0}}),
        pose(timestamp={"sec": 7, "nsec": -1}),
        pose(pose={"position": {"x": 0.1}}),  # no orientation
        pose(pose={"position": {"x": "0.1"}, "orientation": {}}),
        pose(timestamp=None),
    ]
    path = _log(tmp_path, "/prediction/tip", "foxglove.PoseInFrame", msgs)
    t, bad = _table(path, "/prediction/tip")
    assert bad == 4
    assert t["timestamp.sec"].tolist() == [7, 7] and t["timestamp.nanosec"].tolist() == [8, 8]
    np.testing.assert_array_equal(t["pose.position.y"], [0.2, NAN])
    np.testing.assert_array_equal(t["pose.orientation.x"], [0.0, NAN])
    assert t["pose.orientation.w"].tolist() == [1.0, 1.0]


def test_markers_odd_rows(tmp_path: Path) -> None:
    def mk(sample: int, *markers: Any, **kw: Any) -> dict[str, Any]:
        return {"sample": sample, "t_mono_ns": 3, "source": "t", "markers": list(markers), **kw}

    msgs = [
        mk(0, {"name": "a", "position_mm": [1, 2, 3], "residual_px": 0.5}),
        mk(1, {"name": "b", "position_mm": [4, 5, None]}, {"name": "a", "position_mm": None}),
        mk(2, {"position_mm": [1, 2, 3]}),  # no name
        mk(3, {"name": "a", "position_mm": [1, 2]}),
        mk(4, markers="x"),
        mk(5, "not an object"),
        mk(6, markers=None),  # none seen
        mk(7, {"name": "a", "position_mm": [1, 2, 3], "residual_px": "big"}),
    ]
    path = _log(tmp_path, "/markers/measured", "armctl.Markers", msgs)
    t, bad = _table(path, "/markers/measured")
    assert marker_names(markers_layout(open_log(path))) == ["a", "b"]
    assert bad == 4
    assert t["sample"].tolist() == [0, 1, 6, 7]
    np.testing.assert_array_equal(
        t["position_mm"],
        [[1, 2, 3, NAN, NAN, NAN], [NAN, NAN, NAN, 4, 5, NAN], [NAN] * 6, [1, 2, 3, NAN, NAN, NAN]],
    )
    np.testing.assert_array_equal(t["residual_px"], [[0.5, NAN], [NAN] * 2, [NAN] * 2, [NAN] * 2])
