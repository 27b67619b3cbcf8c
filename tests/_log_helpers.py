"""Helpers for the log tests: a runner-like message mix, schema validation, the JS reader."""

from __future__ import annotations

import json
import math
import shutil
import subprocess
from collections.abc import Callable
from functools import lru_cache
from pathlib import Path
from typing import Any

from jsonschema import validators

from armctl.log import foxglove as fx
from armctl.log.reader import open_log
from armctl.log.writer import LogWriter
from armctl.predict.messages import RESOLUTION

ROOT = Path(__file__).resolve().parents[1]
JS_DIR = ROOT / "tests" / "js"

TOPICS = {
    "/pressure/command": "armctl.PressureCommand",
    "/pressure/measured": "armctl.PressureMeasured",
    "/protocol/step": "armctl.ProtocolStep",
    "/protocol/capture": "armctl.Capture",
    "/prediction/tip": "foxglove.PoseInFrame",
    "/prediction/state": "armctl.ArmState",
    "/prediction/backbone": "foxglove.SceneUpdate",
    "/tf": "foxglove.FrameTransforms",
    "/log": "foxglove.Log",
    "/markers": "armctl.Markers",
    "/run/event": "armctl.RunEvent",
}

T0 = 1_800_000_000_000_000_000  # an epoch time in ns (2027)

# half a step of the resolution predictions are logged at, plus float rounding: what a
# logged prediction may differ from the model's double by
HALF_STEP = {k: v / 2 * (1 + 1e-9) + 1e-12 for k, v in RESOLUTION.items()}


def _rot_z(a: float, t: tuple[float, float, float]) -> list[list[float]]:
    c, s = math.cos(a), math.sin(a)
    return [[c, -s, 0.0, t[0]], [s, c, 0.0, t[1]], [0.0, 0.0, 1.0, t[2]], [0.0, 0.0, 0.0, 1.0]]


