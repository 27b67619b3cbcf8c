"""The prediction messages as format-1 logs held them (JSON), for benchmarks that write the
same run in both formats (a ``--before`` tree reads only format 1).

:meth:`armctl.predict.Predictor.encode` gives format 2: ArmStates and tips as CDR, the clip
notes on ``/prediction/event``. Format 1 had every one of them as JSON, the note in the
state's ``error``, and no event topic.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator
from typing import Any

import orjson

from armctl.log import topics as lt

_SOURCE = {v: k for k, v in lt.SOURCE.items()}
#: the prediction topics of a format-1 log and their (JSON) schemas
TOPICS = {
    "/prediction/state": "armctl.ArmState",
    "/prediction/tip": "foxglove.PoseInFrame",
    "/prediction/commanded/tip": "foxglove.PoseInFrame",
    "/prediction/backbone": "foxglove.SceneUpdate",
    "/tf": "foxglove.FrameTransforms",
}


#: the steps predictions were rounded to before issue 20 (armctl.predict.messages names)
OLDER_STEPS = {
    "MM_BITS": 14, "M_BITS": 24, "ANGLE_BITS": 30, "KAPPA_BITS": 40,
    "M_DECIMALS": 7, "BACKBONE_DECIMALS": 6, "QUAT_DECIMALS": 9,
}  # fmt: skip


@contextlib.contextmanager
def older_steps() -> Iterator[None]:
    """Predictions rounded to :data:`OLDER_STEPS` inside the block (a format-1 log as the
    writers before issue 20 held it; a Predictor's /tf and backbone keep the decimals of
    their first call)."""
    from armctl.predict import messages

    was = {k: getattr(messages, k) for k in OLDER_STEPS}
    for k, v in OLDER_STEPS.items():
        setattr(messages, k, v)
    try:
        yield
    finally:
        for k, v in was.items():
            setattr(messages, k, v)


def _num(x: float) -> float | None:
    return None if math.isnan(x) else x


def _r(v: Any, decimals: int) -> Any:
    """Format 1's decimal steps (format 2 rounds to powers of two): 4 decimals for mm, 9
    for rad and quaternions, 12 for curvature, 7 for metres."""
    if isinstance(v, list):
        return [round(x, decimals) for x in v]
    return round(v, decimals)


def _state(d: dict[str, Any], n_seg: int) -> dict[str, Any]:
    out: dict[str, Any] = {
        "sample": d["sample"], "t_mono_ns": d["t_mono_ns"], "source": _SOURCE[d["source"]],
    }  # fmt: skip
    if not d["ok"]:
        why = "pressures unknown" if d["flags"] & lt.STATE_FLAGS["pressure_unknown"] else "failed"
        return {**out, "tip_mm": [None] * 3, "segments": [], "error": why}
    segs = [
        {
            "kappa_per_mm": _r(d["kappa_per_mm"][s], 12),
            "phi_rad": _r(d["phi_rad"][s], 9),
            "theta_rad": _r(d["theta_rad"][s], 9),
            "length_mm": _r(d["length_mm"][s], 4),
            "chamber_lengths_mm": _r(d["chamber_lengths_mm"][3 * s : 3 * s + 3], 4),
            "end_mm": _r(d["end_mm"][3 * s : 3 * s + 3], 4),
        }
        for s in range(n_seg)
    ]
    clipped = d["flags"] & lt.STATE_FLAGS["clipped"]
    return {**out, "tip_mm": [_num(x) for x in _r(d["tip_mm"], 4)], "segments": segs,
            "error": "clipped to the calibrated range" if clipped else None}  # fmt: skip


def _pose(d: dict[str, Any]) -> dict[str, Any]:
    p = {k: round(v, 7) for k, v in d["pose"]["position"].items()}
    q = {k: round(v, 9) for k, v in d["pose"]["orientation"].items()}
    return {
        "timestamp": {"sec": d["timestamp"]["sec"], "nsec": d["timestamp"]["nanosec"]},
        "frame_id": d["frame_id"],
        "pose": {"position": p, "orientation": q},
    }


def as_format1(items: list[tuple[str, bytes, int, Any]], predictor: Any) -> list[tuple]:
    """``Predictor.encode`` items with the binary ones as format-1 JSON (events dropped)."""
    from armctl.log import cdr

    lays = predictor.layouts()
    n_seg = predictor.n_seg
    out = []
    for topic, data, t, pub in items:
        lay = lays.get(topic)
        if lay is None:
            if not topic.endswith("/event"):
                out.append((topic, data, t, pub))
            continue
        d = cdr.as_dicts(lay, lay.unpack(data))[0]
        obj = _state(d, n_seg) if topic == lt.TOPIC_STATE else _pose(d)
        out.append((topic, orjson.dumps(obj), t, pub))
    return out
