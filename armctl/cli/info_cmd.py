"""``armctl info LOG.mcap``: what a run log holds, including a truncated one.

Thin layer over :func:`armctl.log.reader.open_log` and :func:`log_info`; the reader (and
mcap) are imported inside the command so ``armctl`` starts fast.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import typer

from armctl.cli.common import JSON_HELP, emit, styled
from armctl.log.meta_values import int_or_none, meta_value, utc_text

INFO_HELP = """Summarise an MCAP run log: duration, topics (schema, count, rate), protocol,
backend, exit status, attachments and metadata.

A truncated log (a crash, kill -9, a full disk) is reported as such with what could be
recovered (messages per topic, time span); that is not an error (exit 0). A missing file or
a file that is not MCAP exits 2.
"""

NOT_FINISHED = "unknown (log not finished)"


def log_info(path: str | Path) -> dict[str, Any]:
    """The ``armctl info --json`` object for one log (stable shape, see docs/log-format.md)."""
    from armctl.log.reader import open_log  # lazy: start-up: loaded only when this command runs

    log = open_log(path)
    topics = log.topics()
    meta = log.metadata()
    run = meta.get("run", {})
    status = meta.get("run_status")
    start, end = log.start_ns, log.end_ns
    exit_code: int | None = None
    reason: str | None = None
    if status is not None:
        try:
            exit_code = int(status.get("exit_code", ""))
        except ValueError:
            exit_code = None
        reason = status.get("reason")
        exit_status = f"{status.get('exit_code', '?')}" + (f" ({reason})" if reason else "")
    elif log.truncated:
        exit_status = NOT_FINISHED
    else:
        exit_status = "unknown (no run_status metadata)"
    topic_rows = [
        {
            "topic": t.topic,
            "schema": t.schema_name,
            "message_encoding": t.message_encoding,
            "count": t.count,
            "rate_hz": None if t.rate_hz is None else round(t.rate_hz, 3),
            "first_ns": t.first_ns,
            "last_ns": t.last_ns,
        }
        for t in sorted(topics.values(), key=lambda t: t.topic)
    ]
    n = sum(t.count for t in topics.values())
    duration = (end - start) / 1e9 if start is not None and end is not None else 0.0
    out: dict[str, Any] = {
        "ok": True,
        "path": str(path),
        "complete": not log.truncated,
        "truncated": log.truncated,
        "error": log.error,
        "profile": log.profile,
        "library": log.library,
        "start_ns": start,
        "end_ns": end,
        "start_utc": utc_text(start),
        "end_utc": utc_text(end),
        "duration_s": round(duration, 6),
        "message_count": n,
        "topics": topic_rows,
        "protocol": run.get("protocol"),
        "backend": run.get("backend"),
        "exit_status": exit_status,
        "exit_code": exit_code,
        "reason": reason,
        "unconfirmed": int_or_none((status or {}).get("unconfirmed")),
        "attachments": [
            {"name": a.name, "media_type": a.media_type, "size_bytes": a.size}
            for a in log.attachment_index()
        ],
        "metadata": {
            name: {k: meta_value(v) for k, v in record.items()} for name, record in meta.items()
        },
        "recovered": None,
    }
    out["skipped"] = log.skipped  # damaged parts (chunks, records, a damaged index)
    out["warnings"] = list(log.warnings)
    if log.truncated:
        out["recovered"] = {
            "messages": n,
            "time_span_s": round(duration, 6),
            "per_topic": {t.topic: t.count for t in topics.values()},
        }
    return out


def _human(info: dict[str, Any], con: Any) -> None:
    from rich.markup import escape  # lazy: start-up: loaded only when this command runs
    from rich.table import Table

    state = ("TRUNCATED", "bold red") if info["truncated"] else "complete"
    con.print(styled((str(info["path"]), "bold"), "  ", state))
    if info["truncated"]:
        con.print(
            "  the log was not finished (the writer crashed, was killed, or is still running):"
        )
        con.print(f"  {info['error']}")
        rec = info["recovered"]
        con.print(
            f"  recovered {rec['messages']} messages spanning {rec['time_span_s']:.3f} s"
            " (everything before the last flush)"
        )
    con.print(
        f"  duration {info['duration_s']:.3f} s"
        + (f"  ({info['start_utc']} .. {info['end_utc']})" if info["start_utc"] else "")
    )
    con.print(f"  protocol {info['protocol'] or '-'}   backend {info['backend'] or '-'}")
    con.print(f"  exit status {info['exit_status']}")
    for w in info.get("warnings") or []:
        con.print(f"  [yellow]damaged:[/yellow] {escape(w)}")
    if info.get("unconfirmed"):
        con.print(
            f"  {info['unconfirmed']} sample(s) unconfirmed: no valid reply from the board in time"
        )
    table = Table("topic", "schema", "messages", "rate (Hz)", box=None, pad_edge=False)
    for t in info["topics"]:
        rate = "-" if t["rate_hz"] is None else f"{t['rate_hz']:.2f}"
        table.add_row(t["topic"], t["schema"], str(t["count"]), rate)
    con.print(table)
    if info["attachments"]:
        at = Table("attachment", "media type", "bytes", box=None, pad_edge=False)
        for a in info["attachments"]:
            at.add_row(a["name"], a["media_type"], str(a["size_bytes"]))
        con.print(at)
    for name, record in info["metadata"].items():
        con.print(f"metadata {name}", style="bold")
        for k, v in record.items():
            con.print(f"  {k}: {v if isinstance(v, str) else json.dumps(v)}")


def register(app: typer.Typer) -> None:
    @app.command(
        "info", help=INFO_HELP, short_help="Summarise a run log: duration, topics, outcome."
    )
    def info_cmd(
        log: Path = typer.Argument(..., help="The MCAP log (e.g. runs/<time>-<protocol>.mcap)."),
        as_json: bool = typer.Option(False, "--json", help=JSON_HELP),
    ) -> None:
        info = log_info(log)
        emit(info, as_json, lambda con: _human(info, con))
