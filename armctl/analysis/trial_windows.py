"""Which samples make a trial: windows from a log's capture marks and protocol steps.

Every capture mark is a trial. Its window starts at the mark and covers the still period
that follows (the capture's own segment and the hold segments of the same protocol step
after it, pressures unchanged), at most ``window_s`` long. When that still period is shorter
than one tracker period (``min_samples``: a one-sample capture right after a hand-written
``hold``, markers at 50 Hz, samples at 100 Hz), the window also takes the still period that
ends at the mark (the hold or settle before it, at the same command), up to ``window_s`` in
all: so a capture in demo.yaml's pattern (hold, then capture) always holds marker samples.

A capture's level is its ``level_kpa`` tag (a sweep point), else what was commanded at the
mark (:func:`assign_chambers`). Without any capture mark, the last ``window_s`` of every
hold/settle step that carries a ``level_kpa`` tag (rest and vent phases excluded) is a trial.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from armctl.analysis.logdata import TOPIC_MARKERS, load_run
from armctl.analysis.marker_lengths import segment_marker_names
from armctl.errors import InputError

LEVEL_DECIMALS = 3  # commanded levels are grouped to 0.001 kPa


def check_window_s(window_s: float) -> float:
    """``--window-s`` (analyze, compare-arms, calibrate): a finite time > 0 s, else
    InputError."""
    if not (np.isfinite(window_s) and window_s > 0):
        raise InputError(f"must be > 0 s, got {window_s!r}", field="--window-s")
    return float(window_s)


@dataclass
class Window:
    start: int
    end: int  # exclusive
    level_kpa: float | None  # None: not tagged, taken from the commands (assign_chambers)
    repetition: int | None
    label: str
    tags: dict[str, Any]
    chambers: tuple[str, ...] = ()
    mark: int | None = None  # the capture mark's sample
    levels_kpa: tuple[float, ...] = ()  # commanded level of each of ``chambers`` at the mark
    level_tagged: bool = True  # level_kpa came from a tag (else from the commands)


_STILL = ("hold", "settle", "capture")
_MOVING_PHASES = ("rest", "vent", "rise")


def _level(tags: dict[str, Any] | None) -> float | None:
    if not tags:
        return None
    v = tags.get("level_kpa")
    try:
        return None if v is None else float(v)
    except (TypeError, ValueError):
        return None


def _rep(tags: dict[str, Any]) -> int | None:
    v = tags.get("repetition")
    try:
        return None if v is None else int(v)
    except (TypeError, ValueError):
        return None


def _still(step: dict[str, Any]) -> bool:
    tags = step.get("tags") or {}
    return step.get("kind") in _STILL and tags.get("phase") not in _MOVING_PHASES


def tracker_period_samples(markers: Any, rate_hz: float, meta_rate_hz: str | None) -> int:
    """One tracker period in samples, as the log has it: the longest of the marker channel's
    ``rate_hz`` metadata (the fake tracker writes it) and the spacing of 99 % of the marker
    samples (a tracker on its own clock gives 1-3 samples between markers at 50 Hz and
    100 Hz)."""
    try:
        hz = float(meta_rate_hz) if meta_rate_hz else math.nan
    except ValueError:
        hz = math.nan
    period = max(1, math.ceil(rate_hz / hz - 1e-9)) if math.isfinite(hz) and hz > 0 else 1
    s = np.asarray(markers.sample, dtype=np.int64)
    if len(s) > 1 and not (s[1:] > s[:-1]).all():  # a Series is sorted, each sample once
        s = np.unique(s)
    if len(s) > 1:
        period = max(period, _ceil_quantile(np.diff(s), 0.99))
    return period


def _ceil_quantile(d: np.ndarray, q: float) -> int:
    """``ceil(np.quantile(d, q))`` of integers by one partition (np.quantile's linear rule;
    np.quantile itself imports numpy.ma, ~10 ms of analyze's start-up)."""
    k = q * (len(d) - 1)
    lo = int(k)
    hi = min(lo + 1, len(d) - 1)
    part = np.partition(d, [lo, hi])
    a, b = int(part[lo]), int(part[hi])
    return math.ceil(a + (k - lo) * (b - a))


def trial_windows(
    steps: Sequence[dict[str, Any]],
    captures: Sequence[dict[str, Any]],
    rate_hz: float,
    n_samples_total: int,
    window_s: float = 0.2,
    *,
    min_samples: int = 1,
) -> list[Window]:
    """Sample windows for the trials (see the module doc).

    ``steps`` are ``armctl.ProtocolStep`` objects (sample, n_samples, step_index, tags),
    ``captures`` ``armctl.Capture`` objects, both in log order. ``min_samples``: one tracker
    period in samples (a window is never shorter unless the still period is).
    """
    min_samples = max(1, int(min_samples))
    win = max(1, int(round(window_s * rate_hz)), min_samples)
    steps = sorted(steps, key=lambda s: int(s.get("sample", 0)))
    # a step's actual end: the next step's start (a settle may end early), else its n_samples
    ends: list[int] = []
    for i, s in enumerate(steps):
        start = int(s.get("sample", 0))
        planned = start + max(1, int(s.get("n_samples", 1) or 1))
        nxt = int(steps[i + 1].get("sample", planned)) if i + 1 < len(steps) else planned
        ends.append(min(planned, nxt) if i + 1 < len(steps) else min(planned, n_samples_total))
    by_index: dict[int, tuple[dict[str, Any], int]] = {}
    for s, e in zip(steps, ends, strict=True):
        by_index.setdefault(int(s.get("step_index", -1)), (s, e))

    out: list[Window] = []
    if captures:
        spans = (
            np.array([int(s.get("sample", 0)) for s in steps], dtype=np.int64),
            np.array(ends, dtype=np.int64),
        )
        for c in captures:
            tags = _merged_tags(c, by_index)
            mark = int(c.get("sample", 0))
            at = _step_at(spans, mark)
            after = _still_end(steps, ends, at, mark, int(c.get("step_index", -1)))
            end = max(mark + 1, min(after, mark + win))
            start = mark
            if end - mark < min_samples and at is not None:
                start = max(_still_start(steps, at), end - win)
            lv = _level(tags)
            out.append(
                Window(
                    start,
                    end,
                    lv,
                    _rep(tags),
                    str(c.get("label", "")),
                    tags,
                    mark=mark,
                    level_tagged=lv is not None,
                )
            )
        return out
    for s, e in zip(steps, ends, strict=True):
        tags = dict(s.get("tags") or {})
        lv = _level(tags)
        if lv is None or s.get("kind") not in (None, "hold", "settle", "capture"):
            continue
        if tags.get("phase") in _MOVING_PHASES:
            continue
        start = max(int(s.get("sample", 0)), e - win)
        if e > start:
            out.append(Window(start, e, lv, _rep(tags), str(s.get("label", "")), tags))
    return out


def _still_end(
    steps: Sequence[dict[str, Any]], ends: Sequence[int], i: int | None, sample: int, index: int
) -> int:
    """End of the still period a capture mark opens: the capture's own segment (step ``i``)
    and the following hold segments of the same protocol step (pressures unchanged)."""
    if i is None:
        return sample + 1
    end = ends[i]
    for j in range(i + 1, len(steps)):
        s = steps[j]
        if int(s.get("step_index", -2)) != index or not _still(s):
            break
        end = ends[j]
    return end


def _still_start(steps: Sequence[dict[str, Any]], i: int) -> int:
    """Start of the still period that ends with step ``i``: the holds, settles and captures
    right before it (any protocol step: none of them changes the command)."""
    start = int(steps[i].get("sample", 0))
    for j in range(i - 1, -1, -1):
        if not _still(steps[j]):
            break
        start = int(steps[j].get("sample", 0))
    return start


def _merged_tags(c: dict[str, Any], by_index: dict[int, tuple[dict[str, Any], int]]) -> dict:
    tags: dict[str, Any] = {}
    step = by_index.get(int(c.get("step_index", -1)))
    if step is not None:
        tags.update(step[0].get("tags") or {})
    tags.update(c.get("tags") or {})
    return tags


def _step_at(spans: tuple[np.ndarray, np.ndarray], sample: int) -> int | None:
    """The first step whose [start, end) holds ``sample``."""
    starts, ends = spans
    hit = np.flatnonzero((starts <= sample) & (sample < ends))
    return int(hit[0]) if len(hit) else None


def assign_chambers(
    windows: Sequence[Window],
    command_samples: np.ndarray,
    command_kpa: np.ndarray,
    names: Sequence[str],
) -> None:
    """Set each window's ``chambers`` (the sweep's ``chambers`` tag, else the chambers
    commanded above 0 kPa at the mark, or at the window's first sample) and their commanded
    ``levels_kpa``; a window without a ``level_kpa`` tag gets the commanded level: the
    pressurised chambers' common level, the highest when they differ, 0 when none is."""
    cs = np.asarray(command_samples, dtype=np.int64)
    index = {n: k for k, n in enumerate(names)}
    for w in windows:
        at = w.mark if w.mark is not None else w.start
        i = int(np.searchsorted(cs, at, side="right")) - 1
        row = np.asarray(command_kpa[i], dtype=float) if 0 <= i < len(cs) else None
        tagged = w.tags.get("chambers")
        if isinstance(tagged, list) and tagged:
            w.chambers = tuple(str(c) for c in tagged)
        elif row is not None:
            w.chambers = tuple(n for n, v in zip(names, row, strict=False) if v > 0)
        if row is not None:
            w.levels_kpa = tuple(
                round(float(row[index[c]]), LEVEL_DECIMALS) if c in index else float("nan")
                for c in w.chambers
            )
        if w.level_kpa is None:
            known = [v for v in w.levels_kpa if np.isfinite(v)]
            w.level_kpa = max(known) if known else 0.0
            w.level_tagged = False


@dataclass
class MarkerRun:
    """A run log read for a marker-based analysis: its data, the open reader, what to warn
    about, the segment-end marker names and the capture windows."""

    data: Any  # armctl.analysis.logdata.RunData
    log: Any  # armctl.log.reader.Log
    warnings: list[str]
    marker_names: list[str]
    windows: list[Any]


def marker_run(
    path: Any, arm: Any, window_s: float, *, log: Any = None, want_measured: bool, need: str
) -> MarkerRun:
    """Read ``path`` for an analysis that needs every segment-end marker (calibrate's two
    methods): the chamber count checked against ``arm``, the markers present (else an
    InputError saying what they are ``need``-ed for), the capture windows at the tracker's
    rate."""
    data, opened = load_run(path, want_state=False, want_measured=want_measured, log=log)
    warnings = list(data.notes)
    if data.truncated:
        warnings.append(f"the log is truncated ({data.error}); used what was read")
    if data.n_channels != int(arm.n_chambers):
        raise InputError(
            f"the log drives {data.n_channels} chambers but the arm has {arm.n_chambers}",
            field="--arm",
        )
    names = segment_marker_names(int(arm.n_segments))
    missing = [n for n in names if n not in data.markers]
    if missing:
        raise InputError(
            f"the log lacks marker(s) {', '.join(missing)} on /markers/measured ({need}); "
            "import them with 'armctl import-markers'",
            file=str(path),
        )
    windows, _ = run_windows(data, opened, data.markers[names[-1]], window_s)
    return MarkerRun(data, opened, warnings, names, windows)


def run_windows(data: Any, log: Any, markers: Any, window_s: float) -> tuple[list[Any], int]:
    """(capture windows, tracker period in samples) of a read run (``data``: RunData,
    ``log``: its reader), each window long enough to hold samples of ``markers`` (a Series)
    at the tracker's rate."""
    n_total = int(data.command.sample[-1]) + 1 if len(data.command) else 0
    info = log.topics().get(TOPIC_MARKERS)
    period = tracker_period_samples(
        markers, data.rate_hz, (info.metadata or {}).get("rate_hz") if info is not None else None
    )
    windows = trial_windows(
        data.steps, data.captures, data.rate_hz, n_total, window_s, min_samples=period
    )
    return windows, period
