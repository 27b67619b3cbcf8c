"""The per-sample topics of a format-2 log, each defined once as a fixed-size CDR layout.

Each function returns the :class:`~armctl.log.cdr.Layout` of one message type for a given
rig or arm (fixed arrays are sized by it: ``float64[6] kpa`` for six chambers), so a run's
schemas are generated from its rig and every message of a topic has the same length. The
writer registers the layout's ``ros2msg`` text as the schema (encoding ``ros2msg``, message
encoding ``cdr``), the reader maps the records onto the layout's dtype. docs/log-format.md
describes every field; this module is the definition.

Flags that were strings in format 1 are bit masks here:

* ``channel_faults`` (one ``uint8`` per chamber): :data:`FAULT_BITS`;
* ``ArmState.source``: :data:`SOURCE`; ``ArmState.flags``: :data:`STATE_FLAGS`.

Where a ROS 2 / Foxglove type exists it is used under its well-known name (the tips are
``foxglove_msgs/msg/PoseInFrame``, with ``builtin_interfaces/Time`` and ``geometry_msgs``
nested), so Foxglove's 3D and plot panels recognise the topic.

:func:`format1_table` gives the same columns from a format-1 log's JSON messages.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

import numpy as np

from armctl.log import shapes
from armctl.log.cdr import Field, Layout
from armctl.log.columns import table_dtype

#: ``channel_faults`` bits (the board's channel flags, armctl.wire.protocol CF_*)
FAULT_BITS: dict[str, int] = {"overpressure": 0x01, "stuck": 0x02, "no_supply": 0x04, "other": 0x40}

TOPIC_COMMAND = "/pressure/command"
TOPIC_MEASURED = "/pressure/measured"
TOPIC_STATE = "/prediction/state"
TOPIC_TIP = "/prediction/tip"
TOPIC_COMMANDED_TIP = "/prediction/commanded/tip"
TOPIC_MARKERS = "/markers/measured"

#: ``ArmState.source``: which pressures the state was predicted from
SOURCE: dict[str, int] = {"measured": 1, "commanded": 2}
#: ``ArmState.flags`` bits (the text behind them is on ``/prediction/event``)
STATE_FLAGS: dict[str, int] = {"clipped": 0x01, "pressure_unknown": 0x02, "failed": 0x04}


def pressure_command(n_channels: int) -> Layout:
    return Layout(
        "armctl/msg/PressureCommand",
        (
            Field("sample", "uint64", doc="sample index from the run's start"),
            Field("t_mono_ns", "int64", doc="host monotonic time of the sample, ns"),
            Field("step_index", "int32", doc="protocol step; -1 for the final safe-state zeros"),
            Field("kpa", "float64", n_channels, "commanded, kPa, chambers segment-major"),
        ),
        doc="Pressures commanded at one sample.",
    )


def pressure_measured(n_channels: int) -> Layout:
    return Layout(
        "armctl/msg/PressureMeasured",
        (
            Field("sample", "uint64", doc="sample index from the run's start"),
            Field("t_mono_ns", "int64", doc="host monotonic time of the reading, ns"),
            Field("lateness_ns", "int64", doc="sample start after its deadline, ns"),
            Field("kpa", "float64", n_channels, "measured, kPa; NaN when not reported"),
            Field(
                "channel_faults",
                "uint8",
                n_channels,
                "bits: 1 overpressure, 2 stuck, 4 no supply, 64 other (see /run/event)",
            ),
            Field("retries", "uint16", doc="retries this exchange needed (serial link)"),
            Field("confirmed", "bool", doc="false: no valid reply in time; kpa unknown"),
        ),
        doc="Pressures measured at one sample.",
    )


# -- the ROS 2 / Foxglove types, under their well-known names --------------------------
TIME = Layout(
    "builtin_interfaces/msg/Time", (Field("sec", "int32"), Field("nanosec", "uint32"))
)
POINT = Layout(
    "geometry_msgs/msg/Point", tuple(Field(c, "float64") for c in "xyz")
)
QUATERNION = Layout(
    "geometry_msgs/msg/Quaternion", tuple(Field(c, "float64") for c in "xyzw")
)
POSE = Layout(
    "geometry_msgs/msg/Pose", (Field("position", POINT), Field("orientation", QUATERNION))
)


def pose_in_frame(frame_id: str = "base") -> Layout:
    """``foxglove_msgs/msg/PoseInFrame`` (metres), ``frame_id`` the same in every message of
    the topic (so that the messages keep one length)."""
    return Layout(
        "foxglove_msgs/msg/PoseInFrame",
        (
            Field("timestamp", TIME, doc="timestamp of pose"),
            Field("frame_id", "string", doc="frame of reference", value=frame_id),
            Field("pose", POSE, doc="pose in 3D space, m"),
        ),
        doc="A timestamped pose for an object or reference frame in 3D space",
    )


def arm_state(n_segments: int, n_chambers: int) -> Layout:
    """``armctl/msg/ArmState``: the PCC state of an arm of ``n_segments`` segments and
    ``n_chambers`` chambers predicted from one source's pressures at one sample; NaN
    everywhere but the ids when ``ok`` is false."""
    ns = n_segments
    return Layout(
        "armctl/msg/ArmState",
        (
            Field("sample", "uint64", doc="sample index from the run's start"),
            Field("t_mono_ns", "int64", doc="host monotonic time of the sample, ns"),
            Field("source", "uint8", doc="pressures predicted from: 1 measured, 2 commanded"),
            Field("ok", "bool", doc="false: no prediction (flags say why)"),
            Field(
                "flags",
                "uint8",
                doc="bits: 1 clipped to the calibrated range, 2 pressures unknown, "
                "4 kinematics failed (text on /prediction/event)",
            ),
            Field("tip_mm", "float64", 3, "predicted tip, mm, base frame"),
            Field("kappa_per_mm", "float64", ns, "curvature per segment, 1/mm"),
            Field("phi_rad", "float64", ns, "bending plane per segment, rad"),
            Field("theta_rad", "float64", ns, "bending angle per segment, rad"),
            Field("length_mm", "float64", ns, "backbone length per segment, mm"),
            Field("chamber_lengths_mm", "float64", n_chambers, "per chamber, mm"),
            Field("end_mm", "float64", 3 * ns, "segment end markers (x, y, z per segment), mm"),
        ),
        doc="The arm's predicted state at one sample.",
    )


def markers(names: list[str], source: str) -> Layout:
    """``armctl/msg/Markers``: the positions of the tracker's markers ``names`` (the same in
    every message of the topic, as is ``source``), NaN for a marker not seen."""
    k = len(names)
    if not k or any("," in n or not n for n in names):
        raise ValueError("marker names must be non-empty and free of commas")
    return Layout(
        "armctl/msg/Markers",
        (
            Field("sample", "uint64", doc="run sample the positions belong to"),
            Field("t_mono_ns", "int64", doc="host monotonic time of the measurement, ns"),
            Field("source", "string", doc="the tracker", value=source),
            Field("names", "string", doc="the markers, comma-separated", value=",".join(names)),
            Field("position_mm", "float64", 3 * k, "x, y, z per marker, mm; NaN: not seen"),
            Field("residual_px", "float64", k, "reprojection residual per marker, px; NaN: none"),
        ),
        doc="Marker positions measured at one sample (tracker or cameras).",
    )


def marker_names(layout: Layout) -> list[str]:
    """The marker names of an ``armctl/msg/Markers`` layout (the order of its columns)."""
    return layout.strings["names"].split(",")


#: ``CameraFrame.t_source``: where ``t_frame_mono_ns`` comes from
FRAME_TIME_SOURCE: dict[str, int] = {"device": 1, "trigger": 2, "receive": 3}


def camera_frame(camera: str, serial: str, pixel_format: str, file_pattern: str) -> Layout:
    """``armctl/msg/CameraFrame``: one frame a camera delivered to the host (its image file
    written or dropped). The text that is the same for every frame of the camera is fixed
    (``file_pattern``: the image file relative to the log's folder, ``{frame_index:06d}``
    standing for the frame's index); -1 in an id or time means "none"."""
    return Layout(
        "armctl/msg/CameraFrame",
        (
            Field("camera", "string", doc="the camera's name", value=camera),
            Field("serial", "string", doc="the camera's serial number", value=serial),
            Field("pixel_format", "string", doc="of the image file", value=pixel_format),
            Field(
                "file_pattern",
                "string",
                doc="image file relative to the log: {frame_index:06d} = this frame's index",
                value=file_pattern,
            ),
            Field("frame_index", "uint64", doc="0-based count of frames received"),
            Field("block_id", "int64", doc="the device's frame counter; -1: none"),
            Field("trigger_id", "int64", doc="capture mark answered (/camera/trigger); -1: none"),
            Field("sample", "int64", doc="run sample of the capture mark; -1: none"),
            Field("t_receive_mono_ns", "int64", doc="host monotonic time received, ns"),
            Field("t_receive_wall_ns", "int64", doc="the same, epoch ns"),
            Field("t_trigger_mono_ns", "int64", doc="software trigger fired, ns; -1: none"),
            Field("device_ticks", "int64", doc="device timestamp; -1: none reported"),
            Field("t_device_mono_ns", "int64", doc="device_ticks on the host clock; -1: none"),
            Field("t_frame_mono_ns", "int64", doc="best estimate of exposure start, ns"),
            Field("t_frame_wall_ns", "int64", doc="the same, epoch ns"),
            Field("t_source", "uint8", doc="t_frame from: 1 device clock, 2 trigger, 3 receipt"),
            Field("dropped", "bool", doc="file not written (writer queue full)"),
            Field("width", "uint32", doc="image width, px"),
            Field("height", "uint32", doc="image height, px"),
            Field("exposure_us", "float64", doc="exposure time in effect, us"),
            Field("gain_db", "float64", doc="gain in effect, dB"),
            Field("file_bytes", "uint64", doc="image file size; 0 when dropped"),
            Field("sha256", "uint8", 32, "SHA-256 of the image file; zeros when dropped"),
        ),
        doc="One camera frame as received by the host.",
    )


def fault_masks(faults: Iterable[str], n_channels: int) -> list[int]:
    """Per-channel ``channel_faults`` from fault names like ``ch3:stuck`` (1-based); a name
    that is not ``chN:<known kind>`` sets the ``other`` bit of channel N (or of every channel
    when it names none)."""
    out = [0] * n_channels
    for f in faults:
        ch, _, kind = str(f).partition(":")
        bit = FAULT_BITS.get(kind, FAULT_BITS["other"])
        if ch.startswith("ch") and ch[2:].isdigit() and 1 <= int(ch[2:]) <= n_channels:
            out[int(ch[2:]) - 1] |= bit
        else:
            out = [m | FAULT_BITS["other"] for m in out]
    return out


def fault_names(masks: Iterable[int]) -> list[str]:
    """The inverse of :func:`fault_masks` (``other`` bits as ``chN:other``)."""
    return [
        f"ch{i + 1}:{kind}"
        for i, m in enumerate(masks)
        for kind, bit in FAULT_BITS.items()
        if int(m) & bit
    ]


# -- format 1: the same columns from JSON messages (the one general orjson path) ----------
def _format1_rows(objs: list, layout: Layout, n: int, measured: bool) -> list[tuple]:
    rows = []
    for o in objs:
        try:
            s, t, kpa = shapes.sample_row(o, "kpa", n)
            if measured:
                extra: tuple = (
                    shapes.integer(o.get("lateness_ns", 0), "lateness_ns"),
                    fault_masks(o.get("faults") or [], n),
                    min(shapes.integer(o.get("retries", 0), "retries", 0), 0xFFFF),
                    bool(o.get("confirmed", True)),
                )
            else:
                extra = (shapes.integer(o.get("step_index", 0), "step_index"),)
        except (shapes.BadShape, TypeError):
            continue
        rows.append((s, t, kpa, *extra))
    return rows


def _format1_state(o: Any, n_seg: int) -> dict[str, Any]:
    """The columns of one format-1 ``armctl.ArmState`` (BadShape when it has another
    shape). A state without its prediction (null tip) has ``ok`` false; one without its
    segments has NaN in their columns."""
    o = shapes.mapping(o, "ArmState")
    source = SOURCE.get(o.get("source"))  # type: ignore[arg-type]
    if source is None:
        raise shapes.BadShape("source is neither measured nor commanded")
    err = o.get("error")
    err = err if isinstance(err, str) else ""
    row: dict[str, Any] = {
        "sample": shapes.integer(o.get("sample"), "sample", 0),
        "t_mono_ns": shapes.integer(o.get("t_mono_ns", 0), "t_mono_ns"),
        "source": source,
    }
    tip = shapes.vector(o.get("tip_mm"), 3, "tip_mm")
    segs = o.get("segments")
    if any(math.isnan(v) for v in tip):
        row["ok"] = False
        unknown = "unknown" in err
        row["flags"] = STATE_FLAGS["pressure_unknown" if unknown else "failed"]
        return row
    row.update(ok=True, flags=STATE_FLAGS["clipped"] if err.startswith("clipped") else 0)
    row["tip_mm"] = tip
    if not isinstance(segs, list) or not segs:  # a tip alone (older writers): segments NaN
        return row
    if len(segs) != n_seg:
        raise shapes.BadShape(f"segments is not a list of {n_seg}")
    cols: dict[str, list[float]] = {k: [] for k in _SEGMENT_KEYS}
    for seg in segs:
        seg = shapes.mapping(seg, "segment")
        for key, width in _SEGMENT_KEYS.items():
            v = shapes.vector(seg.get(key) if width > 1 else [seg.get(key)], width, key)
            cols[key].extend(v)
    row.update(cols)
    return row


_SEGMENT_KEYS = {  # a format-1 segment's keys -> ArmState columns of that name, their width
    "kappa_per_mm": 1,
    "phi_rad": 1,
    "theta_rad": 1,
    "length_mm": 1,
    "chamber_lengths_mm": 3,
    "end_mm": 3,
}


def _format1_pose(o: Any, n_seg: int) -> dict[str, Any]:
    """The columns of one format-1 ``foxglove.PoseInFrame``."""
    o = shapes.mapping(o, "PoseInFrame")
    ts = shapes.mapping(o.get("timestamp"), "timestamp")
    pose = shapes.mapping(o.get("pose"), "pose")
    pos = shapes.mapping(pose.get("position"), "position")
    rot = shapes.mapping(pose.get("orientation"), "orientation")
    row: dict[str, Any] = {
        "timestamp.sec": shapes.integer(ts.get("sec"), "sec"),
        "timestamp.nanosec": shapes.integer(ts.get("nsec"), "nsec", 0),
    }
    for k, v in zip("xyz", shapes.vector([pos.get(k) for k in "xyz"], 3, "position"), strict=True):
        row[f"pose.position.{k}"] = v
    for k, v in zip(
        "xyzw", shapes.vector([rot.get(k) for k in "xyzw"], 4, "orientation"), strict=True
    ):
        row[f"pose.orientation.{k}"] = v
    return row


def _state_segments(objs: list[Any]) -> int:
    """The segment count of format-1 ArmStates (the first with segments; 1 if none has)."""
    for o in objs:
        if isinstance(o, dict) and isinstance(o.get("segments"), list) and o["segments"]:
            return len(o["segments"])
    return 1


def format1_table(log: object, topic: str, schema_name: str):  # noqa: ANN201 - ndarray | None
    """The columns of a format-1 (JSON) per-sample topic (pressures, states, tips), as
    :meth:`Log.table` gives a binary one; None for any other JSON topic. Messages of the
    wrong shape are left out (counted in the log's ``undecoded``)."""
    if schema_name in ("armctl.ArmState", "foxglove.PoseInFrame"):
        return _format1_dicts(log, topic, schema_name)
    if schema_name == "armctl.Markers":
        return _format1_markers(log, topic)
    measured = schema_name == "armctl.PressureMeasured"
    if schema_name not in ("armctl.PressureCommand", "armctl.PressureMeasured"):
        return None
    times, objs = log.read_json([topic])[topic]  # type: ignore[attr-defined]
    first = next((o for o in objs if isinstance(o, dict) and isinstance(o.get("kpa"), list)), None)
    n = len(first["kpa"]) if first is not None else 0
    layout = (pressure_measured if measured else pressure_command)(max(n, 1))
    keep_t = []
    rows = []
    for t, o in zip(times, objs, strict=True):
        got = _format1_rows([o], layout, n, measured)
        if got:
            keep_t.append(t)
            rows.append(got[0])
    log.undecoded += len(objs) - len(rows)  # type: ignore[attr-defined]
    out = np.zeros(len(rows), dtype=table_dtype(layout))
    if not rows:
        return out
    out["log_time_ns"] = keep_t
    out["sample"] = [r[0] for r in rows]
    out["t_mono_ns"] = [r[1] for r in rows]
    out["kpa"] = np.array([r[2] for r in rows], dtype=float).reshape(len(rows), -1)
    if measured:
        out["lateness_ns"] = [r[3] for r in rows]
        masks = np.array([r[4] for r in rows], dtype=np.uint8)
        out["channel_faults"] = masks.reshape(len(rows), -1)
        out["retries"] = [r[5] for r in rows]
        out["confirmed"] = [r[6] for r in rows]
    else:
        out["step_index"] = [r[3] for r in rows]
    return out


def _format1_dicts(log: object, topic: str, schema_name: str):  # noqa: ANN201 - ndarray
    """:func:`format1_table` of the states and tips: each message to a row of columns
    (absent columns NaN: a state without its prediction)."""
    times, objs = log.read_json([topic])[topic]  # type: ignore[attr-defined]
    state = schema_name == "armctl.ArmState"
    n_seg = _state_segments(objs) if state else 1
    layout = arm_state(n_seg, 3 * n_seg) if state else pose_in_frame()
    convert = _format1_state if state else _format1_pose
    keep_t, rows = [], []
    for t, o in zip(times, objs, strict=True):
        try:
            rows.append(convert(o, n_seg))
        except (shapes.BadShape, TypeError, ValueError):
            continue
        keep_t.append(t)
    log.undecoded += len(objs) - len(rows)  # type: ignore[attr-defined]
    out = np.zeros(len(rows), dtype=table_dtype(layout))
    out["log_time_ns"] = keep_t
    for f in layout.fields:
        if not rows:
            break
        gap = [math.nan] * f.count if f.count else math.nan  # a state without its prediction
        out[f.name] = np.array([r.get(f.name, gap) for r in rows])
    return out


def markers_layout(log: Any, topic: str = TOPIC_MARKERS) -> Layout | None:
    """The layout of a log's marker topic, whose :func:`marker_names` name the columns of
    ``log.table(topic)``: format 2's as stored, format 1's from its JSON messages; None
    when the log has no such topic."""
    lay = log.layout(topic)
    if lay is not None or topic not in log.topics():
        return lay
    return format1_markers_layout(log.read_json([topic])[topic][1])


def format1_markers_layout(objs: list[Any]) -> Layout:
    """The ``armctl/msg/Markers`` layout of format-1 (JSON) marker messages: every name
    any message gives, in order of first appearance, and the first message's source."""
    names: dict[str, None] = {}
    source = ""
    for o in objs:
        if isinstance(o, dict) and isinstance(o.get("markers"), list):
            source = source or str(o.get("source") or "")
            for m in o["markers"]:
                if isinstance(m, dict) and isinstance(m.get("name"), str) and m["name"]:
                    names.setdefault(m["name"].replace(",", "_"), None)
    return markers(list(names) or ["none"], source)


def _format1_markers(log: object, topic: str):  # noqa: ANN201 - ndarray
    """:func:`format1_table` of ``armctl.Markers``: a marker a message leaves out (or gives
    as null) is NaN in that row."""
    times, objs = log.read_json([topic])[topic]  # type: ignore[attr-defined]
    layout = format1_markers_layout(objs)
    at = {n: i for i, n in enumerate(marker_names(layout))}
    k = len(at)
    keep_t, ids, pos, res = [], [], [], []
    for t, o in zip(times, objs, strict=True):
        try:
            o = shapes.mapping(o, "Markers")
            s = shapes.integer(o.get("sample"), "sample", 0)
            tm = shapes.integer(o.get("t_mono_ns", 0), "t_mono_ns")
            p = np.full((k, 3), np.nan)
            r = np.full(k, np.nan)
            for m in o.get("markers") or []:
                m = shapes.mapping(m, "marker")
                i = at[str(m.get("name")).replace(",", "_")]
                if m.get("position_mm") is not None:
                    p[i] = shapes.vector(m["position_mm"], 3, "position_mm")
                if isinstance(m.get("residual_px"), (int, float)):
                    r[i] = float(m["residual_px"])
        except (shapes.BadShape, KeyError, TypeError, ValueError):
            continue
        keep_t.append(t)
        ids.append((s, tm))
        pos.append(p.reshape(-1))
        res.append(r)
    log.undecoded += len(objs) - len(keep_t)  # type: ignore[attr-defined]
    out = np.zeros(len(keep_t), dtype=table_dtype(layout))
    if keep_t:
        out["log_time_ns"] = keep_t
        out["sample"] = [i[0] for i in ids]
        out["t_mono_ns"] = [i[1] for i in ids]
        out["position_mm"] = np.array(pos)
        out["residual_px"] = np.array(res)
    return out
