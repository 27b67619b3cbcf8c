"""Read what analysis and replay need from a run log, in one pass, as numpy arrays.

Only the chunks of the topics asked for are decompressed; each topic is decoded in one
orjson call (:meth:`armctl.log.reader.Log.read_json`).

Never modifies the log. A truncated or corrupt log yields what could be read, with
``truncated``/``error`` set and ``skipped`` describing what is missing.
"""

from __future__ import annotations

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
    # segment k's predicted end ("s<k>_end", source measured); only with want_segment_ends
    predicted_ends: dict[str, Series] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    @property
    def complete_run(self) -> bool:
        return not self.truncated and "run_status" in self.metadata


Columns = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]  # sample, t_mono, values, log t


def _columns(
    lt: list[int], objs: list[Any], key: str, keep: np.ndarray | None = None, t_default: Any = None
) -> Columns:
    """(sample, t_mono_ns, values, log time) of decoded messages (``keep``: a row mask)."""
    if keep is not None:
        objs = [o for o, k in zip(objs, keep.tolist(), strict=True) if k]
        lt = [t for t, k in zip(lt, keep.tolist(), strict=True) if k]
    s = np.array([o["sample"] for o in objs], dtype=np.int64)
    if t_default is None:
        t = np.array([o["t_mono_ns"] for o in objs], dtype=np.int64)
    else:
        t = np.array([o.get("t_mono_ns", t_default) for o in objs], dtype=np.int64)
    v = np.array([o[key] for o in objs], dtype=float)  # None -> NaN
    return s, t, v, np.array(lt, dtype=np.int64)


def _state_columns(lt: list[int], objs: list[Any]) -> Columns:
    """The measured tips of decoded ArmStates (null or empty ``tip_mm``: NaN); KeyError when
    a measured state has no ``tip_mm`` key (cut before it: another key order)."""
    rows = [i for i, o in enumerate(objs) if o.get("source") == "measured"]
    mine = [objs[i] for i in rows]
    nan3 = [None, None, None]
    return (
        np.array([o["sample"] for o in mine], dtype=np.int64),
        np.array([o.get("t_mono_ns", 0) for o in mine], dtype=np.int64),
        np.array([o["tip_mm"] or nan3 for o in mine], dtype=float),
        np.array(lt, dtype=np.int64)[rows] if rows else np.zeros(0, np.int64),
    )


def _rows_columns(rows: list[tuple[int, int, list[Any], int]], width: int = 0) -> Columns:
    return (
        np.array([r[0] for r in rows], dtype=np.int64),
        np.array([r[1] for r in rows], dtype=np.int64),
        np.array([r[2] for r in rows], dtype=float).reshape(len(rows), -1 if rows else width),
        np.array([r[3] for r in rows], dtype=np.int64),
    )


def _columns_ok(cols: Columns, width: int | None) -> bool:
    """A fast-path column set has the documented shape (else: row by row)."""
    s, t, v, _ = cols
    if not len(s):  # a topic not asked for (or empty): nothing to check
        return True
    if v.ndim != 2 or (width is not None and len(s) and v.shape[1] != width):
        return False
    if len(s) and (s.min() < 0 or np.abs(t).max() >= shapes.MAX_INT):
        return False
    return bool(np.isfinite(v[~np.isnan(v)]).all())


def _markers_columns(lt: list[int], objs: list[Any]) -> dict[str, Columns] | None:
    """Marker name -> columns when every message names the same markers in the same order
    (the usual log) and has the documented shape; None otherwise (then message by message)."""
    if not objs:
        return {}
    try:
        names = [m["name"] for m in objs[0]["markers"]]
        if not all(isinstance(n, str) for n in names) or len(set(names)) != len(names):
            return None
        if any([m["name"] for m in o["markers"]] != names for o in objs):
            return None
        k = len(names)
        pos = np.array(
            [[m["position_mm"] for m in o["markers"]] for o in objs], dtype=float
        ).reshape(len(objs), k, 3)
        s = np.array([o["sample"] for o in objs], dtype=np.int64)
        t = np.array([o["t_mono_ns"] for o in objs], dtype=np.int64)
    except (KeyError, TypeError, ValueError, AttributeError, OverflowError):
        return None
    lts = np.array(lt, dtype=np.int64)
    cols = {n: (s, t, pos[:, i, :], lts) for i, n in enumerate(names)}
    if not all(_columns_ok(c, 3) for c in cols.values()):
        return None
    return cols


