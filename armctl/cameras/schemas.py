"""JSON schemas of the camera topics (registered by the camera observer, not by armctl.log).

/camera/<name>/frame    armctl/msg/CameraFrame (binary: armctl.log.topics.camera_frame) every
                        frame the host received (file written or not)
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
