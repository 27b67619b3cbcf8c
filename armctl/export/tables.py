"""One log's tables: what will be exported (from the summary alone) and reading them.

Every topic is one table named after it (:func:`armctl.export.names.table_name`); each starts
with ``log_time_ns`` (int64, exact) and ``t_s`` (float64, seconds from the run's start: the
``run`` metadata's ``start_wall_ns``, else the first message). Per-sample topics (the binary
ones, and the pressure topics of format 1 logs) are read as columns by ``Log.columns``; every
other topic is JSON, read in one pass and flattened (:mod:`armctl.export.flatten`).

The protocol-step table also says when each step ends (``end_log_time_ns``, ``end_t_s``: the
next step's start, the last step's at the log's end), so a sample joins to its step by time
(or by ``step_index``, which the pressure tables carry).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from armctl.errors import InputError
from armctl.export import flatten
from armctl.export.names import table_name, unique
from armctl.log.indexed import ALL_TIMES
from armctl.log.json_reads import loads_many, no_gc, try_loads
from armctl.log.topics import markers_layout

STEP_TOPIC = "/protocol/step"
TIME_COLUMNS = ("log_time_ns", "t_s")
SPARE_NS = 1_000_000  # a window's span of log times, widened (Window.span)


@dataclass(frozen=True)
class TablePlan:
    name: str  # table name: a MATLAB identifier, unique in the export of one log
    topic: str
    schema: str
    count: int  # messages in the log (before a --start/--end window)
    row_bytes: int  # bytes per row when known from a fixed layout, else 0


def _ns(t0_ns: int, s: float | None, spare: int, default: int) -> int:
    """``t0_ns`` + ``s`` seconds + ``spare`` ns, within int64 (``s`` None: ``default``)."""
    if s is None:
        return default
    off = int(min(max(s * 1e9, -9.2e18), 9.2e18))  # inf and 1e300 too
    return min(max(t0_ns + off + spare, ALL_TIMES[0]), ALL_TIMES[1])


@dataclass(frozen=True)
class Window:
    start_s: float | None = None
    end_s: float | None = None

    def span(self, t0_ns: int) -> tuple[int, int] | None:
        """The log times (ns, both ends included, within int64) that hold every message
        :meth:`mask` keeps, with 1 ms to spare (``t_s`` is a float): the reader skips the
        chunks outside it. None: no window; a NaN bound, which :meth:`mask` keeps nothing
        of, an empty span."""
        if self.start_s is None and self.end_s is None:
            return None
        if self.start_s != self.start_s or self.end_s != self.end_s:  # NaN
            return (1, 0)
        lo = _ns(t0_ns, self.start_s, -SPARE_NS, ALL_TIMES[0])
        hi = _ns(t0_ns, self.end_s, SPARE_NS, ALL_TIMES[1])
        return lo, hi

    def mask(self, t_s: np.ndarray) -> np.ndarray | None:
        if self.start_s is None and self.end_s is None:
            return None
        keep = np.ones(len(t_s), dtype=bool)
        if self.start_s is not None:
            keep &= t_s >= self.start_s
        if self.end_s is not None:
            keep &= t_s <= self.end_s
        return keep


def plan_tables(log: Any, topics: list[str] | None = None) -> list[TablePlan]:
    """The tables of ``log`` (every topic, or ``topics`` in that order): summary only. A topic
    the log does not have is an InputError listing those it has."""
    info = log.topics()
    if topics is None:
        chosen = sorted(info)
    else:
        missing = [t for t in topics if t not in info]
        if missing:
            raise InputError(
                f"the log has no topic {', '.join(missing)} (it has: {', '.join(sorted(info))})",
                file=str(log.path),
                field="--topics",
            )
        chosen = list(dict.fromkeys(topics))
    taken: set[str] = {"meta"}
    out = []
    for topic in chosen:
        ti = info[topic]
        lay = log.layout(topic)
        row = 0 if lay is None else 8 + lay.length
        name = unique(table_name(topic), taken)
        out.append(TablePlan(name, topic, ti.schema_name, ti.count, row))
    return out


def run_start_ns(log: Any) -> int:
    """The run's start (``run`` metadata ``start_wall_ns``), else the first message's time."""
    text = log.metadata().get("run", {}).get("start_wall_ns", "")
    if text.isdigit():
        return int(text)
    return int(log.start_ns or 0)


def channels_of(log: Any, topic: str) -> list[str]:
    """The chamber names of a topic (its channel's ``channels`` metadata, else the run's)."""
    ti = log.topics().get(topic)
    text = (ti.metadata.get("channels") if ti is not None else None) or log.metadata().get(
        "run", {}
    ).get("channels", "")
    return [c for c in text.split(",") if c]


MARKER_SCHEMAS = ("armctl.Markers", "armctl/msg/Markers")


def _described(log: Any, plan: TablePlan) -> tuple[list[str], dict[str, str], dict[str, str]]:
    """What a per-sample topic's layout says of its fields: its constant strings' ``names``
    (split at commas), the other constant strings, and each field's doc (what its elements
    are: :func:`armctl.export.flatten.from_structured`). A format 1 topic's layout is the one
    its table was read with (markers: derived from the messages)."""
    if plan.schema in MARKER_SCHEMAS:  # the stored layout, or one derived from the messages
        lay = markers_layout(log, plan.topic)
    else:
        lay = log.layout(plan.topic) or log.format1_layouts.get(plan.topic)
    if lay is None:
        return [], {}, {}
    strings = dict(lay.strings)
    names = [n for n in strings.pop("names", "").split(",") if n]
    return names, strings, {f.name: f.doc for f in lay.fields}


def _with_time(times: np.ndarray, cols: flatten.Columns, t0: int) -> flatten.Columns:
    lt = np.asarray(times, dtype=np.int64)
    out: flatten.Columns = {"log_time_ns": lt, "t_s": (lt - np.int64(t0)) / 1e9}
    out.update((k, v) for k, v in cols.items() if k not in TIME_COLUMNS)
    return out


def _step_ends(cols: flatten.Columns, end_ns: int | None, t0: int) -> None:
    lt = cols["log_time_ns"]
    ends = np.empty(len(lt), dtype=np.int64)
    if len(lt):
        ends[:-1] = lt[1:]
        ends[-1] = max(int(lt[-1]), int(end_ns or lt[-1]))
    cols["end_log_time_ns"] = ends
    cols["end_t_s"] = (ends - np.int64(t0)) / 1e9


JSON_BATCH = 16384  # messages decoded and flattened at a time (memory: not a whole topic)


def _decoded_part(log: Any, times: list[int], datas: list[bytes]) -> tuple[Any, flatten.Columns]:
    with no_gc():
        objs, bad = loads_many(datas)
        if bad:  # keep times and objects paired: one by one
            pairs = [(t, try_loads(d)) for t, d in zip(times, datas, strict=True)]
            kept = [(t, o) for t, o in pairs if o is not None]
            times, objs = [k[0] for k in kept], [k[1] for k in kept]
            log.undecoded += bad
        return np.asarray(times, dtype=np.int64), flatten.from_json(objs, TIME_COLUMNS)


def json_columns(
    log: Any, topic: str, span: tuple[int, int] | None = None
) -> tuple[np.ndarray, flatten.Columns]:
    """(log times, columns) of a JSON topic (its messages in ``span``, as ``Log.iter_raw``
    takes it), decoded and flattened :data:`JSON_BATCH` messages at a time and joined
    (:func:`armctl.export.flatten.concat`)."""
    parts: list[tuple[Any, flatten.Columns]] = []
    times: list[int] = []
    datas: list[bytes] = []
    for m in log.iter_raw([topic], span=span):
        times.append(m.log_time_ns)
        datas.append(m.data)
        if len(datas) >= JSON_BATCH:
            parts.append(_decoded_part(log, times, datas))
            times, datas = [], []
    if datas or not parts:
        parts.append(_decoded_part(log, times, datas))
    all_times = np.concatenate([p[0] for p in parts])
    return all_times, flatten.concat([(len(p[0]), p[1]) for p in parts])


def _cut(cols: flatten.Columns, keep: np.ndarray | None) -> flatten.Columns:
    return cols if keep is None else {k: v[keep] for k, v in cols.items()}


def read_tables(
    log: Any, plans: list[TablePlan], window: Window = Window(), progress: Any = None
) -> dict[str, flatten.Columns]:
    """table name -> columns for every plan, in plan order; ``progress(done, total)`` after
    each table."""
    t0 = run_start_ns(log)
    # only the window's chunks are read, but for the steps: a step begun before the window
    # is kept while it lasts into it, and each step ends where the next begins
    span = window.span(t0)
    json_topics = []
    got: dict[str, flatten.Columns] = {}
    for p in plans:
        try:
            # each field its own array: pyarrow takes them as they are
            arr = log.columns(p.topic, span=None if p.topic == STEP_TOPIC else span)
        except InputError:  # not a per-sample topic: JSON, read below
            json_topics.append(p.topic)
            continue
        names, constants, docs = _described(log, p)
        cols = flatten.from_structured(arr, channels_of(log, p.topic), names, constants, docs)
        got[p.topic] = _with_time(cols.pop("log_time_ns"), cols, t0)
    for topic in json_topics:
        # a JSON table's columns are its messages' (their union): a small topic (the steps,
        # captures, events) is read whole, so a window keeps the log's columns; a big one (a
        # long run's 3D topics: messages of one shape) only in the window, unless the window
        # holds none of its messages
        whole = topic == STEP_TOPIC or log.topics()[topic].count <= JSON_BATCH
        times, cols = json_columns(log, topic, None if whole else span)
        if span is not None and not whole and not len(times):
            times, cols = json_columns(log, topic)  # its columns, no row of the window
        got[topic] = _with_time(times, cols, t0)
    out: dict[str, flatten.Columns] = {}
    for i, p in enumerate(plans):
        cols = got[p.topic]
        if p.topic == STEP_TOPIC:
            _step_ends(cols, log.end_ns, t0)
            keep = None
            if window.start_s is not None or window.end_s is not None:
                lo = -np.inf if window.start_s is None else window.start_s
                hi = np.inf if window.end_s is None else window.end_s
                keep = (cols["end_t_s"] >= lo) & (cols["t_s"] <= hi)
        else:
            keep = window.mask(cols["t_s"])
        out[p.name] = _cut(cols, keep)
        if progress is not None:
            progress(i + 1, len(plans))
    return out
