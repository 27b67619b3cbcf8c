"""Shared helpers for the camera tests (area F)."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]

PROTOCOL = """\
name: camera-test
description: short holds with capture steps (camera tests)
rate_hz: {rate}
limits:
  max_pressure_kpa: 100
  max_slew_kpa_s: 400
steps:
  - kind: ramp
    target_kpa: {{s1c1: 20}}
    duration_s: 0.2
{captures}
  - kind: vent
"""

CAPTURE = """\
  - kind: hold
    duration_s: {hold}
  - kind: capture
    label: pose {i}
    tags: {{index: {i}}}
"""


def write_protocol(folder: Path, n_captures: int = 3, hold_s: float = 0.3, rate_hz: int = 100):
    caps = "".join(CAPTURE.format(hold=hold_s, i=i) for i in range(n_captures))
    caps += f"  - kind: hold\n    duration_s: {hold_s}\n"
    p = Path(folder) / "camera-test.yaml"
    p.write_text(PROTOCOL.format(rate=rate_hz, captures=caps.rstrip("\n")), encoding="utf-8")
    return p


def run_armctl(args: list[str], env: dict[str, str] | None = None, timeout: float = 120):
    e = dict(os.environ)
    e.update(env or {})
    return subprocess.run(
        [sys.executable, "-m", "armctl", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=e,
        cwd=ROOT,
    )


def _fields(obj: Any) -> dict[str, Any]:
    """A decoded ROS 2 message (mcap-ros2-support) as a dict, arrays as lists."""
    out = {}
    for k in obj.__slots__:
        v = getattr(obj, k)
        out[k] = list(v) if isinstance(v, (list, tuple, bytes)) else v
    return out


_T_SOURCE = {1: "device", 2: "trigger", 3: "receive"}  # as docs/log-format.md says
_NONE_WHEN_NEGATIVE = (
    "block_id", "trigger_id", "sample", "t_trigger_mono_ns", "device_ticks", "t_device_mono_ns",
)  # fmt: skip


def _camera_frame(d: dict[str, Any]) -> dict[str, Any]:
    """A decoded ``armctl/msg/CameraFrame`` with its documented meaning: -1 is None, the
    image file is the pattern with the frame index filled in, the SHA-256 as hex."""
    out = dict(d)
    for k in _NONE_WHEN_NEGATIVE:
        out[k] = None if d[k] == -1 else d[k]
    out["t_source"] = _T_SOURCE[d["t_source"]]
    kept = not d["dropped"]
    out["file"] = d["file_pattern"].format(frame_index=d["frame_index"]) if kept else None
    out["sha256"] = bytes(d["sha256"]).hex() if kept else None
    out["file_bytes"] = d["file_bytes"] if kept else None
    return out


def read_mcap(path: Path) -> tuple[list[tuple[str, int, dict[str, Any]]], dict[str, dict]]:
    """Messages (topic, log_time, decoded) and metadata, read with mcap's own reader: JSON
    with the json module, binary (CDR) topics with mcap-ros2-support (as dicts)."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    msgs = []
    cdr = DecoderFactory()
    decoders: dict[int, Any] = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            if channel.message_encoding == "cdr":
                if channel.id not in decoders:
                    decoders[channel.id] = cdr.decoder_for("cdr", schema)
                obj = _fields(decoders[channel.id](message.data))
                if schema.name == "armctl/msg/CameraFrame":
                    obj = _camera_frame(obj)
                msgs.append((channel.topic, message.log_time, obj))
            else:
                msgs.append((channel.topic, message.log_time, json.loads(message.data)))
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    return msgs, meta


def sha256_file(p: Path) -> str:
    return hashlib.sha256(Path(p).read_bytes()).hexdigest()


def check_frames_at_captures(
    log_path: Path, cameras: tuple[str, ...], period_ns: int
) -> dict[str, Any]:
    """Assert: at each /protocol/capture, each camera has a frame within one sample period,
    its file exists and its SHA-256 matches. Returns counts for further checks."""
    msgs, meta = read_mcap(log_path)
    captures = [o for t, _, o in msgs if t == "/protocol/capture"]
    frames = {c: [o for t, _, o in msgs if t == f"/camera/{c}/frame"] for c in cameras}
    labels = {o["trigger_id"]: o["label"] for t, _, o in msgs if t == "/camera/trigger"}
    assert captures, "no capture marks in the log"
    base = Path(log_path).parent
    for cap in captures:
        for c in cameras:
            near = [
                f for f in frames[c] if abs(f["t_frame_mono_ns"] - cap["t_mono_ns"]) <= period_ns
            ]
            assert near, f"camera {c}: no frame within {period_ns} ns of capture {cap}"
            f = near[0]
            assert labels[f["trigger_id"]] == cap["label"]
            assert f["file"] and not f["dropped"]
            p = base / f["file"]
            assert p.is_file(), p
            assert sha256_file(p) == f["sha256"]
            assert p.stat().st_size == f["file_bytes"]
    return {
        "captures": len(captures),
        "frames": {c: len(v) for c, v in frames.items()},
        "msgs": msgs,
        "meta": meta,
    }
