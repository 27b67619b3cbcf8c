"""What the live view shows in Foxglove's problems panel (server status messages): the
protocol's step changes, captures, warnings and errors, and the exit status.

Built from the log's own messages as they are written (:class:`armctl.live.server.LiveServer`
sees every one): ``/protocol/step``, ``/protocol/capture``, ``/run/event`` (warning and error
levels), ``/log`` lines at warning and above from other parts than the runner (cameras: the
runner's own are its ``/run/event`` messages) and the log's closing ``run_status``.
"""

from __future__ import annotations

from typing import Any

import orjson

from armctl.log.foxglove import LOG_LEVELS

INFO, WARNING, ERROR = "info", "warning", "error"
#: the topics whose messages become status lines (JSON topics of armctl.runner.publish)
STATUS_TOPICS = frozenset({"/protocol/step", "/protocol/capture", "/run/event", "/log"})
_FX_WARNING, _FX_ERROR = LOG_LEVELS["WARNING"], LOG_LEVELS["ERROR"]  # foxglove.Log levels
RUNNER_LOG_NAME = "armctl.runner"  # its /log lines repeat its /run/event messages


def status_of(topic: str, data: bytes) -> tuple[str, str, str] | None:
    """``(message, level, id)`` for one message of a status topic, else None. A status id
    is replaced by the next message with the same id (one line per step, per event kind)."""
    try:
        msg: dict[str, Any] = orjson.loads(data)
    except orjson.JSONDecodeError:
        return None
    if topic == "/protocol/step":
        return (
            f"step {msg.get('step_index')}: {msg.get('label') or msg.get('kind')} "
            f"({msg.get('kind')}, sample {msg.get('sample')})",
            INFO,
            "step",
        )
    if topic == "/protocol/capture":
        return (
            f"capture: {msg.get('label')} (step {msg.get('step_index')}, "
            f"sample {msg.get('sample')})",
            INFO,
            "capture",
        )
    if topic == "/log":
        lvl = msg.get("level")
        if not isinstance(lvl, int) or lvl < _FX_WARNING or msg.get("name") == RUNNER_LOG_NAME:
            return None
        who = msg.get("name") or "armctl"
        return (f"{who}: {msg.get('message')}", WARNING if lvl < _FX_ERROR else ERROR,
                f"log:{who}")
    if topic == "/run/event" and msg.get("level") in (WARNING, ERROR):
        return (
            f"{msg.get('event')}: {msg.get('message')}",
            str(msg["level"]),
            f"event:{msg.get('event')}",
        )
    return None


def exit_status(status: dict[str, str]) -> tuple[str, str, str]:
    """The run's end (the log's ``run_status``) as a status line."""
    code = status.get("exit_code", "?")
    reason = status.get("reason") or ""
    level = INFO if code == "0" else ERROR
    return f"run ended: exit {code}" + (f" ({reason})" if reason else ""), level, "exit"
