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
from itertools import repeat
from typing import Any

import numpy as np

from armctl.log import json_columns
from armctl.log.cdr import Field, Layout
from armctl.log.columns import table_dtype
from armctl.log.json_reads import no_gc

#: a field's doc naming what its elements are, for a reader that names them (the export's
#: columns: ``s1_end_x_mm``, ``s1_kappa_per_mm``; not per chamber, however many there are)
PER_SEGMENT = "per segment"
PER_SEGMENT_XYZ = "x, y, z per segment"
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
            Field("end_mm", "float64", 3 * ns, f"segment end markers ({PER_SEGMENT_XYZ}), mm"),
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
# Each field of every message becomes one numpy column (armctl.log.json_columns), with a mask
# of the messages where it has the documented shape; a message failing any field is left out.
def _format1_keep(log: Any, layout: Layout, times: list[int], cols: dict, ok: np.ndarray):  # noqa: ANN202 - ndarray
    """The table of the kept rows (``ok``) of ``cols``; the others counted as undecoded."""
    kept = int(ok.sum())
    log.undecoded += len(ok) - kept
    every = kept == len(ok)  # the usual case: no row to leave out, no copy to make

    def rows(col: Any) -> np.ndarray:
        return np.asarray(col) if every else np.asarray(col)[ok]

    out = np.zeros(kept, dtype=table_dtype(layout))
    out["log_time_ns"] = rows(np.asarray(times, dtype=np.int64))
    for name, col in cols.items():
        out[name] = rows(col).reshape(out[name].shape)
    return out


def _format1_pressures(log: Any, topic: str, measured: bool):  # noqa: ANN202 - ndarray
    times, objs = log.read_json([topic])[topic]
    objs, ok = json_columns.dicts(objs)
    first = next((o["kpa"] for o in objs if isinstance(o.get("kpa"), list)), None)
    n = len(first) if first is not None else 0
    layout = (pressure_measured if measured else pressure_command)(max(n, 1))
    cols: dict[str, Any] = {}
    checks = [
        ("sample", json_columns.integers(json_columns.column(objs, "sample"), 0)),
        ("t_mono_ns", json_columns.integers(json_columns.column(objs, "t_mono_ns"))),
        ("kpa", json_columns.vectors(json_columns.column(objs, "kpa"), n)),
    ]
    if measured:
        checks += [
            ("lateness_ns", json_columns.integers(json_columns.column(objs, "lateness_ns", 0))),
            ("retries", json_columns.integers(json_columns.column(objs, "retries", 0), 0)),
        ]
    else:
        checks.append(
            ("step_index", json_columns.integers(json_columns.column(objs, "step_index", 0)))
        )
    for name, (col, good) in checks:
        cols[name] = col
        ok &= good
    if n == 0:  # no message has pressures
        ok[:] = False
    if measured:
        cols["retries"] = np.minimum(cols["retries"], 0xFFFF)
        masks = np.zeros((len(objs), n), np.uint8)
        for i in [i for i, o in enumerate(objs) if o.get("faults")]:
            try:
                masks[i] = fault_masks(objs[i]["faults"], n)
            except (TypeError, ValueError):
                ok[i] = False
        cols["channel_faults"] = masks
        cols["confirmed"] = [bool(o.get("confirmed", True)) for o in objs]
    return _format1_keep(log, layout, times, cols, ok)


def _sources(vals: list[Any]) -> np.ndarray:
    """``ArmState.source`` codes of format-1 source names, 0 for anything else."""
    try:
        return np.array(list(map(SOURCE.get, vals, repeat(0, len(vals)))), np.uint8)
    except TypeError:  # an unhashable value (a list, an object)
        return np.array([SOURCE.get(v, 0) if type(v) is str else 0 for v in vals], np.uint8)


