"""Read what analysis and replay need from a run log, in one pass, as numpy arrays.

One path: every per-sample topic through :meth:`armctl.log.reader.Log.table` (binary
records mapped onto numpy in format 2; the same columns decoded from JSON by orjson for
format 1 logs), the protocol's steps and captures through :meth:`Log.read_json` (orjson).
Only the chunks of the topics asked for are decompressed.

Never modifies the log. A truncated or corrupt log yields what could be read, with
``truncated``/``error`` set and ``notes`` saying what was skipped.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from armctl.errors import InputError
from armctl.log import shapes
from armctl.log.reader import no_gc, open_log
from armctl.log.topics import SOURCE, marker_names, markers_layout
from armctl.model import Arm, arm_from_text, load_arm

TOPIC_COMMAND = "/pressure/command"
TOPIC_MEASURED = "/pressure/measured"
TOPIC_STEP = "/protocol/step"
TOPIC_CAPTURE = "/protocol/capture"
TOPIC_STATE = "/prediction/state"
TOPIC_MARKERS = "/markers/measured"
SOURCE_MEASURED = SOURCE["measured"]  # ArmState.source of a prediction from measured kPa
_SERIES = ("sample", "t_mono_ns", "kpa")  # the columns read of /pressure/measured
_STATE_FIELDS = ("sample", "t_mono_ns", "source", "ok", "tip_mm")  # of /prediction/state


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
    # segment k's predicted end ("s<k>_end", source measured); only with want_segment_ends
    predicted_ends: dict[str, Series] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    @property
    def complete_run(self) -> bool:
        return not self.truncated and "run_status" in self.metadata


Columns = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]  # sample, t_mono, values, log t
Table = dict[str, np.ndarray]  # a topic's columns (Log.columns): each its own contiguous array


def _columns(tb: Table, name: str, rows: np.ndarray | None = None) -> Columns:
    """(sample, t_mono_ns, values (n, k), log time) of a table's ``rows`` (a mask; None: all),
    each a contiguous array (searched many times later on; a view of the column where the
    rows are all or a first run of them; a uint64 ``sample`` is read as int64:
    :func:`_in_range` keeps it below 2**62)."""
    sel = _rows(rows, len(tb["sample"]))

    def col(f: str, dtype: Any) -> np.ndarray:
        a = tb[f]
        if a.dtype == np.uint64 and dtype is np.int64:
            a = a.view(np.int64)
        return np.ascontiguousarray(a[sel], dtype=dtype)

    v = col(name, float)
    return (
        col("sample", np.int64),
        col("t_mono_ns", np.int64),
        v.reshape(len(v), _width(tb, name)),
        col("log_time_ns", np.int64),
    )


def _rows(rows: np.ndarray | None, n: int) -> slice | np.ndarray:
    """The index of the mask ``rows`` (None: all) of ``n`` rows: a slice where the rows are
    all or a first run of them (the final safe-state command left out), else the mask."""
    if rows is None:
        return slice(None)
    k = int(np.count_nonzero(rows))
    if k == n or (k and rows[k - 1] and not rows[k:].any()):
        return slice(0, k)
    return rows


def _width(tb: Table, name: str) -> int:
    """The values per row of a table's column (a fixed array's length, else 1)."""
    return int(np.prod(tb[name].shape[1:], dtype=np.int64))


def _in_range(tb: Table) -> np.ndarray:
    """Rows whose sample and time fit the analysis' int64 arithmetic (a binary record's
    ``sample`` is uint64; a format 1 message was checked when it was decoded)."""
    s = tb["sample"]
    t = np.asarray(tb["t_mono_ns"], dtype=np.int64)
    lim = shapes.MAX_INT
    if not len(s) or (s.max() < lim and -lim < t.min() and t.max() < lim):  # as written
        return np.ones(len(s), dtype=bool)
    return (s < lim) & (np.abs(t) < lim)


def _series(cols: Columns, width: int, extra: np.ndarray | None = None) -> tuple[Series, Any]:
    """A Series sorted by sample, each sample once (duplicates: the first kept); ``extra``
    (a per-row column) comes back in the same order."""
    s, t, v, lt = cols
    n = len(s)
    if not n:
        empty = Series(
            np.zeros(0, np.int64),
            np.zeros(0, np.int64),
            np.zeros((0, width)),
            np.zeros(0, np.int64),
        )
        return empty, (None if extra is None else np.zeros(0, np.int64))
    if n == 1 or bool((s[1:] > s[:-1]).all()):  # as written: in order, each sample once
        return Series(s, t, v.reshape(n, width), lt), extra
    order = np.argsort(s, kind="stable")
    s = s[order]
    keep = np.ones(n, dtype=bool)
    keep[1:] = s[1:] != s[:-1]
    idx = order[keep]
    series = Series(s[keep], t[idx], v.reshape(n, width)[idx], lt[idx])
    return series, (None if extra is None else extra[idx])


class _Reading:
    """The tables of one log, the messages left out counted."""

    def __init__(self, log: Any) -> None:
        self.log = log
        self.bad = 0

    def table(self, topic: str, fields: tuple[str, ...]) -> tuple[Table, np.ndarray]:
        """The topic's columns (``fields`` and ``log_time_ns``: :meth:`Log.columns`, no table
        built between the chunks and the arrays) and the mask of its rows in range
        (:func:`_in_range`)."""
        tb = self.log.columns(topic, fields)
        ok = _in_range(tb)
        self.bad += int(len(ok) - np.count_nonzero(ok))
        return tb, ok


def load_run(
    path: str | Path,
    *,
    want_state: bool = True,
    want_markers: bool = True,
    want_measured: bool = True,
    want_segment_ends: bool = False,
    log: Any = None,
) -> tuple[RunData, Any]:
    """Read a log. Returns (RunData, the open reader). InputError if not an armctl log.

    ``log``: the log already opened (:func:`armctl.log.reader.open_log`) and not read yet.
    Messages of the wrong shape are left out and counted in ``notes``."""
    with no_gc():
        log = open_log(path) if log is None else log
        return _load_run(path, log, want_state, want_markers, want_measured, want_segment_ends)


def _load_run(
    path: str | Path,
    log: Any,
    want_state: bool,
    want_markers: bool,
    want_measured: bool,
    want_ends: bool,
) -> tuple[RunData, Any]:
    topics = log.topics()
    if TOPIC_COMMAND not in topics:
        what = "truncated before any pressure command" if log.truncated else "no /pressure/command"
        raise InputError(f"not an armctl run log ({what})", file=str(path))
    meta = log.metadata()
    run = meta.get("run", {})
    undecoded = log.undecoded
    rd = _Reading(log)
    cmd, ok = rd.table(TOPIC_COMMAND, ("sample", "t_mono_ns", "step_index", "kpa"))
    si = cmd["step_index"].astype(np.int64)
    final = bool((si[ok] < 0).any())
    keep = ok & (si >= 0)
    n_ch = _width(cmd, "kpa") if len(si) else (_n_channels(run) or 0)
    command, step_arr = _series(_columns(cmd, "kpa", keep), n_ch, si[keep])
    measured = _series(_columns(cmd, "kpa", np.zeros(len(si), bool)), n_ch)[0]
    if want_measured and TOPIC_MEASURED in topics:
        meas, ok = rd.table(TOPIC_MEASURED, _SERIES)
        if _width(meas, "kpa") == n_ch:
            measured = _series(_columns(meas, "kpa", None if ok.all() else ok), n_ch)[0]
        else:
            rd.bad += int(np.count_nonzero(ok))
    tip: Series | None = None
    ends: dict[str, Series] = {}
    if want_state and TOPIC_STATE in topics:
        tip, ends = _states(rd, want_ends)
    markers: dict[str, Series] = {}
    if want_markers and TOPIC_MARKERS in topics:
        markers = _markers(rd)
    got = log.read_json([TOPIC_STEP, TOPIC_CAPTURE])
    steps: list[dict[str, Any]] = []
    captures: list[dict[str, Any]] = []
    for dest, topic, check in (
        (steps, TOPIC_STEP, shapes.step),
        (captures, TOPIC_CAPTURE, shapes.capture),
    ):
        for o in got.get(topic, ([], []))[1]:
            try:
                dest.append(check(o))
            except shapes.BadShape:
                rd.bad += 1
    bad = rd.bad + log.undecoded - undecoded
    notes: list[str] = []
    if bad:
        notes.append(f"{bad} message(s) could not be decoded or had the wrong shape; skipped")
    notes += [f"damaged log: {w}" for w in log.warnings]
    data = RunData(
        path=str(path),
        rate_hz=_rate(run, command, path),
        n_channels=n_ch,
        command=command,
        command_step=step_arr,
        measured=measured,
        steps=sorted(steps, key=lambda s: int(s.get("sample", 0))),
        captures=sorted(captures, key=lambda c: int(c.get("sample", 0))),
        markers=markers,
        predicted_tip=tip if tip is not None and len(tip) else None,
        predicted_ends=ends,
        metadata=meta,
        truncated=bool(log.truncated),
        error=log.error,
        final_command=final,
        notes=notes,
    )
    return data, log


def _states(rd: _Reading, want_ends: bool) -> tuple[Series, dict[str, Series]]:
    """The measured tips (NaN where there is no prediction) and, with ``want_ends``, each
    segment's predicted end ("s<k>_end")."""
    tb, rows = rd.table(TOPIC_STATE, _STATE_FIELDS + (("end_mm",) if want_ends else ()))
    rows &= tb["source"] == SOURCE_MEASURED
    cols = _columns(tb, "tip_mm", rows)
    ok = tb["ok"][rows].astype(bool)
    if not ok.all():
        cols[2][~ok] = np.nan
    tip = _series(cols, 3)[0]
    ends: dict[str, Series] = {}
    if want_ends and rows.any():
        end = np.ascontiguousarray(tb["end_mm"][rows], dtype=float).reshape(len(ok), -1, 3)
        s, t, _, lt = cols
        for k in range(end.shape[1]):
            v = end[:, k, :].copy()
            v[~ok] = np.nan
            ends[f"s{k + 1}_end"] = _series((s, t, v, lt), 3)[0]
    return tip, ends


