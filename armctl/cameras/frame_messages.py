"""The ``/camera/<name>/frame`` messages: written as fixed-size CDR records, read from both
log formats.

Format 2 logs hold ``armctl/msg/CameraFrame`` records (:func:`armctl.log.topics.camera_frame`):
the image file is not a string per message but the topic's fixed ``file_pattern`` with the
frame's index filled in, the SHA-256 32 bytes, "none" -1. Format 1 logs hold JSON
``armctl.CameraFrame`` messages (the same fields with ``file``, ``label`` and the SHA-256 as
text, null for "none"). :func:`read_frames` gives the same :class:`FrameInfo` rows from
either.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from armctl.log.cdr import Layout
from armctl.log.topics import FRAME_TIME_SOURCE

_NONE = -1
_TIME_SOURCE_NAME = {v: k for k, v in FRAME_TIME_SOURCE.items()}


def frame_record(layout: Layout, meta: dict[str, Any]) -> bytes:
    """One ``armctl/msg/CameraFrame`` message of ``layout`` from the observer's frame dict
    (the format-1 fields, one per numeric field of the layout: None is -1 for an id or time,
    0 for a size; ``t_source`` by name; ``sha256`` hex or None). The dict's ``file`` and
    ``label`` stay out: the layout's pattern and the trigger stand for them."""
    a = layout.empty(1)
    for f in layout.fields:
        v = meta[f.name]
        if f.name == "t_source":
            v = FRAME_TIME_SOURCE[v]
        elif f.name == "sha256":
            v = np.frombuffer(bytes.fromhex(v), dtype=np.uint8) if v else 0
        elif v is None:
            v = _NONE if str(f.type).startswith("int") else 0
        a[f.name] = v
    return a.tobytes()


@dataclass(frozen=True)
class FrameInfo:
    """What a reader of a run needs of one frame (either log format)."""

    frame_index: int
    trigger_id: int | None
    label: str | None  # the capture step's (format 2: from /camera/trigger by trigger_id)
    sample: int | None
    t_frame_mono_ns: int
    t_source: str  # device | trigger | receive
    width: int
    height: int
    file: str | None  # relative to the log's folder; None when not written
    sha256: str | None  # hex
    file_bytes: int | None
    dropped: bool


def read_frames(log: Any, camera: str) -> list[FrameInfo]:
    """The frames of ``/camera/<camera>/frame`` (:class:`armctl.log.reader.Log`), in log
    order, from a format-2 table or format-1 JSON messages."""
    topic = f"/camera/{camera}/frame"
    lay = log.layout(topic)
    if lay is None:
        return [_from_json(o) for _, _, o in log.iter_messages([topic]) if isinstance(o, dict)]
    t = log.table(topic)
    labels = {}
    if "/camera/trigger" in log.topics():
        for _, _, o in log.iter_messages(["/camera/trigger"]):
            if isinstance(o, dict) and isinstance(o.get("trigger_id"), int):
                labels[o["trigger_id"]] = o.get("label")
    pattern = lay.strings["file_pattern"]
    out = []
    for r in t:
        dropped = bool(r["dropped"])
        idx = int(r["frame_index"])

        def opt(k: str, row: Any = r) -> int | None:
            v = int(row[k])
            return None if v == _NONE else v

        trigger = opt("trigger_id")
        out.append(
            FrameInfo(
                idx,
                trigger,
                None if trigger is None else labels.get(trigger),
                opt("sample"),
                int(r["t_frame_mono_ns"]),
                _TIME_SOURCE_NAME.get(int(r["t_source"]), "receive"),
                int(r["width"]),
                int(r["height"]),
                None if dropped else pattern.format(frame_index=idx),
                None if dropped else bytes(r["sha256"]).hex(),
                None if dropped else int(r["file_bytes"]),
                dropped,
            )
        )
    return out


def _from_json(o: dict[str, Any]) -> FrameInfo:
    return FrameInfo(
        int(o.get("frame_index", 0)),
        o.get("trigger_id"),
        o.get("label"),
        o.get("sample"),
        int(o.get("t_frame_mono_ns", 0)),
        str(o.get("t_source", "receive")),
        int(o.get("width", 0)),
        int(o.get("height", 0)),
        o.get("file") or None,
        o.get("sha256"),
        o.get("file_bytes"),
        bool(o.get("dropped", False)),
    )
