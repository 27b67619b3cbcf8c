"""Builders for the official Foxglove messages armctl logs, with every field filled.

armctl works in millimetres; Foxglove's 3D panel works in metres. The builders take ``*_mm``
arguments and write metres, so the arm shows at its real size. Times are int nanoseconds
(epoch) and become ``{"sec", "nsec"}``. Rotations are quaternions ``(x, y, z, w)``.
Cheap enough to call every sample; numpy arrays are accepted (numpy is imported only by
the rotation helpers). The rotation math is
:mod:`armctl.geometry` (the prediction messages use the same functions on whole batches).

    pose_in_frame(t_ns, "base", tip_mm)                       # foxglove.PoseInFrame
    frame_transforms(t_ns, chain_transforms(frames_base))     # foxglove.FrameTransforms
    scene_update_line_strip(t_ns, backbone_mm)                # foxglove.SceneUpdate
    log_message(t_ns, "WARNING", "interlock tripped")         # foxglove.Log
"""

from __future__ import annotations

import base64
from collections.abc import Iterable, Sequence
from typing import Any

MM_TO_M = 1e-3
IDENTITY_Q = (0.0, 0.0, 0.0, 1.0)
LOG_LEVELS = {"UNKNOWN": 0, "DEBUG": 1, "INFO": 2, "WARNING": 3, "ERROR": 4, "FATAL": 5}
LINE_STRIP, LINE_LOOP, LINE_LIST = 0, 1, 2
DEFAULT_COLOR = (0.95, 0.55, 0.1, 1.0)


def _aslist(a: Any) -> Any:
    tolist = getattr(a, "tolist", None)
    return tolist() if tolist is not None else a


