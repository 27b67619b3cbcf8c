"""``armctl replay LOG --live --no-backend``: play a recorded log to the live view at its
recorded timing (scaled by ``--rate``). Nothing is opened but the log and the server:
no backend, no new log, nothing moves.

Every channel of the log is advertised with its stored schema (name, encoding, bytes), then
every message goes out with its recorded bytes and log time at
``start + (log_time - first) / rate``; steps, captures and warnings become status lines as
in a live run, and the recorded exit status at the end. SIGINT/SIGTERM/SIGHUP stop it
(exit 130/143/129).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from armctl.errors import InputError
from armctl.log.reader import open_log
from armctl.runner.signals import RunInterrupted, SignalGuard

MIN_RATE, MAX_RATE = 0.1, 10.0  # the same speed range as ``replay --rate``
SUBSCRIBE_GRACE_S = 0.2  # after the first subscription, before the first message


@dataclass
class PlaybackResult:
    source: str
    url: str
    rate: float
    messages: int
    topics: int
    duration_s: float  # wall time of the playback
    log_span_s: float  # the played window of the log, log time
    exit_code: int = 0
    reason: str = "done"
    truncated: bool = False

    def to_dict(self) -> dict[str, Any]:
        return {
            "ok": self.exit_code == 0,
            "mode": "live-playback",
            "source": self.source,
            "url": self.url,
            "rate": self.rate,
            "messages": self.messages,
            "topics": self.topics,
            "duration_s": round(self.duration_s, 3),
            "log_span_s": round(self.log_span_s, 3),
            "exit_code": self.exit_code,
            "reason": self.reason,
            "truncated": self.truncated,
        }


def check_rate(rate: float) -> float:
    if not MIN_RATE <= float(rate) <= MAX_RATE:
        raise InputError(
            f"must be between {MIN_RATE:g} and {MAX_RATE:g} (a speed factor), got {rate:g}",
            field="--rate",
        )
    return float(rate)


def advertise(log: Any, live: Any) -> int:
    """Every channel of ``log`` (an :class:`armctl.log.reader.Log`) on ``live``, with the
    schema as stored; returns how many."""
    n = 0
    for topic, info in log.topics().items():
        raw = log.raw_schema(topic)
        if raw is None:  # a channel without its schema record: nothing Foxglove could decode
            continue
        name, encoding, data, message_encoding = raw
        live.on_channel(topic, name, encoding, data, message_encoding, dict(info.metadata))
        n += 1
    return n


def play(
    log: Any,
    live: Any,
    *,
    rate: float = 1.0,
    start_s: float | None = None,
    end_s: float | None = None,
    wait: Any = None,
    url: str = "",
    clock: Any = time.monotonic_ns,
    sleep: Any = time.sleep,
) -> PlaybackResult:
    """Play ``log`` to ``live`` (a :class:`armctl.live.server.LiveServer`, or any LogSink).
    ``start_s``/``end_s``: a window in seconds from the log's first message. ``wait``: called
    once the channels are advertised, before the first message (e.g. until a viewer
    subscribed: :meth:`LiveServer.wait_for_subscriber`); interruptible by the signals.
    ``url``: where it is served, for the report."""
    rate = check_rate(rate)
    first = log.start_ns
    lo = None if first is None or start_s is None else first + int(start_s * 1e9)
    hi = None if first is None or end_s is None else first + int(end_s * 1e9)
    res = PlaybackResult(str(log.path), url, rate, 0, 0, 0.0, 0.0)
    res.topics = advertise(log, live)
    t_wall0 = clock()
    t_log0: int | None = None
    last = None
    with SignalGuard() as guard:
        try:
            if wait is not None:
                wait()
                sleep(SUBSCRIBE_GRACE_S)  # the viewer's other subscriptions, sent at once
                t_wall0 = clock()
            for m in log.iter_raw():
                t = m.log_time_ns
                if (lo is not None and t < lo) or (hi is not None and t > hi):
                    continue
                if t_log0 is None:
                    t_log0 = t
                wait = t_wall0 + (t - t_log0) / rate - clock()
                if wait > 0:
                    sleep(wait * 1e-9)
                live.on_message(m.topic, m.data, t)
                res.messages += 1
                last = t
        except RunInterrupted as e:
            res.exit_code, res.reason = e.exit_code, e.signame
        finally:
            guard.armed = False
    res.duration_s = (clock() - t_wall0) / 1e9
    res.log_span_s = 0.0 if last is None or t_log0 is None else (last - t_log0) / 1e9
    res.truncated = bool(log.truncated)
    if res.exit_code == 0:
        status = log.metadata().get("run_status") or {}
        live.on_close({"exit_code": status.get("exit_code", "?"),
                       "reason": f"recorded: {status.get('reason', 'no run_status')}"})
    else:
        live.on_close({"exit_code": str(res.exit_code), "reason": f"playback {res.reason}"})
    return res


def play_file(path: str | Path, live: Any, **kw: Any) -> PlaybackResult:
    """:func:`play` for a log file (InputError, exit 2: missing or not an MCAP file)."""
    return play(open_log(path), live, **kw)
