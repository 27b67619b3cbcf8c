"""Helpers of the export and catalogue tests (issue 21): small logs written directly, and
independent decodes of a log's messages (the mcap library + mcap-ros2-support, orjson)."""

from __future__ import annotations

import subprocess
from pathlib import Path
from typing import Any

import orjson

from armctl.log.writer import LogWriter

ROOT = Path(__file__).resolve().parents[1]
T0 = 1_700_000_000_000_000_000
CHANNELS = "s1c1,s1c2,s1c3,s2c1,s2c2,s2c3"


def tiny_log(
    path: Path,
    *,
    protocol: str = "demo",
    exit_code: int = 0,
    n: int = 40,
    extra_meta: dict[str, dict[str, Any]] | None = None,
) -> Path:
    """A small JSON-topic (format 1) log: measured pressures, two steps, a capture; finished
    with ``exit_code``."""
    w = LogWriter(path, chunk_size=4096)
    w.register("/pressure/measured", "armctl.PressureMeasured", metadata={"channels": CHANNELS})
    w.register("/protocol/step", "armctl.ProtocolStep")
    w.register("/protocol/capture", "armctl.Capture")
    w.metadata(
        "run",
        {
            "protocol": protocol,
            "arm": "built-in",
            "rig": "built-in",
            "backend": "fake",
            "channels": CHANNELS,
            "start_wall_ns": str(T0),
            "command_line": f"armctl run {protocol}.yaml",
        },
    )
    for name, rec in (extra_meta or {}).items():
        w.metadata(name, rec)
    for i in range(n):
        t = T0 + i * 10_000_000
        if i in (0, n // 2):
            w.write(
                "/protocol/step",
                {"step_index": 0 if i == 0 else 1, "kind": "hold", "label": f"step, {i}",
                 "sample": i, "n_samples": n // 2, "tags": {}},
                t,
            )  # fmt: skip
        if i == n // 2 + 3:
            w.write(
                "/protocol/capture",
                {"sample": i, "t_mono_ns": i, "step_index": 1, "label": "cap", "tags": {}},
                t,
            )
        kpa = [float(i + c) / 4 for c in range(6)]
        w.write(
            "/pressure/measured",
            {"sample": i, "t_mono_ns": 10**12 + i, "kpa": kpa, "lateness_ns": i,
             "faults": [], "retries": 0, "confirmed": True},
            t,
        )  # fmt: skip
    w.close({"exit_code": str(exit_code), "reason": "done"})
    return path


def truncated_copy(src: Path, dst: Path, fraction: float = 0.5) -> Path:
    """The first ``fraction`` of ``src``'s bytes: a log whose writer was killed."""
    data = src.read_bytes()
    dst.write_bytes(data[: int(len(data) * fraction)])
    return dst


def demo_run(out: Path) -> Path:
    """The demo protocol on the fake rig with fake cameras (about 2 s)."""
    import sys

    subprocess.run(
        [sys.executable, "-m", "armctl", "run", str(ROOT / "protocols" / "demo.yaml"),
         "--time-scale", "0.1", "--cameras", "fake", "--out", str(out), "--json", "-q"],
        check=True, capture_output=True, cwd=out.parent,
    )  # fmt: skip
    return out


def _ros2_fields(obj: Any, prefix: str = "") -> dict[str, Any]:
    """A decoded ROS 2 message as {dotted field: value} (nested types flattened)."""
    out: dict[str, Any] = {}
    for k in obj.__slots__:
        v = getattr(obj, k)
        if hasattr(v, "__slots__"):
            out.update(_ros2_fields(v, f"{prefix}{k}."))
        else:
            out[prefix + k] = v
    return out


def independent_messages(path: Path) -> dict[str, list[tuple[int, Any]]]:
    """topic -> [(log_time_ns, message)] decoded without armctl: CDR topics by
    mcap-ros2-support (as dicts of fields, nested types as dotted names), JSON topics by
    orjson."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out: dict[str, list[tuple[int, Any]]] = {}
    ros2 = DecoderFactory()
    with open(path, "rb") as f:
        reader = make_reader(f)
        for schema, channel, msg in reader.iter_messages(log_time_order=True):
            if channel.message_encoding == "cdr":
                dec = ros2.decoder_for("cdr", schema)
                assert dec is not None
                obj = dec(msg.data)
                value = _ros2_fields(obj)
            else:
                value = orjson.loads(msg.data)
            out.setdefault(channel.topic, []).append((msg.log_time, value))
    return out


def json_doc_keys(command: str) -> set[str]:
    """The top-level keys of ``command``'s row in docs/json.md (the first backticked cell)."""
    import re

    doc = (ROOT / "docs" / "json.md").read_text()
    row = next(ln for ln in doc.splitlines() if ln.startswith(f"| `{command}` |"))
    cell = row.split("|")[2].strip().split("`")[1]
    depth, part, parts = 0, "", []
    for ch in cell + ",":
        depth += ch in "{(" and 1 or (ch in "})" and -1 or 0)
        if ch == "," and depth == 0:
            parts.append(part)
            part = ""
        else:
            part += ch
    return {re.match(r"\s*(\w+)", p).group(1) for p in parts if p.strip()}  # type: ignore[union-attr]
