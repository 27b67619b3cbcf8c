"""The dry-run summary of a compiled protocol (what ``armctl run --dry-run --json`` prints).

Durations are at the compiled ``time_scale`` (what a run will take); ``nominal_*`` figures are
at time scale 1. A settle-hold may end early, so ``total_duration_s`` is the longest the run
can take (every settle runs to its timeout) and ``min_duration_s`` the shortest (every settle
ends after its ``settle_s``). Capture times assume the longest case.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from armctl.protocol.compiler import Compiled

SUMMARY_VERSION = 1


def _r(x: float) -> float:
    return round(float(x), 9)


def summarize(compiled: Compiled) -> dict[str, Any]:
    sch = compiled.schedule
    rate = sch.rate_hz
    names = list(sch.meta.get("chambers", [f"ch{i + 1}" for i in range(sch.n_channels)]))
    n_steps = len(compiled.steps)
    max_samples = [0] * n_steps
    min_samples = [0] * n_steps
    nominal = [0] * n_steps
    first_sample = [None] * n_steps
    captures: list[dict[str, Any]] = []
    lo = np.zeros(sch.n_channels)
    hi = np.zeros(sch.n_channels)
    sample = 0
    for seg, n_nom in zip(sch.segments, compiled.nominal_samples, strict=True):
        i = seg.step_index
        if first_sample[i] is None:
            first_sample[i] = sample
        max_samples[i] += seg.n_samples
        min_samples[i] += (
            seg.settle_min_samples if seg.settle_tol_kpa is not None else seg.n_samples
        )
        nominal[i] += n_nom
        lo = np.minimum(lo, np.minimum(seg.start_kpa, seg.end_kpa))
        hi = np.maximum(hi, np.maximum(seg.start_kpa, seg.end_kpa))
        if seg.capture:
            captures.append(
                {
                    "index": len(captures),
                    "sample": sample,
                    "t_s": _r(sample / rate),
                    "step_index": i,
                    "label": seg.label,
                    "kpa": seg.start_kpa.tolist(),
                    "tags": dict(seg.tags),
                }
            )
        sample += seg.n_samples
    steps = []
    for s in compiled.steps:
        steps.append(
            {
                "index": s.index,
                "kind": s.kind,
                "label": s.label,
                "line": s.line,
                "field": s.field,
                "start_sample": first_sample[s.index],
                "n_samples": max_samples[s.index],
                "duration_s": _r(max_samples[s.index] / rate),
                "min_duration_s": _r(min_samples[s.index] / rate),
                "nominal_duration_s": _r(nominal[s.index] / rate),
                "tags": dict(s.tags),
            }
        )
    total = sch.max_samples
    lim = sch.meta.get("limits", {})
    return {
        "version": SUMMARY_VERSION,
        "protocol": sch.name,
        "description": sch.meta.get("description", ""),
        "file": compiled.protocol.file,
        "arm": sch.meta.get("arm"),
        "rig": sch.meta.get("rig"),
        "rate_hz": rate,
        "time_scale": compiled.time_scale,
        "n_channels": sch.n_channels,
        "chambers": names,
        "n_steps": n_steps,
        "n_segments": len(sch.segments),
        "n_samples": total,
        "total_duration_s": _r(total / rate),
        "max_duration_s": _r(total / rate),
        "min_duration_s": _r(sum(min_samples) / rate),
        "nominal_duration_s": _r(sum(nominal) / rate),
        "envelope_kpa": {
            names[c]: {"min": float(lo[c]), "max": float(hi[c])} for c in range(sch.n_channels)
        },
        "max_kpa": hi.tolist(),
        "min_kpa": lo.tolist(),
        "limits": {
            "max_pressure_kpa": [float(x) for x in sch.max_pressure_kpa],
            "max_slew_kpa_s": lim.get("max_slew_kpa_s"),
            "max_slew_from": lim.get("max_slew_from"),  # "protocol" or "rig" (its default)
            "max_step_kpa": lim.get("max_step_kpa"),
        },
        "n_captures": len(captures),
        "captures": captures,
        "steps": steps,
        "warnings": list(compiled.warnings),
    }
