"""Read what analysis and replay need from a run log, in one pass, as numpy arrays.

Never modifies the log. A truncated or corrupt log yields what could be read, with
``truncated``/``error`` set and ``skipped`` describing what is missing.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from armctl.errors import InputError
from armctl.log import shapes

TOPIC_COMMAND = "/pressure/command"
TOPIC_MEASURED = "/pressure/measured"
TOPIC_STEP = "/protocol/step"
TOPIC_CAPTURE = "/protocol/capture"
TOPIC_STATE = "/prediction/state"
TOPIC_MARKERS = "/markers/measured"


@dataclass
class Series:
    """Per-sample values: ``sample`` (n,), ``t_mono_ns`` (n,), ``values`` (n, k)."""

    sample: np.ndarray
    t_mono_ns: np.ndarray
    values: np.ndarray
    log_time_ns: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.sample)


@dataclass
class RunData:
    path: str
    rate_hz: float
    n_channels: int
    command: Series  # only protocol samples (the final safe-state zero is left out)
    command_step: np.ndarray  # (n,) step_index per command sample
    measured: Series
    steps: list[dict[str, Any]]
    captures: list[dict[str, Any]]
    markers: dict[str, Series]  # marker name -> positions (n, 3)
    predicted_tip: Series | None  # /prediction/state source=measured
    metadata: dict[str, dict[str, str]]
    truncated: bool = False
    error: str | None = None
    final_command: bool = False  # the safe-state zero command was found
    notes: list[str] = field(default_factory=list)

    @property
    def complete_run(self) -> bool:
        return not self.truncated and "run_status" in self.metadata


def _series(rows: list[tuple[int, int, list[Any], int]], width: int) -> Series:
    if not rows:
        return Series(
            np.zeros(0, np.int64),
            np.zeros(0, np.int64),
            np.zeros((0, width)),
            np.zeros(0, np.int64),
        )
    rows.sort(key=lambda r: r[0])
    s = np.fromiter((r[0] for r in rows), np.int64, len(rows))
    t = np.fromiter((r[1] for r in rows), np.int64, len(rows))
    lt = np.fromiter((r[3] for r in rows), np.int64, len(rows))
    v = np.array([[np.nan if x is None else x for x in r[2]] for r in rows], dtype=float)
    keep = np.ones(len(s), dtype=bool)
    keep[1:] = s[1:] != s[:-1]  # a sample appears once (duplicates: keep the first)
    return Series(s[keep], t[keep], v.reshape(len(rows), width)[keep], lt[keep])


def load_run(
    path: str | Path,
    *,
    want_state: bool = True,
    want_markers: bool = True,
    want_measured: bool = True,
) -> tuple[RunData, Any]:
    """Read a log. Returns (RunData, the open reader). InputError if not an armctl log."""
    from armctl.log.reader import open_log

    log = open_log(path)
    topics = log.topics()
    if TOPIC_COMMAND not in topics:
        what = "truncated before any pressure command" if log.truncated else "no /pressure/command"
        raise InputError(f"not an armctl run log ({what})", file=str(path))
    meta = log.metadata()
    run = meta.get("run", {})
    wanted = [TOPIC_COMMAND, TOPIC_STEP, TOPIC_CAPTURE]
    if want_measured:
        wanted.append(TOPIC_MEASURED)
    if want_state and TOPIC_STATE in topics:
        wanted.append(TOPIC_STATE)
    if want_markers and TOPIC_MARKERS in topics:
        wanted.append(TOPIC_MARKERS)
    cmd_rows: list[tuple[int, int, list[Any], int]] = []
    cmd_step: dict[int, int] = {}
    meas_rows: list[tuple[int, int, list[Any], int]] = []
    state_rows: list[tuple[int, int, list[Any], int]] = []
    mark_rows: dict[str, list[tuple[int, int, list[Any], int]]] = {}
    steps: list[dict[str, Any]] = []
    captures: list[dict[str, Any]] = []
    final = False
    bad = 0
    loads = json.loads
    n_ch = _n_channels(run)
    for m in log.iter_raw(wanted):
        try:  # every message's shape is checked (armctl.log.shapes): a bad one is skipped
            o = loads(m.data)
            tp = m.topic
            if tp == TOPIC_COMMAND:
                si = shapes.integer(shapes.mapping(o, tp).get("step_index", 0), "step_index")
                if si < 0:
                    final = True
                    continue
                if n_ch is None:
                    n_ch = len(o.get("kpa") or ()) or None
                s, t, kpa = shapes.sample_row(o, "kpa", n_ch or 0)
                cmd_rows.append((s, t, kpa, m.log_time_ns))
                cmd_step.setdefault(s, si)
            elif tp == TOPIC_MEASURED:
                s, t, kpa = shapes.sample_row(o, "kpa", n_ch or 0)
                meas_rows.append((s, t, kpa, m.log_time_ns))
            elif tp == TOPIC_STATE:
                if shapes.mapping(o, tp).get("source") == "measured":
                    if o.get("tip_mm") is None:
                        o = {**o, "tip_mm": [None, None, None]}
                    s, t, tip = shapes.sample_row(o, "tip_mm", 3, t_default=0)
                    state_rows.append((s, t, tip, m.log_time_ns))
            elif tp == TOPIC_MARKERS:
                s, t, items = shapes.markers(o)
                for name, pos in items:
                    mark_rows.setdefault(name, []).append((s, t, pos, m.log_time_ns))
            elif tp == TOPIC_STEP:
                steps.append(shapes.step(o))
            elif tp == TOPIC_CAPTURE:
                captures.append(shapes.capture(o))
        except (KeyError, TypeError, ValueError, AttributeError, RecursionError):
            bad += 1
    n_ch = n_ch or 0
    command = _series(cmd_rows, n_ch)
    step_arr = np.array([cmd_step[int(s)] for s in command.sample], dtype=np.int64)
    rate = _rate(run, command)
    notes: list[str] = []
    if bad:
        notes.append(f"{bad} message(s) could not be decoded or had the wrong shape; skipped")
    notes += [f"damaged log: {w}" for w in log.warnings]
    data = RunData(
        path=str(path),
        rate_hz=rate,
        n_channels=n_ch,
        command=command,
        command_step=step_arr,
        measured=_series(meas_rows, n_ch),
        steps=sorted(steps, key=lambda s: int(s.get("sample", 0))),
        captures=sorted(captures, key=lambda c: int(c.get("sample", 0))),
        markers={k: _series(v, 3) for k, v in mark_rows.items()},
        predicted_tip=_series(state_rows, 3) if state_rows else None,
        metadata=meta,
        truncated=bool(log.truncated),
        error=log.error,
        final_command=final,
        notes=notes,
    )
    return data, log


def _n_channels(run: dict[str, str]) -> int | None:
    try:
        n = int(run.get("n_channels") or 0)
    except ValueError:
        return None
    return n if 0 < n <= 64 else None


def _rate(run: dict[str, str], cmd: Series) -> float:
    try:
        r = float(run.get("rate_hz", "nan"))
        if np.isfinite(r) and r > 0:
            return r
    except ValueError:
        pass
    if len(cmd) > 1:
        ds = np.diff(cmd.sample)
        dt = np.diff(cmd.t_mono_ns)
        ok = ds > 0
        if ok.any():
            with np.errstate(all="ignore"):
                r = float(1e9 / np.median(dt[ok] / ds[ok]))
            if np.isfinite(r) and 0 < r <= 1e6:
                return r
    raise InputError("cannot tell the log's sample rate (no run metadata, < 2 samples)")


def sha256_of(path: str | Path) -> str:
    import hashlib

    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def skipped_summary(data: RunData) -> dict[str, Any]:
    """What a truncated log is missing, as far as can be told."""
    out: dict[str, Any] = {
        "truncated": data.truncated,
        "error": data.error,
        "notes": list(data.notes),
    }
    s = data.command.sample
    if len(s):
        gaps = int((s[-1] - s[0] + 1) - len(s))
        out["missing_samples_inside"] = gaps
        out["last_sample"] = int(s[-1])
    try:
        planned = int(data.metadata.get("run", {}).get("max_samples", "0"))
    except ValueError:
        planned = 0
    if planned and len(s) and data.truncated:
        out["planned_samples"] = planned
        out["samples_after_last"] = max(0, planned - int(s[-1]) - 1)
    if not data.final_command:
        out["notes"].append("the safe-state zero command is not in the log")
    return out
