"""The fields of a run in the catalogue, and reading one log's row.

A row comes from the log's summary (statistics, channels, message counts, times) and its
metadata records; no message is read, so a folder of long logs lists fast. A file that is
not MCAP is ``unreadable``; a log without a footer ``truncated`` (then the reader walks the
file's records to count, still without decoding messages); one whose reader skipped damaged
parts ``damaged``; else ``complete``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from armctl.errors import InputError
from armctl.log.meta_values import int_or_none, utc_text

#: (field, SQLite type, meaning): the columns ``--where`` and ``--sort`` may name
FIELDS: tuple[tuple[str, str, str], ...] = (
    ("name", "TEXT", "file name without .mcap"),
    ("path", "TEXT", "path of the log"),
    ("state", "TEXT", "complete, truncated, damaged or unreadable"),
    ("error", "TEXT", "what made the log truncated, damaged or unreadable"),
    ("start_utc", "TEXT", "first message, UTC (ISO 8601)"),
    ("start_ns", "INTEGER", "first message, ns since the Unix epoch"),
    ("duration_s", "REAL", "last message minus first, s"),
    ("protocol", "TEXT", "protocol name"),
    ("arm", "TEXT", "arm file (built-in: the paper's arm)"),
    ("rig", "TEXT", "rig file"),
    ("backend", "TEXT", "fake or itv0030"),
    ("exit_code", "INTEGER", "the run's exit code (NULL: not finished)"),
    ("reason", "TEXT", "why the run ended"),
    ("samples", "INTEGER", "/pressure/measured messages"),
    ("messages", "INTEGER", "messages of every topic"),
    ("topics", "TEXT", "topics present, comma-separated"),
    ("cameras", "TEXT", "camera backend (empty: none)"),
    ("tracker", "TEXT", "marker tracker"),
    ("log_format", "INTEGER", "1 or 2"),
    ("armctl_version", "TEXT", "armctl version that wrote the log"),
    ("host", "TEXT", "host that ran it"),
    ("command_line", "TEXT", "the command line of the run"),
    ("lab", "TEXT", "JSON object: metadata records other than armctl's own"),
    ("metadata", "TEXT", "JSON object: every metadata record"),
    ("size_bytes", "INTEGER", "file size"),
    ("mtime_ns", "INTEGER", "file modification time, ns"),
)
NAMES = tuple(f[0] for f in FIELDS)
# the metadata records armctl writes itself (runner, cameras, trackers, replay, track,
# import-markers); any other record is the lab's
OWN_RECORDS = (
    "log", "run", "run_status", "cameras", "camera_status", "fake_scene", "stereo_tracker",
    "replay", "track", "import_markers",
)  # fmt: skip


def read_row(path: Path) -> dict[str, Any]:
    """One log's row (every field of :data:`FIELDS`); never raises for a bad file."""
    # lazy: the log reader (~0.05 s), only when a log is new or changed (not on a fresh index)
    from armctl.log.reader import open_log

    st = path.stat()
    row: dict[str, Any] = dict.fromkeys(NAMES)
    row.update(name=path.stem, path=str(path), size_bytes=st.st_size, mtime_ns=st.st_mtime_ns)
    try:
        log = open_log(path)
        topics = log.topics()
        meta = log.metadata()
    except InputError as e:
        row.update(state="unreadable", error=e.message)
        return row
    except Exception as e:  # noqa: BLE001 - whatever the damage, the log is listed
        row.update(state="unreadable", error=f"{type(e).__name__}: {e}")
        return row
    run, status = meta.get("run", {}), meta.get("run_status", {})
    fmt = meta.get("log", {}).get("format", "1")
    state = "truncated" if log.truncated else "damaged" if log.skipped else "complete"
    err = log.error if log.truncated else ("; ".join(log.warnings) or None)
    row.update(
        state=state,
        error=err,
        start_ns=log.start_ns,
        start_utc=utc_text(log.start_ns),
        duration_s=round(log.duration_s, 6),
        protocol=run.get("protocol"),
        arm=run.get("arm"),
        rig=run.get("rig"),
        backend=run.get("backend"),
        exit_code=int_or_none(status.get("exit_code")),
        reason=status.get("reason"),
        samples=topics["/pressure/measured"].count if "/pressure/measured" in topics else 0,
        messages=sum(t.count for t in topics.values()),
        topics=",".join(sorted(t for t, i in topics.items() if i.count)),
        cameras=run.get("cameras") or "",
        tracker=run.get("tracker"),
        log_format=int(fmt) if fmt.isdigit() else 1,
        armctl_version=run.get("armctl_version"),
        host=run.get("host"),
        command_line=run.get("command_line"),
        lab=json.dumps({k: v for k, v in meta.items() if k not in OWN_RECORDS}, sort_keys=True),
        metadata=json.dumps(meta, sort_keys=True),
    )
    return row