def sample_messages(i: int, t_ns: int, *, backbone_every: int = 10) -> list[tuple[str, dict]]:
    """The messages a runner writes for sample ``i`` (synthetic values)."""
    kpa = [40.0 + (i % 7), 0.0, 0.0, 50.0, 0.0, 12.5 * (i % 3)]
    meas = [k + 0.1 for k in kpa]
    if i % 17 == 5:
        meas[2] = float("nan")  # an unknown measured value -> null
    seg = {
        "kappa_per_mm": 0.002,
        "phi_rad": 0.5,
        "theta_rad": 0.3,
        "length_mm": 150.0 + i % 5,
        "chamber_lengths_mm": [150.0, 151.0, 152.0],
        "end_mm": [10.0, 5.0, 148.0],
    }
    frames = [_rot_z(0.1 * (i % 10), (1.0, 2.0, 150.0)), _rot_z(0.2, (3.0, 4.0, 300.0))]
    out: list[tuple[str, dict]] = [
        ("/pressure/command", {"sample": i, "t_mono_ns": t_ns, "step_index": i // 50, "kpa": kpa}),
        (
            "/pressure/measured",
            {
                "sample": i,
                "t_mono_ns": t_ns,
                "kpa": meas,
                "lateness_ns": 1000 + i,
                "faults": [] if i % 13 else ["s1c2: monitor timeout"],
                "retries": i % 2,
            },
        ),
        ("/prediction/tip", fx.pose_in_frame(t_ns, "base", (12.0, -3.5, 290.0 + i % 4))),
        (
            "/prediction/state",
            {
                "sample": i,
                "t_mono_ns": t_ns,
                "source": "measured" if i % 2 else "commanded",
                "tip_mm": [12.0, -3.5, 290.0],
                "segments": [seg, seg],
            },
        ),
        ("/tf", fx.frame_transforms(t_ns, fx.chain_transforms(frames))),
    ]
    if i % 50 == 0:
        out.append(
            (
                "/protocol/step",
                {
                    "step_index": i // 50,
                    "kind": "hold",
                    "label": f"step {i // 50}",
                    "sample": i,
                    "n_samples": 50,
                    "tags": {"level_kpa": 40, "repetition": 1},
                },
            )
        )
        out.append(("/log", fx.log_message(t_ns, "INFO", f"step {i // 50}", file="x.py", line=3)))
        out.append(
            (
                "/run/event",
                {
                    "t_mono_ns": t_ns,
                    "sample": i,
                    "event": "step",
                    "level": "info",
                    "message": "next step",
                    "details": {"k": 1},
                },
            )
        )
    if i % 25 == 0:
        out.append(
            (
                "/protocol/capture",
                {"sample": i, "t_mono_ns": t_ns, "step_index": i // 50, "label": "c", "tags": {}},
            )
        )
        out.append(
            (
                "/markers",
                {
                    "sample": i,
                    "t_mono_ns": t_ns,
                    "source": "fake",
                    "markers": [{"name": "tip", "position_mm": [1.0, 2.0, 3.0]}],
                },
            )
        )
    if i % backbone_every == 0:
        pts = [(0.0, 0.0, 10.0 * k) for k in range(33)]
        out.append(("/prediction/backbone", fx.scene_update_line_strip(t_ns, pts)))
    return out


def write_sample_log(
    path: Path,
    n_samples: int = 300,
    *,
    rate_hz: float = 100.0,
    close: bool = True,
    flush_interval_s: float = 1.0,
    chunk_size: int = 64 * 1024,
) -> dict[str, Any]:
    """Write a runner-like log; returns what was written (counts per topic, attachments,
    metadata, the messages as JSON-normalised objects)."""
    w = LogWriter(path, chunk_size=chunk_size, flush_interval_s=flush_interval_s)
    for topic, schema in TOPICS.items():
        w.register(topic, schema, metadata={"unit": "mm"} if topic == "/tf" else None)
    w.register("/never/written", "armctl.RunEvent")
    attachments = {
        "protocol/demo.yaml": (b"name: demo\nsteps: []\n", "application/yaml"),
        "arm/default_arm.yaml": (b"segments: 2\n" * 50, "application/yaml"),
        "blob.bin": (bytes(range(256)) * 10, "application/octet-stream"),
    }
    for name, (data, mt) in attachments.items():
        w.attach(name, data, mt, log_time_ns=T0)
    run_meta = {"armctl_version": "test", "backend": "fake", "protocol": "demo", "rate_hz": "100"}
    w.metadata("run", run_meta)
    counts = {t: 0 for t in TOPICS}
    counts["/never/written"] = 0
    written: dict[str, list[Any]] = {t: [] for t in counts}
    dt = int(1e9 / rate_hz)
    for i in range(n_samples):
        t = T0 + i * dt
        for topic, obj in sample_messages(i, t):
            w.write(topic, obj, t)
            counts[topic] += 1
            written[topic].append(obj)
    status = {"exit_code": "0", "reason": "done", "samples": str(n_samples)}
    if close:
        w.close(status)
    return {
        "writer": w,
        "counts": counts,
        "attachments": attachments,
        "metadata": {"run": run_meta, "run_status": status},
        "written": written,
        "start_ns": T0,
        "end_ns": T0 + (n_samples - 1) * dt,
    }


def normalised(obj: Any) -> Any:
    """What a JSON round trip makes of ``obj`` with NaN written as null."""

    def fix(o: Any) -> Any:
        if isinstance(o, float) and not math.isfinite(o):
            return None
        if isinstance(o, dict):
            return {k: fix(v) for k, v in o.items()}
        if isinstance(o, (list, tuple)):
            return [fix(v) for v in o]
        return o

    return json.loads(json.dumps(fix(obj)))


@lru_cache(maxsize=64)
def _validator(schema_json: str) -> Any:
    schema = json.loads(schema_json)
    cls = validators.validator_for(schema)
    cls.check_schema(schema)
    return cls(schema)


def validation_errors(schema: dict, obj: Any) -> list[str]:
    v = _validator(json.dumps(schema, sort_keys=True))
    return [f"{'/'.join(map(str, e.absolute_path))}: {e.message}" for e in v.iter_errors(obj)]


def node_or_fail() -> str:
    node = shutil.which("node")
    assert node, "node is not installed: the independent MCAP reader (tests/js) needs Node.js"
    assert (JS_DIR / "node_modules" / "@mcap" / "core").is_dir(), (
        "tests/js/node_modules is missing: run `npm install` in tests/js (scripts/test does)"
    )
    return node


def run_js(script: str, *args: str) -> dict[str, Any]:
    node = node_or_fail()
    r = subprocess.run(
        [node, str(JS_DIR / script), *args],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=JS_DIR,
    )
    assert r.returncode == 0, f"node {script} failed ({r.returncode}): {r.stderr}"
    return json.loads(r.stdout)


def rewrite(
    src: Path,
    dst: Path,
    change: Callable[[str, bytes, int], bytes],
    chunk_size: int = 1024 * 1024,
) -> Path:
    """``src`` with each message's bytes replaced by ``change(topic, data, k)`` (k: the
    message's number within its topic), in chunks of about ``chunk_size`` bytes."""
    log = open_log(src)
    w = LogWriter(dst, force=True, chunk_size=chunk_size)
    for tp in log.topics():
        w.copy_channel(log, tp)
    for a in log.attachments():
        w.attach(a.name, a.data or b"", a.media_type, a.log_time_ns)
    for name, rec in log.metadata().items():
        if name != "run_status":
            w.metadata(name, rec)
    count: dict[str, int] = {}
    for m in log.iter_raw():
        k = count[m.topic] = count.get(m.topic, -1) + 1
        w.write_encoded(m.topic, change(m.topic, m.data, k), m.log_time_ns, m.publish_time_ns)
    w.close(log.metadata().get("run_status", {}))
    return dst


def garble_chunk(
    path: Path, topic: str, k: int, out: Path, *, at: int | None = None, n: int = 8
) -> Path:
    """A copy of the log ``path`` at ``out`` with ``n`` bytes of the ``k``-th chunk (file
    order) holding ``topic`` overwritten: at ``at`` bytes into the chunk record, or its
    middle."""
    from armctl.log.reader import open_log

    log = open_log(path)
    cid = log.topics()[topic].channel_id
    ci = [c for c in log.chunk_index() if cid in c.message_index_offsets][k]
    raw = bytearray(path.read_bytes())
    pos = ci.chunk_start_offset + (ci.chunk_length // 2 if at is None else at)
    raw[pos : pos + n] = b"\xee" * n
    out.write_bytes(bytes(raw))
    return out
