"""Foxglove builders produce messages valid against the official schemas, in metres."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from _log_helpers import run_js, validation_errors

from armctl.log import foxglove as fx
from armctl.log.schemas import FOXGLOVE_NAMES, FOXGLOVE_SCHEMAS, SCHEMAS

DATA = Path(__file__).resolve().parents[1] / "armctl" / "data" / "foxglove"
T = 1_800_000_000_123_456_789


def test_schema_files_are_the_official_ones_verbatim():
    official = run_js("foxglove_schemas.mjs", *FOXGLOVE_NAMES)
    for name in FOXGLOVE_NAMES:
        ours = json.loads((DATA / f"{name}.json").read_text())
        assert ours == official["schemas"][name], name
        assert FOXGLOVE_SCHEMAS[f"foxglove.{name}"] == ours
    doc = (Path(__file__).resolve().parents[1] / "docs" / "log-format.md").read_text()
    assert f"@foxglove/schemas {official['version']}" in doc


def _check(name: str, msg: dict) -> None:
    errs = validation_errors(SCHEMAS[name], msg)
    assert not errs, errs[:5]
    # "every field filled": every property the schema lists is present, recursively
    _all_fields(SCHEMAS[name], msg, name)


def _all_fields(schema: dict, obj: object, where: str) -> None:
    if schema.get("type") == "object" and "properties" in schema:
        assert isinstance(obj, dict), where
        missing = set(schema["properties"]) - set(obj)
        assert not missing, f"{where}: missing {sorted(missing)}"
        for k, sub in schema["properties"].items():
            _all_fields(sub, obj[k], f"{where}.{k}")
    elif schema.get("type") == "array" and isinstance(schema.get("items"), dict):
        for i, item in enumerate(obj):  # type: ignore[arg-type]
            _all_fields(schema["items"], item, f"{where}[{i}]")


def test_timestamp():
    assert fx.timestamp(T) == {"sec": 1_800_000_000, "nsec": 123_456_789}
    assert fx.timestamp(0) == {"sec": 0, "nsec": 0}


def test_pose_in_frame_is_valid_and_in_metres():
    m = fx.pose_in_frame(T, "base", np.array([12.0, -3.0, 290.0]))
    _check("foxglove.PoseInFrame", m)
    assert m["pose"]["position"] == pytest.approx({"x": 0.012, "y": -0.003, "z": 0.29})
    assert m["pose"]["orientation"] == {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}
    _check("foxglove.PosesInFrame", fx.poses_in_frame(T, "base", [(1, 2, 3), (4, 5, 6)]))


def test_scene_update_line_strip_is_valid():
    pts = np.array([[0.0, 0.0, z] for z in range(0, 300, 10)])
    m = fx.scene_update_line_strip(T, pts, metadata={"source": "measured"})
    _check("foxglove.SceneUpdate", m)
    (entity,) = m["entities"]
    (line,) = entity["lines"]
    assert line["type"] == fx.LINE_STRIP == 0
    assert len(line["points"]) == len(pts)
    assert line["points"][-1]["z"] == pytest.approx(0.29)
    assert entity["frame_id"] == "base" and entity["id"] == "backbone"
    assert entity["metadata"] == [{"key": "source", "value": "measured"}]


def _rot(axis: str, a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    r = {
        "x": [[1, 0, 0], [0, c, -s], [0, s, c]],
        "y": [[c, 0, s], [0, 1, 0], [-s, 0, c]],
        "z": [[c, -s, 0], [s, c, 0], [0, 0, 1]],
    }[axis]
    return np.array(r, dtype=float)


def _quat_to_matrix(q: tuple[float, float, float, float]) -> np.ndarray:
    x, y, z, w = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


@pytest.mark.parametrize(
    "angles",
    [
        (0.0, 0.0, 0.0),
        (0.3, -1.2, 2.0),
        (math.pi, 0.1, 0.0),
        (0.0, math.pi, 0.5),
        (1.0, 1.0, math.pi),
    ],
)
def test_quaternion_from_matrix_round_trips(angles):
    r = _rot("z", angles[0]) @ _rot("y", angles[1]) @ _rot("x", angles[2])
    q = fx.quaternion_from_matrix(r)
    assert math.isclose(sum(v * v for v in q), 1.0, rel_tol=1e-12)
    assert np.allclose(_quat_to_matrix(q), r, atol=1e-12)


def test_frame_transforms_chain_recomposes_the_base_frames():
    f1 = np.eye(4)
    f1[:3, :3] = _rot("y", 0.4) @ _rot("z", 0.7)
    f1[:3, 3] = [20.0, -5.0, 140.0]
    f2 = np.eye(4)
    f2[:3, :3] = _rot("x", -0.3) @ f1[:3, :3]
    f2[:3, 3] = [35.0, 10.0, 270.0]
    chain = fx.chain_transforms(np.stack([f1, f2]))
    assert [(p, c) for p, c, _ in chain] == [("base", "s1_end"), ("s1_end", "s2_end")]
    composed = np.array(chain[0][2]) @ np.array(chain[1][2])
    assert np.allclose(composed, f2, atol=1e-9)
    m = fx.frame_transforms(T, chain)
    _check("foxglove.FrameTransforms", m)
    first = m["transforms"][0]
    assert first["translation"] == pytest.approx({"x": 0.02, "y": -0.005, "z": 0.14})
    assert np.allclose(
        _quat_to_matrix(tuple(first["rotation"][k] for k in "xyzw")), f1[:3, :3], atol=1e-12
    )
    _check("foxglove.FrameTransform", first)


def test_log_message_levels():
    m = fx.log_message(T, "warning", "interlock tripped on s1c2", file="engine.py", line=10)
    _check("foxglove.Log", m)
    assert m["level"] == 3
    assert fx.log_message(T, 4, "x")["level"] == 4
    assert fx.log_message(T, "bogus", "x")["level"] == 0


def test_image_and_calibration_builders():
    ci = fx.compressed_image(T, "cam0", b"\xff\xd8jpeg", "jpeg")
    _check("foxglove.CompressedImage", ci)
    ri = fx.raw_image(T, "cam0", 4, 2, "mono8", 4, bytes(8))
    _check("foxglove.RawImage", ri)
    cal = fx.camera_calibration(
        T, "cam0", 1600, 1200, [1000, 0, 800, 0, 1000, 600, 0, 0, 1], d=[0.1, 0.0, 0.0, 0.0, 0.0]
    )
    _check("foxglove.CameraCalibration", cal)
    assert cal["P"][:3] == [1000.0, 0.0, 800.0] and len(cal["P"]) == 12
    with pytest.raises(ValueError):
        fx.camera_calibration(T, "cam0", 1, 1, [1, 2, 3])


def test_an_incomplete_message_is_rejected_by_the_official_schema():
    m = fx.pose_in_frame(T, "base", (0, 0, 0))
    del m["pose"]["orientation"]
    assert validation_errors(SCHEMAS["foxglove.PoseInFrame"], m)
    s = fx.scene_update_line_strip(T, [(0, 0, 0), (0, 0, 1)])
    del s["entities"][0]["lines"][0]["indices"]
    assert validation_errors(SCHEMAS["foxglove.SceneUpdate"], s)
