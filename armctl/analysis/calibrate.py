"""``armctl calibrate LOG.mcap|FILE.csv -o ARM.yaml``: fit the pressure -> length calibration.

From a lengths CSV (:func:`armctl.analysis.calibration_fit.read_lengths_csv`), or from a log
of the identification protocol with markers: every capture of a sweep point that pressurises
one chamber of one segment gives a trial; the segment-end markers averaged over the trial's
window are turned into chamber lengths by inverting the kinematics segment by segment
(:mod:`armctl.analysis.marker_lengths`); the rest phases (0 kPa) give the rest lengths.
The fit (:func:`fit_segments`) replaces the calibration of the fitted segments in the base arm
(``--arm``, else the log's arm, else the built-in), and the result is written in the arm YAML
format and loaded back with ``load_arm`` before the command succeeds.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from armctl.analysis.calibration_fit import IdentRecord, arm_yaml
from armctl.analysis.identify import header_for, identify, plot_identification, spec_dict
from armctl.analysis.identify_data import MIN_GROUPS, captures_from_log
from armctl.analysis.logdata import recorded_arm
from armctl.analysis.marker_lengths import solve_lengths_batch
from armctl.analysis.trial_windows import Window, check_window_s, marker_run
from armctl.errors import InputError
from armctl.log.reader import open_log
from armctl.log.records import MAGIC
from armctl.model import load_arm
from armctl.outputs import PLOT_SUFFIXES, check_output, write_output


def _chamber_index(name: str) -> tuple[int, int] | None:
    t = str(name).lower()
    if t.startswith("s") and "c" in t:
        seg, _, ch = t[1:].partition("c")
        if seg.isdigit() and ch.isdigit():
            return int(seg), int(ch)
    return None


def ident_from_log(
    path: str | Path, arm: Any, window_s: float = 0.2, log: Any = None
) -> tuple[Any, list[str]]:
    """Identification data from a log's markers. Returns (IdentRecord, warnings). ``log``:
    the log already opened and not read yet (see :func:`armctl.analysis.logdata.load_run`)."""
    # the commands, steps, captures and markers: the measured pressures play no part
    mr = marker_run(
        path, arm, window_s, log=log, want_measured=False, need="needed to derive chamber "
        "lengths"
    )  # fmt: skip
    data, warnings, names, windows = mr.data, mr.warnings, mr.marker_names, mr.windows
    n_seg = int(arm.n_segments)
    win = max(1, int(round(window_s * data.rate_hz)))
    # rest windows: the last window_s of every rest phase
    steps = data.steps
    for i, s in enumerate(steps):
        tags = s.get("tags") or {}
        if tags.get("phase") != "rest":
            continue
        start = int(s.get("sample", 0))
        end = (
            int(steps[i + 1]["sample"])
            if i + 1 < len(steps)
            else start + int(s.get("n_samples", 1))
        )
        windows.append(Window(max(start, end - win), end, 0.0, None, "rest", {"rest": True}))
    lo, hi = arm.pressure_range_kpa()
    seg_l, ch_l, p_l, len_l, rep_l = [], [], [], [], []
    cs, cv = data.command.sample, data.command.values
    rows: list[tuple[Any, list[int], int, np.ndarray, np.ndarray]] = []
    for w in windows:
        tags = w.tags
        if tags.get("rest"):
            seg_ids, chamber = list(range(1, n_seg + 1)), 0
        else:
            parsed = [_chamber_index(c) for c in (tags.get("chambers") or [])]
            if len(parsed) != 1 or parsed[0] is None:
                continue  # only single-chamber points identify a curve
            seg_ids, chamber = [parsed[0][0]], parsed[0][1]
        pos = []
        for n in names:
            mk = data.markers[n]
            a, b = np.searchsorted(mk.sample, w.start), np.searchsorted(mk.sample, w.end)
            v = mk.values[a:b]
            v = v[np.isfinite(v).all(axis=1)]
            pos.append(v.mean(axis=0) if len(v) else np.full(3, np.nan))
        pos_a = np.array(pos)
        a, b = np.searchsorted(cs, w.start), np.searchsorted(cs, w.end)
        if not np.isfinite(pos_a).all() or b <= a:
            warnings.append(f"{w.label}: no markers in samples {w.start}-{w.end}, skipped")
            continue
        p_cmd = np.clip(cv[a:b].mean(axis=0), lo, hi)
        rows.append((w, seg_ids, chamber, pos_a, p_cmd))
    if rows:
        guess = np.asarray(arm.lengths_from_pressures(np.array([r[4] for r in rows])))
        lengths, resid = solve_lengths_batch(arm, np.array([r[3] for r in rows]), guess)
        for (w, seg_ids, chamber, _pos, _p), ln, rs in zip(rows, lengths, resid, strict=True):
            if np.nanmax(rs) > 1.0:
                warnings.append(f"{w.label}: markers matched only to {np.nanmax(rs):.2f} mm")
            for sid in seg_ids:
                seg_l.append(sid)
                ch_l.append(chamber)
                p_l.append(0.0 if chamber == 0 else float(w.level_kpa))
                len_l.append(ln[3 * (sid - 1) : 3 * sid])
                rep_l.append(np.nan if w.repetition is None else w.repetition)
    if not any(c != 0 for c in ch_l):
        proto = data.metadata.get("run", {}).get("protocol") or "?"
        raise InputError(
            f"no identification steps in the log (protocol {proto}): "
            "calibration needs sweep points that pressurise one chamber of a segment at a "
            "time, with segment-end markers; run protocols/identification.yaml (a sweep with "
            "segments and segment_chambers) with --tracker fake or import the markers",
            file=str(path),
        )
    return IdentRecord(
        np.array(seg_l),
        np.array(ch_l),
        np.array(p_l, dtype=float),
        np.array(len_l, dtype=float),
        np.array(rep_l, dtype=float),
        source=str(path),
    ), warnings


def _distinct_outputs(paths: dict[str, str | Path | None]) -> None:
    """Two outputs at one path would make the second write refuse after the first: refuse
    up front."""
    seen: dict[Path, str] = {}
    for flag, p in paths.items():
        if p is None:
            continue
        key = Path(p).resolve()
        if key in seen:
            raise InputError(
                f"is also the {seen[key]} file: give each output its own path",
                file=str(p),
                field=flag,
            )
        seen[key] = flag


def calibrate(
    source: str | Path,
    out: str | Path,
    *,
    arm_path: str | Path | None = None,
    plot: str | Path | None = None,
    window_s: float = 0.2,
    lengths_csv: str | Path | None = None,
    force: bool = False,
    gravity: bool = False,
    method: str = "tables",
) -> dict[str, Any]:
    """Fit, check, then write: every check that can refuse (exit 2) runs before the first
    file is created, so a refusal leaves nothing behind.

    ``method`` (logs): ``markers``, the whole model fitted to the marker samples with
    held-out validation (:func:`_calibrate_markers`; the CLI's default), or ``tables``, the
    paper's Fig. 5 tables from chamber lengths derived per pose (this function's default, for
    the library callers that reproduce Fig. 5)."""
    if method not in ("markers", "tables"):
        raise InputError(f"unknown method {method!r}: markers or tables", field="--method")
    check_window_s(window_s)
    # lazy: the calibration fit (pydantic, yaml), only for a fit
    from armctl.analysis.calibration_fit import (
        arm_config_with_fits,
        arm_yaml,
        fit_segments,
        plot_fits,
        read_lengths_csv,
        write_lengths_csv,
    )
    # every output is checked before any work (a bad --plot must not fail after -o is written)
    check_output(out, "--out", force=force)
    if plot is not None:
        check_output(plot, "--plot", force=force, suffix=PLOT_SUFFIXES)
    if lengths_csv is not None:
        check_output(lengths_csv, "--lengths-csv", force=force)
    _distinct_outputs(
        {"--out": out, "--plot": plot, "--lengths-csv": lengths_csv, "source": source}
    )
    src = Path(source)
    warnings: list[str] = []
    is_log = False
    try:
        with open(src, "rb") as fh:
            is_log = fh.read(len(MAGIC)) == MAGIC
    except FileNotFoundError:
        raise InputError("file not found", file=str(src)) from None
    except OSError as e:
        raise InputError(f"cannot read: {e}", file=str(src)) from None
    base = None
    if arm_path is not None:
        base = load_arm(arm_path)
    if is_log:
        log = None
        if base is None:
            log = open_log(src)
            base = recorded_arm(log)
            if log.skipped:  # reading the arm found damage: read the log afresh
                log = None
    if is_log and method == "markers":
        if lengths_csv is not None:
            raise InputError(
                "--method markers fits the marker positions themselves (no chamber lengths "
                "are derived); --lengths-csv goes with --method tables",
                field="--lengths-csv",
            )
        return _calibrate_markers(
            src, out, base, log, window_s=window_s, plot=plot, force=force, gravity=gravity
        )
    if gravity:
        raise InputError(
            "--gravity needs a log with markers and --method markers", field="--gravity"
        )
    if is_log:
        rec, w = ident_from_log(src, base, window_s=window_s, log=log)
        warnings += w
    else:
        if lengths_csv is not None:
            raise InputError(
                "--lengths-csv saves the lengths derived from a log's markers; the source is "
                "already a lengths CSV",
                field="--lengths-csv",
            )
        if src.suffix.lower() == ".mcap":
            raise InputError("not an MCAP file (bad magic)", file=str(src))
        rec = read_lengths_csv(src)
        if base is None:
            base = load_arm(None)
    assert base is not None
    rest_default = {
        i + 1: float(np.mean(s.rest_lengths_mm)) for i, s in enumerate(base.config.segments)
    }
    fits = fit_segments(rec, rest_default)
    for f in fits:
        warnings += f.warnings
    cfg = arm_config_with_fits(base.config, fits, name=f"{base.config.name}-calibrated")
    fitted = [f.segment for f in fits]
    from_base = [k for k in range(1, len(base.config.segments) + 1) if k not in fitted]
    header = (
        f"Arm calibrated by 'armctl calibrate' from {src.name}\n"
        f"(identification data: {len(rec.segment)} rows; base arm: {base.source}).\n"
        "Fitted segments: "
        + ", ".join(str(k) for k in fitted)
        + ". "
        + (
            "Taken from the base arm (no pressurised rows in the data): segment(s) "
            + ", ".join(str(k) for k in from_base)
            + ".\n"
            if from_base
            else "\n"
        )
        + "Calibration tables: mean length per pressure level, made monotone by isotonic\n"
        "regression; geometry (chamber offset, angles, dead sections) is the base arm's."
    )
    text, arm = arm_yaml(out, cfg, header)
    # nothing above wrote a file; from here on only writing (a failure is exit 1)
    write_output(out, text, force=force, flag="--out")
    if lengths_csv is not None:
        write_lengths_csv(lengths_csv, rec, force=force)
    if plot is not None:
        title = f"Pressure-length calibration from {src.name}"
        if from_base:
            which = ", ".join(map(str, from_base))
            title += f"\nsegment(s) {which}: the base arm's (no data), not shown"
        plot_fits(fits, plot, title=title, force=force)
    return {
        "ok": True,
        "source": str(src),
        "source_kind": "log" if is_log else "lengths-csv",
        "out": str(out),
        "base_arm": str(base.source),
        "rows": int(len(rec.segment)),
        "segments": [
            {
                "segment": f.segment,
                "rest_mm": f.rest_mm,
                "actuated": f.actuated.as_dict(),
                "passive": f.passive.as_dict(),
            }
            for f in fits
        ],
        "fitted_segments": fitted,
        "segments_from_base_arm": from_base,
        "pressure_range_kpa": [
            float(np.min(arm.pressure_range_kpa()[0])),
            float(np.max(arm.pressure_range_kpa()[1])),
        ],
        "plot": None if plot is None else str(plot),
        "lengths_csv": None if lengths_csv is None else str(lengths_csv),
        "warnings": warnings,
    }


def _calibrate_markers(
    src: Path,
    out: str | Path,
    base: Any,
    log: Any,
    *,
    window_s: float,
    plot: str | Path | None,
    force: bool,
    gravity: bool,
) -> dict[str, Any]:
    """The log path: the whole model fitted to the markers, validated on held-out groups
    (armctl.analysis.identify). Refused (nothing written, ``refused`` true) when a held-out
    group is worse than with the base arm, unless ``force``."""
    caps, warnings = captures_from_log(src, base, window_s=window_s, log=log, min_groups=MIN_GROUPS)
    rep = identify(caps, base, gravity=gravity)
    full, space = rep.pop("_fit"), rep.pop("_space")
    del space
    cfg = spec_dict(full.spec)
    cfg["name"] = f"{base.spec.name}-identified"
    text, arm = arm_yaml(out, cfg, header_for(src, base, rep))
    refused = bool(rep["worse_groups"]) and not force
    if not refused:
        write_output(out, text, force=force, flag="--out")
        if plot is not None:
            plot_identification(caps, base, full, rep["per_group"], Path(plot))
    lo, hi = arm.pressure_range_kpa()
    return {
        "ok": not refused,
        "refused": refused,
        "written": not refused,
        "source": str(src),
        "source_kind": "log-markers",
        "out": str(out),
        "base_arm": str(base.source),
        "pressure_range_kpa": [float(np.min(lo)), float(np.max(hi))],
        **rep,
        "plot": None if plot is None or refused else str(plot),
        "warnings": warnings,
    }