def _format1_states(log: Any, topic: str):  # noqa: ANN202 - ndarray
    """A state without its prediction (a null in its tip) has ``ok`` false and NaN columns;
    one with a tip but no segments has NaN segment columns; one whose segments are not
    ``n_seg`` of the documented shape is left out."""
    times, objs = log.read_json([topic])[topic]
    objs, ok = json_columns.dicts(objs)
    n_seg = _state_segments(objs)
    # kept with the log: its docs name the export's columns (armctl.export.tables)
    layout = log.format1_layouts[topic] = arm_state(n_seg, 3 * n_seg)
    n = len(objs)
    got = json_columns.columns(objs, _STATE_KEYS)
    source = _sources(got["source"])
    sample, ok_s = json_columns.integers(got["sample"], 0)
    t_mono, ok_t = json_columns.integers(got["t_mono_ns"])
    tip, ok_tip = json_columns.vectors(got["tip_mm"], 3)
    ok &= (source > 0) & ok_s & ok_t & ok_tip
    pred = ~np.isnan(tip).any(axis=1)
    tip[~pred] = np.nan
    errs = got["error"]
    said = [i for i, e in enumerate(errs) if e and type(e) is str]  # most states: None
    clipped, unknown = np.zeros(n, bool), np.zeros(n, bool)
    clipped[said] = [errs[i].startswith("clipped") for i in said]
    unknown[said] = ["unknown" in errs[i] for i in said]
    flags = np.where(
        pred,
        np.where(clipped, STATE_FLAGS["clipped"], 0),
        np.where(unknown, STATE_FLAGS["pressure_unknown"], STATE_FLAGS["failed"]),
    )
    cols: dict[str, Any] = {
        "sample": sample,
        "t_mono_ns": t_mono,
        "source": source,
        "ok": pred,
        "flags": flags,
        "tip_mm": tip,
    }
    want = pred & ok
    segs = got["segments"]
    full = np.array(
        [i for i, s, w in zip(range(n), segs, want, strict=True) if w and type(s) is list and s],
        dtype=np.intp,
    )
    right = np.fromiter((len(segs[i]) == n_seg for i in full), bool, len(full))
    ok[full[~right]] = False
    full = full[right]
    flat, seg_ok = json_columns.dicts([s for i in full for s in segs[i]])
    per_key = json_columns.columns(flat, dict.fromkeys(_SEGMENT_KEYS))
    for key, width in _SEGMENT_KEYS.items():
        vals = per_key[key]
        conv, good = json_columns.numbers(vals) if width == 1 else json_columns.vectors(vals, width)
        seg_ok &= good
        col = np.full((n, n_seg * width), np.nan)
        col[full] = conv.reshape(len(full), n_seg * width)
        cols[key] = col
    ok[full] &= seg_ok.reshape(len(full), n_seg).all(axis=1)
    return _format1_keep(log, layout, times, cols, ok)


_STATE_KEYS = {  # a format-1 ArmState's keys -> their value when absent
    "sample": None,
    "t_mono_ns": 0,
    "source": None,
    "tip_mm": None,
    "error": None,
    "segments": None,
}
_SEGMENT_KEYS = {  # a format-1 segment's keys -> ArmState columns of that name, their width
    "kappa_per_mm": 1,
    "phi_rad": 1,
    "theta_rad": 1,
    "length_mm": 1,
    "chamber_lengths_mm": 3,
    "end_mm": 3,
}


def _format1_poses(log: Any, topic: str):  # noqa: ANN202 - ndarray
    """``foxglove.PoseInFrame`` (a null coordinate is NaN)."""
    times, objs = log.read_json([topic])[topic]
    objs, ok = json_columns.dicts(objs)
    ts, ok_ts = json_columns.dicts(json_columns.column(objs, "timestamp"))
    pose, ok_pose = json_columns.dicts(json_columns.column(objs, "pose"))
    pos, ok_pos = json_columns.dicts(json_columns.column(pose, "position"))
    rot, ok_rot = json_columns.dicts(json_columns.column(pose, "orientation"))
    ok &= ok_ts & ok_pose & ok_pos & ok_rot
    checks = {
        "timestamp.sec": json_columns.integers(json_columns.column(ts, "sec")),
        "timestamp.nanosec": json_columns.integers(json_columns.column(ts, "nsec"), 0),
    }
    for k in "xyz":
        checks[f"pose.position.{k}"] = json_columns.numbers([p.get(k) for p in pos])
    for k in "xyzw":
        checks[f"pose.orientation.{k}"] = json_columns.numbers([r.get(k) for r in rot])
    for _, good in checks.values():
        ok &= good
    cols = {name: col for name, (col, _) in checks.items()}
    return _format1_keep(log, pose_in_frame(), times, cols, ok)


