"""JSON schemas of every message armctl logs.

``SCHEMAS`` maps a schema name to its JSON Schema (a dict):

* ``armctl.*``: armctl's own messages (JSON Schema draft 2020-12). Units are in the field
  names (``kpa``, ``tip_mm``, ``t_mono_ns``); unknown values (a pressure the board did not
  report) are ``null``.
* ``foxglove.*``: the official Foxglove schemas, stored verbatim in
  ``armctl/data/foxglove/<Name>.json`` (from the npm package ``@foxglove/schemas``; the version
  is recorded in docs/log-format.md). Foxglove recognises them by exact name. Their lengths
  are metres, not millimetres: build them with :mod:`armctl.log.foxglove`.

Other areas may register schemas of their own with ``LogWriter.register(topic, name, schema)``.
"""

from __future__ import annotations

import json
from importlib import resources
from typing import Any

DRAFT = "https://json-schema.org/draft/2020-12/schema"

FOXGLOVE_NAMES = (
    "PoseInFrame",
    "PosesInFrame",
    "SceneUpdate",
    "FrameTransforms",
    "FrameTransform",
    "Log",
    "CompressedImage",
    "RawImage",
    "CameraCalibration",
    "ImageAnnotations",
)

_INT = {"type": "integer"}
_UINT = {"type": "integer", "minimum": 0}
_NUM = {"type": "number"}
_STR = {"type": "string"}
_VEC3 = {"type": "array", "items": _NUM, "minItems": 3, "maxItems": 3}
_VEC3_OR_NULL = {
    "type": "array",
    "items": {"type": ["number", "null"]},
    "minItems": 3,
    "maxItems": 3,
}
_TAGS = {"type": "object", "description": "free-form tags (level_kpa, repetition, sweep, ...)"}


def _obj(
    name: str,
    description: str,
    properties: dict[str, Any],
    required: list[str] | None = None,
    *,
    additional: bool = False,
) -> dict[str, Any]:
    return {
        "$schema": DRAFT,
        "$id": f"https://armctl.invalid/schemas/{name}.json",
        "title": name,
        "description": description,
        "type": "object",
        "properties": properties,
        "required": list(properties) if required is None else required,
        "additionalProperties": additional,
    }


_SEGMENT_STATE = {
    "type": "object",
    "properties": {
        "kappa_per_mm": _NUM,
        "phi_rad": _NUM,
        "theta_rad": _NUM,
        "length_mm": _NUM,
        "chamber_lengths_mm": _VEC3,
        "end_mm": _VEC3,
    },
    "required": [
        "kappa_per_mm",
        "phi_rad",
        "theta_rad",
        "length_mm",
        "chamber_lengths_mm",
        "end_mm",
    ],
    "additionalProperties": False,
}