def _table_columns(tb: np.ndarray, command: bool) -> tuple[Columns, np.ndarray]:
    """(sample, t_mono_ns, kpa, log time) of a pressure topic's table, and its step indices
    (commands; zeros for the measured topic)."""
    cols = (
        tb["sample"].astype(np.int64),
        tb["t_mono_ns"].astype(np.int64),
        np.ascontiguousarray(tb["kpa"], dtype=float),
        tb["log_time_ns"].astype(np.int64),
    )
    si = tb["step_index"].astype(np.int64) if command else np.zeros(len(tb), np.int64)
    return cols, si


def _rows_slowly(
    decoded: Any, n_ch: int | None, tables: dict[str, Any] | None = None
) -> tuple[Any, Columns, Columns, bool, int]:
    """The columns message by message, each message's shape checked (armctl.log.shapes),
    skipping (and counting) the malformed ones (binary topics come from ``tables``)."""
    tables = tables or {}
    cmd, steps, meas, state = [], [], [], []
    final, bad = False, 0
    for t, o in zip(*decoded(TOPIC_COMMAND), strict=True):
        try:
            si = shapes.integer(shapes.mapping(o, "command").get("step_index", 0), "step_index")
            if si < 0:
                final = True
                continue
            if n_ch is None:
                n_ch = len(o.get("kpa") or ()) or None
            s, tm, kpa = shapes.sample_row(o, "kpa", n_ch or 0)
            cmd.append((s, tm, kpa, t))
            steps.append(si)
        except (KeyError, TypeError, ValueError, AttributeError, OverflowError):
            bad += 1
    for t, o in zip(*decoded(TOPIC_MEASURED), strict=True):
        try:
            s, tm, kpa = shapes.sample_row(o, "kpa", n_ch or 0)
            meas.append((s, tm, kpa, t))
        except (KeyError, TypeError, ValueError, AttributeError, OverflowError):
            bad += 1
    for t, o in zip(*decoded(TOPIC_STATE), strict=True):
        try:
            if shapes.mapping(o, "state").get("source") == "measured":
                if o.get("tip_mm") is None:
                    o = {**o, "tip_mm": [None, None, None]}
                state.append((*shapes.sample_row(o, "tip_mm", 3, t_default=0), t))
        except (KeyError, TypeError, ValueError, AttributeError, OverflowError):
            bad += 1
    cmd_cols: Any = (_rows_columns(cmd), np.array(steps, dtype=np.int64))
    if TOPIC_COMMAND in tables:
        cols, si = tables[TOPIC_COMMAND]
        final, keep = bool((si < 0).any()), si >= 0
        cmd_cols = (tuple(c[keep] for c in cols), si[keep])
    meas_cols = tables[TOPIC_MEASURED][0] if TOPIC_MEASURED in tables else _rows_columns(meas)
    return (cmd_cols, meas_cols, _rows_columns(state), final, bad)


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
    order = np.argsort(s, kind="stable")
    s = s[order]
    keep = np.ones(n, dtype=bool)
    keep[1:] = s[1:] != s[:-1]
    idx = order[keep]
    series = Series(s[keep], t[idx], v.reshape(n, width)[idx], lt[idx])
    return series, (None if extra is None else extra[idx])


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

    The per-sample topics are first read through the compact layouts of
    :mod:`armctl.log.fastjson` (no message decoded one by one); if any message does not fit
    them, or anything else is not as the usual log has it, the log is read again from the
    start the general way (each message decoded and checked), so the result never depends on
    which way was taken."""
    from armctl.log.reader import no_gc, open_log

    with no_gc():
        log = open_log(path) if log is None else log
        if log.indexed:
            try:
                return _load_run(
                    path, log, want_state, want_markers, want_measured, want_segment_ends, True
                )
            except _NoFast:
                log = open_log(path)  # afresh: nothing read, warned or counted yet
        return _load_run(
            path, log, want_state, want_markers, want_measured, want_segment_ends, False
        )


class _NoFast(Exception):
    """The compact layouts do not hold for this log: read it the general way."""


def _load_run(
    path: str | Path,
    log: Any,
    want_state: bool,
    want_markers: bool,
    want_measured: bool,
    want_ends: bool,
    fast: bool,
) -> tuple[RunData, Any]:
    from armctl.log import fastjson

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
    # the measured tip is all analysis needs of a state, unless the segment ends are asked for:
    # decode up to its segments
    # (and only the measured ones are decoded)
    cut = not want_ends and TOPIC_STATE in wanted
    # binary (format 2) pressure topics: read as columns, exactly as written
    tables = {
        t: _table_columns(log.table(t), t == TOPIC_COMMAND)
        for t in (TOPIC_COMMAND, TOPIC_MEASURED)
        if t in wanted and log.layout(t) is not None
    }
    wanted = [t for t in wanted if t not in tables]
    specs: dict[str, Any] = {}
    marker_names: list[list[str]] = []
    if fast:

        def fixed(layout: fastjson.Layout) -> Any:
            return lambda _first: layout

        def markers_spec(first: bytes) -> Any:
            names = fastjson.marker_names(first)
            if names is not None:
                marker_names.append(names)
            return fastjson.markers_layout(first)

        if TOPIC_COMMAND in wanted:
            specs[TOPIC_COMMAND] = fixed(fastjson.COMMANDS)
        if TOPIC_MEASURED in wanted:
            specs[TOPIC_MEASURED] = fixed(fastjson.MEASURED)
        if cut:
            specs[TOPIC_STATE] = fixed(fastjson.STATE_TIPS)
        if TOPIC_MARKERS in wanted:
            specs[TOPIC_MARKERS] = markers_spec
    got, quick = log.read_columns(
        wanted,
        until={TOPIC_STATE: b',"segments":'} if cut else {},
        having={TOPIC_STATE: b'"source":"measured"'} if cut else {},
        fast=specs,
    )
    if any(v is None for v in quick.values()):
        raise _NoFast
    state_cols: Columns | None
    if TOPIC_STATE in quick:
        state_cols = quick[TOPIC_STATE]
    else:
        try:
            state_cols = _state_columns(*got.get(TOPIC_STATE, ([], [])))
            if cut and state_cols is not None and not len(state_cols[0]):
                state_cols = None  # none found that way: look at every state
        except (KeyError, TypeError, ValueError, AttributeError, OverflowError):
            state_cols = None
        if cut and state_cols is None:  # another key order or spacing, an odd message: whole
            got[TOPIC_STATE] = log.read_json([TOPIC_STATE])[TOPIC_STATE]
    bad = log.undecoded

    def decoded(topic: str) -> tuple[list[int], list[Any]]:
        return got.get(topic, ([], []))

    final = False
    n_ch0 = _n_channels(run)
    try:  # the fast path: whole columns at once
        if TOPIC_COMMAND in tables:
            cols, si = tables[TOPIC_COMMAND]
            final = bool((si < 0).any())
            keep = si >= 0
            cmd_cols = (tuple(c[keep] for c in cols), si[keep])
        elif TOPIC_COMMAND in quick:
            s, t, si, v, lt = quick[TOPIC_COMMAND]
            keep = si >= 0
            if not keep.any():
                raise _NoFast
            final = bool((si < 0).any())
            cmd_cols = ((s[keep], t[keep], v[keep], lt[keep]), si[keep])
        else:
            lt, objs = decoded(TOPIC_COMMAND)
            si = np.array([o.get("step_index", 0) for o in objs], dtype=np.int64)
            final = bool((si < 0).any())
            keep = si >= 0
            cmd_cols = (_columns(lt, objs, "kpa", keep), si[keep])
        if TOPIC_MEASURED in tables:
            meas_cols = tables[TOPIC_MEASURED][0]
        elif TOPIC_MEASURED in quick:
            s, t, v, lt = quick[TOPIC_MEASURED]
            meas_cols = (s, t, v, lt)
        else:
            meas_cols = _columns(*decoded(TOPIC_MEASURED), "kpa")
        if state_cols is None:
            state_cols = _state_columns(*decoded(TOPIC_STATE))
        if not (
            _columns_ok(cmd_cols[0], n_ch0)
            and _columns_ok(meas_cols, n_ch0 or cmd_cols[0][2].shape[-1])
            and _columns_ok(state_cols, 3)
        ):
            raise ValueError("a message of the wrong shape")
    except (KeyError, TypeError, ValueError, AttributeError, OverflowError):
        if fast:
            raise _NoFast from None
        cmd_cols = meas_cols = state_cols = None
    if TOPIC_MARKERS in quick:
        s, t, pos, lt = quick[TOPIC_MARKERS]
        names = marker_names[0]
        if len(set(names)) != len(names):
            raise _NoFast
        mark_fast: dict[str, Columns] | None = {
            n: (s, t, pos[:, i, :], lt) for i, n in enumerate(names)
        }
        if not all(_columns_ok(c, 3) for c in mark_fast.values()):  # type: ignore[union-attr]
            raise _NoFast
    else:
        mark_fast = _markers_columns(*decoded(TOPIC_MARKERS))
        if fast and mark_fast is None:
            raise _NoFast
    mark_rows: dict[str, list[tuple[int, int, list[Any], int]]] = {}
    for t, o in zip(*decoded(TOPIC_MARKERS), strict=True) if mark_fast is None else ():
        try:
            sm, tm, items = shapes.markers(o)
            for name, pos in items:
                mark_rows.setdefault(name, []).append((sm, tm, pos, t))
        except (KeyError, TypeError, ValueError, AttributeError, OverflowError):
            bad += 1
    end_rows: dict[str, list[tuple[int, int, list[Any], int]]] = {}
    for t, o in zip(*decoded(TOPIC_STATE), strict=True) if want_ends else ():
        try:
            if o.get("source") != "measured":
                continue
            sm = shapes.integer(o.get("sample"), "sample", 0)
            tm = shapes.integer(o.get("t_mono_ns", 0), "t_mono_ns")
            for k, seg in enumerate(o.get("segments") or []):
                end = shapes.mapping(seg, "segment").get("end_mm")
                end = [np.nan] * 3 if end is None else shapes.vector(end, 3, "end_mm")
                end_rows.setdefault(f"s{k + 1}_end", []).append((sm, tm, end, t))
        except (KeyError, TypeError, ValueError, AttributeError, OverflowError):
            bad += 1
    steps, captures = [], []
    for dest, topic, check in (
        (steps, TOPIC_STEP, shapes.step),
        (captures, TOPIC_CAPTURE, shapes.capture),
    ):
        for o in decoded(topic)[1]:
            try:
                dest.append(check(o))
            except shapes.BadShape:
                bad += 1
    if cmd_cols is None:  # an odd message somewhere: row by row, skipping what is wrong
        cmd_cols, meas_cols, state_cols, final, n_bad = _rows_slowly(decoded, n_ch0, tables)
        bad += n_bad
    n_ch = n_ch0 or (cmd_cols[0][2].shape[1] if len(cmd_cols[0][0]) else 0)
    command, step_arr = _series(cmd_cols[0], n_ch, cmd_cols[1])
    measured_s, _ = _series(meas_cols, n_ch)
    state_s, _ = _series(state_cols, 3)
    rate = _rate(run, command, path)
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
        measured=measured_s,
        steps=sorted(steps, key=lambda s: int(s.get("sample", 0))),
        captures=sorted(captures, key=lambda c: int(c.get("sample", 0))),
        markers=(
            {k: _series(_rows_columns(v), 3)[0] for k, v in mark_rows.items()}
            if mark_fast is None
            else {k: _series(c, 3)[0] for k, c in mark_fast.items()}
        ),
        predicted_tip=state_s if len(state_s) else None,
        predicted_ends={k: _series(_rows_columns(v), 3)[0] for k, v in end_rows.items()},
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
