"""Marker captures for the identification fit: every capture of a log, its pressures, its
group and every marker sample in its still window.

A capture is one trial window of :mod:`armctl.analysis.trial_windows` (the windows
``analyze`` uses). Its pressures are the mean MEASURED pressures over the window (the
commanded ones when the log has no measured pressures), clipped to the base arm's range; its
group is ``analyze``'s group name (what was commanded: sweep, chambers, level), the unit the
held-out validation folds by; its samples are the segment-end markers (``s<k>_end`` ...,
``tip``) seen inside the window, each kept (not averaged) for the robust fit.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from armctl.analysis.location_error import Trial, group_key, group_name
from armctl.analysis.trial_windows import assign_chambers, marker_run
from armctl.errors import InputError


@dataclass
class Captures:
    """Captures (c of them) and their marker samples (N in all)."""

    pressures_kpa: np.ndarray  # (c, n_ch)
    groups: list[str]  # (c,) group name of each capture
    labels: list[str]  # (c,)
    sample_capture: np.ndarray  # (N,) capture index of each marker sample
    samples_mm: np.ndarray  # (N, n_seg, 3) marker positions, NaN where a marker was not seen
    marker_names: list[str]
    source: str = ""
    commanded_kpa: np.ndarray | None = None  # (c, n_ch) the commanded pressures, if known

    @property
    def n(self) -> int:
        return len(self.groups)

    def mean_markers(self) -> np.ndarray:
        """(c, n_seg, 3) the mean of each capture's samples (NaN samples left out)."""
        out = np.full((self.n,) + self.samples_mm.shape[1:], np.nan)
        for i in range(self.n):
            v = self.samples_mm[self.sample_capture == i]
            with np.errstate(invalid="ignore"):
                ok = np.isfinite(v).all(axis=-1)
                for m in range(v.shape[1]):
                    if ok[:, m].any():
                        out[i, m] = v[ok[:, m], m].mean(axis=0)
        return out

    def subset(self, keep: np.ndarray) -> Captures:
        """The captures ``keep`` (bool (c,)) with their samples, renumbered."""
        idx = np.flatnonzero(keep)
        new = np.full(self.n, -1)
        new[idx] = np.arange(idx.size)
        sel = keep[self.sample_capture]
        return Captures(
            self.pressures_kpa[idx],
            [self.groups[i] for i in idx],
            [self.labels[i] for i in idx],
            new[self.sample_capture[sel]],
            self.samples_mm[sel],
            self.marker_names,
            self.source,
            None if self.commanded_kpa is None else self.commanded_kpa[idx],
        )


MIN_GROUPS = 10  # fewer capture groups cannot both fit the arm and hold some out


def captures_from_log(
    path: str | Path,
    arm: Any,
    window_s: float = 0.2,
    log: Any = None,
    min_groups: int = 0,
):
    """(Captures, warnings) from a log with segment-end markers (see the module doc);
    InputError when fewer than ``min_groups`` capture groups have markers."""
    mr = marker_run(
        path, arm, window_s, log=log, want_measured=True, need="the fit needs every segment-end "
        "marker"
    )  # fmt: skip
    data, warnings, names, windows = mr.data, mr.warnings, mr.marker_names, mr.windows
    n_seg = int(arm.n_segments)
    ch_names = (data.metadata.get("run", {}).get("channels") or "").split(",")
    if len(ch_names) != data.n_channels:
        ch_names = list(arm.chamber_names)
    assign_chambers(windows, data.command.sample, data.command.values, ch_names)
    lo, hi = arm.pressure_range_kpa()
    src = data.measured if len(data.measured) else data.command
    ps, groups, labels, cap, samples, cmd = [], [], [], [], [], []
    cs, cv = data.command.sample, data.command.values
    for w in windows:
        a, b = np.searchsorted(src.sample, w.start), np.searchsorted(src.sample, w.end)
        vals = src.values[a:b]
        vals = vals[np.isfinite(vals).all(axis=1)]
        if len(vals) == 0:
            warnings.append(f"{w.label}: no pressures in samples {w.start}-{w.end}, skipped")
            continue
        rows = []
        for n in names:
            mk = data.markers[n]
            i0, i1 = np.searchsorted(mk.sample, w.start), np.searchsorted(mk.sample, w.end)
            rows.append((mk.sample[i0:i1], mk.values[i0:i1]))
        times = np.unique(np.concatenate([r[0] for r in rows]))
        if times.size == 0:
            warnings.append(f"{w.label}: no markers in samples {w.start}-{w.end}, skipped")
            continue
        block = np.full((times.size, n_seg, 3), np.nan)
        for m, (smp, v) in enumerate(rows):
            block[np.searchsorted(times, smp), m] = v
        trial = Trial(
            w.level_kpa if w.level_kpa is not None else 0.0,
            w.repetition,
            w.label,
            w.start,
            w.end,
            np.zeros(3),
            np.zeros(3),
            tags=w.tags,
            chambers=w.chambers,
            levels_kpa=w.levels_kpa,
            level_tagged=w.level_tagged,
        )
        ps.append(np.clip(vals.mean(axis=0), lo, hi))
        c0, c1 = np.searchsorted(cs, w.start), np.searchsorted(cs, w.end)
        cmd.append(cv[c0:c1].mean(axis=0) if c1 > c0 else np.full(len(lo), np.nan))
        groups.append(group_name(group_key(trial)))
        labels.append(w.label)
        cap.append(np.full(times.size, len(ps) - 1))
        samples.append(block)
    if len(set(groups)) < max(min_groups, 1):
        proto = data.metadata.get("run", {}).get("protocol") or "?"
        if ps:
            raise InputError(
                f"{len(ps)} captures in {len(set(groups))} capture groups with markers "
                f"(protocol {proto}): identifying the arm, with groups held out to validate "
                f"it, needs at least {min_groups} groups; run protocols/identification.yaml "
                "(--tracker fake on the fake rig) or import its markers",
                file=str(path),
            )
        raise InputError(
            f"no captures with markers in the log (protocol {proto}): the fit needs capture "
            "marks (or sweep points) with every segment-end marker; run "
            "protocols/identification.yaml with --tracker fake or import the markers",
            file=str(path),
        )
    return Captures(
        np.array(ps),
        groups,
        labels,
        np.concatenate(cap),
        np.concatenate(samples),
        names,
        str(path),
        np.array(cmd),
    ), warnings