def _markers(rd: _Reading) -> dict[str, Series]:
    """Marker name -> positions (NaN where not seen), the names those of the topic's layout
    (:func:`armctl.log.topics.markers_layout`)."""
    tb, rows = rd.table(TOPIC_MARKERS, ("sample", "t_mono_ns", "position_mm"))
    lay = markers_layout(rd.log)  # after the table: a format-1 log's is the table's
    s, t, pos, lt = _columns(tb, "position_mm", None if rows.all() else rows)
    pos = pos.reshape(len(s), _width(tb, "position_mm") // 3, 3)
    names = marker_names(lay) if lay is not None and len(s) else []
    return {n: _series((s, t, pos[:, i, :], lt), 3)[0] for i, n in enumerate(names)}


def _n_channels(run: dict[str, str]) -> int | None:
    try:
        n = int(run.get("n_channels") or 0)
    except ValueError:
        return None
    return n if 0 < n <= 64 else None


def _rate(run: dict[str, str], cmd: Series, path: str | Path) -> float:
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
    raise InputError(
        "cannot tell the log's sample rate (no run metadata, < 2 samples)", file=str(path)
    )


def recorded_arm(log: Any, arm_path: str | Path | None = None) -> Arm:
    """The arm a run used: ``arm_path`` if given, else the log's ``arm/`` attachment, else
    the built-in arm (also when the attachment does not load: an InputError's text would
    name the attachment, but a log must stay readable)."""
    if arm_path is not None:
        return load_arm(arm_path)
    for a in log.attachments():
        if a.name.startswith("arm/"):
            try:
                return arm_from_text(a.text(), f"{log.path}:{a.name}")
            except InputError:
                break
    return load_arm(None)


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