ARMCTL_SCHEMAS: dict[str, dict[str, Any]] = {
    "armctl.PressureCommand": _obj(
        "armctl.PressureCommand",
        "Pressures commanded at one sample, kPa, chambers segment-major (s1c1, s1c2, ...).",
        {
            "sample": _UINT,
            "t_mono_ns": _INT,
            "step_index": _INT,
            "kpa": {"type": "array", "items": _NUM},
        },
    ),
    "armctl.PressureMeasured": _obj(
        "armctl.PressureMeasured",
        "Pressures measured at one sample, kPa (null when the backend did not report one).",
        {
            "sample": _UINT,
            "t_mono_ns": _INT,
            "kpa": {"type": "array", "items": {"type": ["number", "null"]}},
            "lateness_ns": _INT,
            "faults": {"type": "array", "items": _STR},
            "retries": _UINT,
            "confirmed": {
                "type": "boolean",
                "description": "false: no valid reply in time (serial link); kpa unknown",
            },
        },
        required=["sample", "t_mono_ns", "kpa", "lateness_ns", "faults", "retries"],
    ),
    "armctl.ProtocolStep": _obj(
        "armctl.ProtocolStep",
        "A protocol step starts at this sample and lasts n_samples.",
        {
            "step_index": _INT,
            "kind": _STR,
            "label": _STR,
            "sample": _UINT,
            "n_samples": _UINT,
            "tags": _TAGS,
        },
    ),
    "armctl.Capture": _obj(
        "armctl.Capture",
        "A capture mark: a measurement (and camera frames) are taken at this sample.",
        {
            "sample": _UINT,
            "t_mono_ns": _INT,
            "step_index": _INT,
            "label": _STR,
            "tags": _TAGS,
        },
    ),
    "armctl.ArmState": _obj(
        "armctl.ArmState",
        "Predicted arm state (PCC kinematics) from measured or commanded pressures, mm/rad.",
        {
            "sample": _UINT,
            "t_mono_ns": _INT,
            "source": {"enum": ["measured", "commanded"]},
            "tip_mm": _VEC3_OR_NULL,
            "segments": {"type": "array", "items": _SEGMENT_STATE},
            "error": {"type": ["string", "null"]},
        },
        required=["sample", "source", "tip_mm", "segments"],
    ),
    "armctl.Markers": _obj(
        "armctl.Markers",
        "Marker positions (tracker or camera), mm in the arm base frame.",
        {
            "sample": _UINT,
            "t_mono_ns": _INT,
            "source": _STR,
            "markers": {
                "type": "array",
                "items": {
                    "type": "object",
                    "properties": {
                        "name": _STR,
                        "position_mm": _VEC3_OR_NULL,
                        "residual_px": {"type": ["number", "null"]},
                        "seen": {"type": "boolean"},
                    },
                    "required": ["name", "position_mm"],
                    "additionalProperties": False,
                },
            },
        },
    ),
    "armctl.ControlTarget": _obj(
        "armctl.ControlTarget",
        "A closed-loop tip target (goto or path waypoint) and the open-loop start from IK.",
        {
            "t_mono_ns": _INT,
            "sample": {"type": ["integer", "null"]},
            "target_mm": _VEC3,
            "aim_mm": _VEC3,
            "tolerance_mm": _NUM,
            "max_iterations": _UINT,
            "start_kpa": {"type": "array", "items": _NUM},
            "ik_residual_mm": _NUM,
            "reachable": {"type": "boolean"},
            "label": _STR,
        },
    ),
    "armctl.ControlError": _obj(
        "armctl.ControlError",
        "One closed-loop iteration: the measured tip (averaged markers after the regulators "
        "settled), its error to the target, the pressures and the Jacobian's condition number.",
        {
            "t_mono_ns": _INT,
            "sample": _UINT,
            "iteration": _UINT,
            "target_mm": _VEC3,
            "tip_mm": _VEC3,
            "error_mm": _VEC3,
            "error_norm_mm": _NUM,
            "command_kpa": {"type": "array", "items": _NUM},
            "measured_kpa": {"type": "array", "items": _NUM},
            "next_command_kpa": {"type": ["array", "null"], "items": _NUM},
            "jacobian_condition": {"type": ["number", "null"]},
            "markers_averaged": _UINT,
            "decision": {"enum": ["correct", "converged", "nearest", "stalled", "limit", "open"]},
        },
    ),
    "armctl.RunEvent": _obj(
        "armctl.RunEvent",
        "Something that happened during a run (start, end, interlock, fault, signal, ...).",
        {
            "t_mono_ns": _INT,
            "sample": {"type": ["integer", "null"]},
            "event": _STR,
            "level": {"enum": ["debug", "info", "warning", "error"]},
            "message": _STR,
            "details": {"type": "object"},
        },
        required=["t_mono_ns", "event"],
    ),
}


def _load_foxglove() -> dict[str, dict[str, Any]]:
    base = resources.files("armctl").joinpath("data", "foxglove")
    out: dict[str, dict[str, Any]] = {}
    for short in FOXGLOVE_NAMES:
        schema = json.loads(base.joinpath(f"{short}.json").read_text(encoding="utf-8"))
        out[schema["title"]] = schema
    return out


FOXGLOVE_SCHEMAS: dict[str, dict[str, Any]] = _load_foxglove()

SCHEMAS: dict[str, dict[str, Any]] = {**ARMCTL_SCHEMAS, **FOXGLOVE_SCHEMAS}


def get_schema(name: str) -> dict[str, Any]:
    """The built-in schema called ``name``; KeyError naming the known ones otherwise."""
    try:
        return SCHEMAS[name]
    except KeyError:
        known = ", ".join(sorted(SCHEMAS))
        raise KeyError(f"no built-in schema {name!r} (known: {known})") from None


def encode_schema(schema: dict[str, Any]) -> bytes:
    """Schema bytes as stored in the log (compact, key order kept)."""
    return json.dumps(schema, separators=(",", ":"), ensure_ascii=False).encode("utf-8")