def timestamp(t_ns: int) -> dict[str, int]:
    """``{"sec", "nsec"}`` of an int-nanosecond time (>= 0)."""
    sec, nsec = divmod(int(t_ns), 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


def duration(d_ns: int) -> dict[str, int]:
    """``{"sec", "nsec"}`` of an int-nanosecond duration (the same split as a timestamp)."""
    return timestamp(d_ns)


def vector3_mm(p_mm: Sequence[float]) -> dict[str, float]:
    p = _aslist(p_mm)
    return {"x": float(p[0]) * MM_TO_M, "y": float(p[1]) * MM_TO_M, "z": float(p[2]) * MM_TO_M}


def quaternion(q: Sequence[float] = IDENTITY_Q) -> dict[str, float]:
    q = _aslist(q)
    return {"x": float(q[0]), "y": float(q[1]), "z": float(q[2]), "w": float(q[3])}


def color(rgba: Sequence[float] = DEFAULT_COLOR) -> dict[str, float]:
    return {"r": float(rgba[0]), "g": float(rgba[1]), "b": float(rgba[2]), "a": float(rgba[3])}


def pose(position_mm: Sequence[float], orientation: Sequence[float] = IDENTITY_Q) -> dict:
    return {"position": vector3_mm(position_mm), "orientation": quaternion(orientation)}


def quaternion_from_matrix(m: Any) -> tuple[float, float, float, float]:
    """Unit quaternion (x, y, z, w) of the rotation part of a 3x3 or 4x4 matrix."""
    import numpy as np  # lazy: numpy (~0.1 s); plain lists need none

    from armctl.geometry import quaternions  # lazy: numpy with the geometry, only for arrays

    x, y, z, w = quaternions(np.asarray(_aslist(m), dtype=float)[None])[0].tolist()
    return (x, y, z, w)


def pose_in_frame(
    t_ns: int,
    frame_id: str,
    position_mm: Sequence[float],
    orientation: Sequence[float] = IDENTITY_Q,
) -> dict[str, Any]:
    """foxglove.PoseInFrame (e.g. the predicted tip in frame "base")."""
    return {
        "timestamp": timestamp(t_ns),
        "frame_id": frame_id,
        "pose": pose(position_mm, orientation),
    }


def poses_in_frame(
    t_ns: int, frame_id: str, positions_mm: Iterable[Sequence[float]]
) -> dict[str, Any]:
    """foxglove.PosesInFrame of positions with identity orientation (e.g. markers)."""
    return {
        "timestamp": timestamp(t_ns),
        "frame_id": frame_id,
        "poses": [pose(p) for p in _aslist(positions_mm)],
    }


def frame_transform(
    t_ns: int,
    parent: str,
    child: str,
    translation_mm: Sequence[float],
    rotation: Sequence[float] = IDENTITY_Q,
) -> dict[str, Any]:
    """foxglove.FrameTransform: the pose of ``child`` in ``parent``."""
    return {
        "timestamp": timestamp(t_ns),
        "parent_frame_id": parent,
        "child_frame_id": child,
        "translation": vector3_mm(translation_mm),
        "rotation": quaternion(rotation),
    }


def frame_transform_from_matrix(t_ns: int, parent: str, child: str, m: Any) -> dict[str, Any]:
    """foxglove.FrameTransform from a 4x4 homogeneous matrix (translation in mm)."""
    r = _aslist(m)
    return frame_transform(
        t_ns, parent, child, (r[0][3], r[1][3], r[2][3]), quaternion_from_matrix(r)
    )


def _relative(a: Any, b: Any) -> list[list[float]]:
    """inv(a) @ b for rigid 4x4 transforms (:func:`armctl.geometry.relative`)."""
    import numpy as np  # lazy: numpy (~0.1 s); plain lists need none

    from armctl.geometry import relative  # lazy: numpy with the geometry, only for arrays

    return relative(np.asarray(a, dtype=float)[None], np.asarray(b, dtype=float)[None])[0].tolist()


def segment_frame_names(n_segments: int) -> list[str]:
    return [f"s{i + 1}_end" for i in range(n_segments)]


def chain_transforms(
    frames_base: Any,
    *,
    base: str = "base",
    names: Sequence[str] | None = None,
) -> list[tuple[str, str, list[list[float]]]]:
    """(parent, child, 4x4 relative matrix) for segment end frames given in the base frame:
    base -> s1_end -> s2_end -> ... (each child expressed in its parent)."""
    frames = _aslist(frames_base)
    names = list(names) if names is not None else segment_frame_names(len(frames))
    out: list[tuple[str, str, list[list[float]]]] = []
    parent, prev = base, None
    for name, f in zip(names, frames, strict=True):
        out.append((parent, name, f if prev is None else _relative(prev, f)))
        parent, prev = name, f
    return out


def frame_transforms(t_ns: int, transforms: Iterable[tuple[str, str, Any]]) -> dict[str, Any]:
    """foxglove.FrameTransforms from (parent, child, 4x4 matrix in mm) triples, e.g. the
    output of :func:`chain_transforms`."""
    return {"transforms": [frame_transform_from_matrix(t_ns, p, c, m) for p, c, m in transforms]}


_PRIMITIVES = ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts", "models")


def _scene_update(
    t_ns: int,
    frame_id: str,
    entity_id: str,
    metadata: dict[str, str] | None,
    **primitives: list[dict[str, Any]],
) -> dict[str, Any]:
    """foxglove.SceneUpdate with one never-expiring entity holding ``primitives`` (lines=...,
    spheres=...; the other primitive lists empty), keys in the schema's order."""
    entity: dict[str, Any] = {
        "timestamp": timestamp(t_ns),
        "frame_id": frame_id,
        "id": entity_id,
        "lifetime": duration(0),
        "frame_locked": False,
        "metadata": [{"key": str(k), "value": str(v)} for k, v in (metadata or {}).items()],
    }
    entity.update((name, primitives.get(name, [])) for name in _PRIMITIVES)
    return {"deletions": [], "entities": [entity]}


def scene_update_line_strip(
    t_ns: int,
    points_mm: Iterable[Sequence[float]],
    *,
    frame_id: str = "base",
    entity_id: str = "backbone",
    rgba: Sequence[float] = DEFAULT_COLOR,
    thickness_mm: float = 4.0,
    metadata: dict[str, str] | None = None,
) -> dict[str, Any]:
    """foxglove.SceneUpdate with one entity holding one LINE_STRIP through ``points_mm``
    (Foxglove's 3D panel draws the arm's backbone with it)."""
    k = MM_TO_M
    pts = [{"x": x * k, "y": y * k, "z": z * k} for x, y, z in _aslist(points_mm)]
    line = {
        "type": LINE_STRIP,
        "pose": pose((0.0, 0.0, 0.0)),
        "thickness": float(thickness_mm) * MM_TO_M,
        "scale_invariant": False,
        "points": pts,
        "color": color(rgba),
        "colors": [],
        "indices": [],
    }
    return _scene_update(t_ns, frame_id, entity_id, metadata, lines=[line])


def log_message(
    t_ns: int,
    level: str | int,
    message: str,
    *,
    name: str = "armctl",
    file: str = "",
    line: int = 0,
) -> dict[str, Any]:
    """foxglove.Log; ``level`` is a name (DEBUG, INFO, WARNING, ERROR, FATAL) or 0..5."""
    lvl = LOG_LEVELS.get(level.upper(), 0) if isinstance(level, str) else int(level)
    return {
        "timestamp": timestamp(t_ns),
        "level": lvl,
        "message": str(message),
        "name": name,
        "file": file,
        "line": int(line),
    }


def compressed_image(t_ns: int, frame_id: str, data: bytes, fmt: str) -> dict[str, Any]:
    """foxglove.CompressedImage (``fmt``: "jpeg", "png", "webp", ...); data base64."""
    return {
        "timestamp": timestamp(t_ns),
        "frame_id": frame_id,
        "data": base64.b64encode(data).decode("ascii"),
        "format": fmt,
    }


def raw_image(
    t_ns: int, frame_id: str, width: int, height: int, encoding: str, step: int, data: bytes
) -> dict[str, Any]:
    """foxglove.RawImage (``encoding`` e.g. "mono8", ``step`` bytes per row); data base64."""
    return {
        "timestamp": timestamp(t_ns),
        "frame_id": frame_id,
        "width": int(width),
        "height": int(height),
        "encoding": encoding,
        "step": int(step),
        "data": base64.b64encode(data).decode("ascii"),
    }


def camera_calibration(
    t_ns: int,
    frame_id: str,
    width: int,
    height: int,
    k: Sequence[float],
    *,
    d: Sequence[float] = (),
    distortion_model: str = "plumb_bob",
    r: Sequence[float] = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0),
    p: Sequence[float] | None = None,
) -> dict[str, Any]:
    """foxglove.CameraCalibration; ``k`` row-major 3x3 intrinsics (pixels); ``p`` defaults to
    [K | 0]."""
    kk = [float(v) for v in _aslist(k)]
    if len(kk) != 9:
        raise ValueError("k must have 9 values (row-major 3x3)")
    pp = (
        [kk[0], kk[1], kk[2], 0.0, kk[3], kk[4], kk[5], 0.0, kk[6], kk[7], kk[8], 0.0]
        if p is None
        else [float(v) for v in _aslist(p)]
    )
    return {
        "timestamp": timestamp(t_ns),
        "frame_id": frame_id,
        "width": int(width),
        "height": int(height),
        "distortion_model": distortion_model,
        "D": [float(v) for v in _aslist(d)],
        "K": kk,
        "R": [float(v) for v in _aslist(r)],
        "P": pp,
    }