def _state_segments(objs: list[Any]) -> int:
    """The segment count of format-1 ArmStates (the first with segments; 1 if none has)."""
    for o in objs:
        if isinstance(o, dict) and isinstance(o.get("segments"), list) and o["segments"]:
            return len(o["segments"])
    return 1


def format1_table(log: object, topic: str, schema_name: str):  # noqa: ANN201 - ndarray | None
    """The columns of a format-1 (JSON) per-sample topic (pressures, states, tips, markers),
    as :meth:`Log.table` gives a binary one; None for any other JSON topic. Messages of the
    wrong shape are left out (counted in the log's ``undecoded``). Without cyclic garbage
    collection: the decoded messages are freed before it resumes, so it never walks them."""
    with no_gc():
        return _format1_columns(log, topic, schema_name)


def _format1_columns(log: object, topic: str, schema_name: str):  # noqa: ANN202 - ndarray | None
    if schema_name == "armctl.ArmState":
        return _format1_states(log, topic)
    if schema_name == "foxglove.PoseInFrame":
        return _format1_poses(log, topic)
    if schema_name == "armctl.Markers":
        return _format1_markers(log, topic)
    if schema_name in ("armctl.PressureCommand", "armctl.PressureMeasured"):
        return _format1_pressures(log, topic, schema_name == "armctl.PressureMeasured")
    return None


def markers_layout(log: Any, topic: str = TOPIC_MARKERS) -> Layout | None:
    """The layout of a log's marker topic, whose :func:`marker_names` name the columns of
    ``log.table(topic)``: format 2's as stored, format 1's from its JSON messages; None
    when the log has no such topic."""
    lay = log.layout(topic) or log.format1_layouts.get(topic)  # the table's, once read
    if lay is not None or topic not in log.topics():
        return lay
    with no_gc():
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


_NO_POSITION = [None, None, None]  # a marker given without a position: NaN, not refused


def _residual(v: Any) -> float | None:
    """A marker's ``residual_px``: NaN when it is not a number, None (the message is left
    out) when it does not fit a float."""
    if not isinstance(v, (int, float)):
        return math.nan
    try:
        return float(v)
    except OverflowError:
        return None


def _format1_markers(log: Any, topic: str):  # noqa: ANN202 - ndarray
    """:func:`format1_table` of ``armctl.Markers``: a marker a message leaves out (or gives
    as null) is NaN in that row; a message with a marker of the wrong shape or no name is
    left out."""
    times, objs = log.read_json([topic])[topic]
    objs, ok = json_columns.dicts(objs)
    layout = log.format1_layouts[topic] = format1_markers_layout(objs)
    at = {name: i for i, name in enumerate(marker_names(layout))}
    n, k = len(objs), len(at)
    sample, ok_s = json_columns.integers(json_columns.column(objs, "sample"), 0)
    t_mono, ok_t = json_columns.integers(json_columns.column(objs, "t_mono_ns", 0))
    lists = [o.get("markers") or [] for o in objs]
    ok &= ok_s & ok_t & np.fromiter((type(m) is list for m in lists), bool, n)
    lists = [m if type(m) is list else [] for m in lists]
    owner = np.fromiter((i for i, ms in enumerate(lists) for _ in ms), np.intp)
    flat, good = json_columns.dicts([m for ms in lists for m in ms])
    slot = np.fromiter(
        (at.get(str(m.get("name")).replace(",", "_"), -1) for m in flat), np.intp, len(flat)
    )
    given = json_columns.column(flat, "position_mm")
    has_pos = np.fromiter((p is not None for p in given), bool, len(flat))
    pos, ok_p = json_columns.vectors([_NO_POSITION if p is None else p for p in given], 3)
    got = [_residual(m.get("residual_px")) for m in flat]
    res = np.array([math.nan if r is None else r for r in got], dtype=float)
    good &= (slot >= 0) & ok_p & np.fromiter((r is not None for r in got), bool, len(got))
    ok[owner[~good]] = False
    position = np.full((n, k, 3), np.nan)
    residual = np.full((n, k), np.nan)
    put = good & has_pos  # in message order: a repeated name keeps its last value
    position[owner[put], slot[put]] = pos[put]
    put = good & ~np.isnan(res)
    residual[owner[put], slot[put]] = res[put]
    cols = {"sample": sample, "t_mono_ns": t_mono, "position_mm": position, "residual_px": residual}
    return _format1_keep(log, layout, times, cols, ok)
