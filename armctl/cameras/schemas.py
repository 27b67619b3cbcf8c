"""JSON schemas of the camera topics (registered by the camera observer, not by armctl.log).

/camera/<name>/frame    armctl.CameraFrame   every frame the host received (file written or not)
/camera/<name>/clock    armctl.CameraClock   the device -> host clock mapping as it is refined
/camera/trigger         armctl.CameraTrigger one per protocol capture mark: the paired frames
/camera/<name>/preview  foxglove.CompressedImage (downscaled), /camera/<name>/calibration
                        foxglove.CameraCalibration
"""

from __future__ import annotations

from typing import Any

_INT = {"type": "integer"}
_INT_N = {"type": ["integer", "null"]}
_NUM = {"type": "number"}
_STR = {"type": "string"}
_STR_N = {"type": ["string", "null"]}
_T_SOURCE = {
    "type": "string",
    "enum": ["device", "trigger", "receive"],
    "description": "where t_frame_mono_ns comes from: the mapped device timestamp, the host "
    "time of the software trigger, or the host receive time",
}


def _obj(name: str, description: str, props: dict[str, Any]) -> dict[str, Any]:
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "$id": f"https://armctl.invalid/schemas/{name}.json",
        "title": name,
        "description": description,
        "type": "object",
        "properties": props,
        "required": list(props),
        "additionalProperties": False,
    }


CAMERA_FRAME = _obj(
    "armctl.CameraFrame",
    "One camera frame as received by the host. Times are int ns; *_mono_ns on the host "
    "monotonic clock of the run, *_wall_ns epoch. file is relative to the log's folder.",
    {
        "camera": _STR,
        "serial": _STR,
        "frame_index": {**_INT, "description": "0-based count of frames received"},
        "block_id": {**_INT_N, "description": "the device's frame counter (Basler BlockID)"},
        "trigger_id": {**_INT_N, "description": "capture mark this frame answers, if triggered"},
        "label": {**_STR_N, "description": "the capture step's label"},
        "sample": {**_INT_N, "description": "run sample of the capture mark"},
        "t_receive_mono_ns": _INT,
        "t_receive_wall_ns": _INT,
        "t_trigger_mono_ns": {**_INT_N, "description": "host time the software trigger fired"},
        "device_ticks": {**_INT_N, "description": "device timestamp (null: none reported)"},
        "t_device_mono_ns": {**_INT_N, "description": "device_ticks mapped to the host clock"},
        "t_frame_mono_ns": {**_INT, "description": "best estimate of exposure start"},
        "t_frame_wall_ns": _INT,
        "t_source": _T_SOURCE,
        "exposure_us": _NUM,
        "gain_db": _NUM,
        "width": _INT,
        "height": _INT,
        "pixel_format": _STR,
        "file": {**_STR_N, "description": "image file relative to the log; null if dropped"},
        "sha256": _STR_N,
        "file_bytes": _INT_N,
        "dropped": {"type": "boolean", "description": "file not written (writer queue full)"},
    },
)

CAMERA_CLOCK = _obj(
    "armctl.CameraClock",
    "Device clock -> host monotonic mapping: t_host_mono_ns = host0_mono_ns + "
    "slope_ns_per_tick * (ticks - ticks0) + envelope_shift_ns (online least-squares fit).",
    {
        "camera": _STR,
        "serial": _STR,
        "t_mono_ns": _INT,
        "source": {"type": "string", "enum": ["latch", "frame", "none"]},
        "n": _INT,
        "tick_hz": {"type": ["number", "null"]},
        "slope_ns_per_tick": {"type": ["number", "null"]},
        "drift_ppm": {"type": ["number", "null"]},
        "ticks0": _INT_N,
        "host0_mono_ns": _INT_N,
        "envelope_shift_ns": _INT_N,
        "residual_rms_ns": {"type": ["number", "null"]},
        "note": _STR,
    },
)

CAMERA_TRIGGER = _obj(
    "armctl.CameraTrigger",
    "One capture mark and the frame each camera delivered for it (software trigger: the "
    "triggered frame; free run: the frame nearest in time). dt_ns = t_frame - t_mark.",
    {
        "trigger_id": _INT,
        "sample": _INT,
        "label": _STR,
        "t_mark_mono_ns": _INT,
        "mode": {"type": "string", "enum": ["software", "free_run"]},
        "complete": {"type": "boolean"},
        "frames": {
            "type": "array",
            "items": {
                "type": "object",
                "properties": {
                    "camera": _STR,
                    "frame_index": _INT_N,
                    "block_id": _INT_N,
                    "t_frame_mono_ns": _INT_N,
                    "dt_ns": _INT_N,
                    "status": {"type": "string", "enum": ["ok", "late", "missed"]},
                },
                "required": [
                    "camera",
                    "frame_index",
                    "block_id",
                    "t_frame_mono_ns",
                    "dt_ns",
                    "status",
                ],
                "additionalProperties": False,
            },
        },
    },
)