def image_annotations(
    t_ns: int,
    circles: Sequence[tuple[float, float, float, Sequence[float]]] = (),
    texts: Sequence[tuple[float, float, str, Sequence[float]]] = (),
) -> dict[str, Any]:
    """foxglove.ImageAnnotations: ``circles`` as (x px, y px, diameter px, rgba outline),
    ``texts`` as (x px, y px, text, rgba colour); no point annotations."""
    ts = timestamp(t_ns)
    clear = color((0.0, 0.0, 0.0, 0.0))
    return {
        "circles": [
            {
                "timestamp": ts,
                "position": {"x": float(x), "y": float(y)},
                "diameter": float(d),
                "thickness": 2.0,
                "fill_color": clear,
                "outline_color": color(c),
            }
            for x, y, d, c in circles
        ],
        "points": [],
        "texts": [
            {
                "timestamp": ts,
                "position": {"x": float(x), "y": float(y)},
                "text": str(s),
                "font_size": 14.0,
                "text_color": color(c),
                "background_color": color((0.0, 0.0, 0.0, 0.5)),
            }
            for x, y, s, c in texts
        ],
    }


def scene_update_spheres(
    t_ns: int,
    points_mm: Iterable[Sequence[float]],
    *,
    frame_id: str = "base",
    entity_id: str = "markers",
    rgba: Sequence[float] = (0.2, 0.8, 0.3, 1.0),
    diameter_mm: float = 6.0,
    labels: Sequence[str] = (),
) -> dict[str, Any]:
    """foxglove.SceneUpdate with one entity of spheres at ``points_mm`` (e.g. the measured
    markers), each labelled by ``labels`` if given."""
    k = MM_TO_M
    pts = [list(p) for p in _aslist(points_mm)]
    d = float(diameter_mm) * k
    spheres = [
        {"pose": pose((x, y, z)), "size": {"x": d, "y": d, "z": d}, "color": color(rgba)}
        for x, y, z in pts
    ]
    texts = [
        {
            "pose": pose((x, y, z + 2 * diameter_mm)),
            "billboard": True,
            "font_size": 12.0,
            "scale_invariant": True,
            "color": color(rgba),
            "text": str(t),
        }
        for (x, y, z), t in zip(pts, labels, strict=False)
    ]
    return _scene_update(t_ns, frame_id, entity_id, None, spheres=spheres, texts=texts)
