"""Value checks shared by the YAML files that describe an arm: the model's arm file
(:mod:`armctl.model.schema`) and the fake rig's true arm (:mod:`armctl.sim.truearm_schema`).
Each raises ValueError with the entry it found wrong (pydantic adds the field's path)."""

from __future__ import annotations

import math

# a length at most this (a kilometre: no soft arm's; far beyond, the kinematics overflow)
MAX_LENGTH_MM = 1e6
# a chamber's offset from the centre line at least this (the curvature divides by it: 1e-300
# mm overflowed)
MIN_OFFSET_MM = 0.1
# a pressure table's knots: at most this (an ITV0030 reaches 900 kPa), and at least this far
# apart (the calibration's lookup grid has a cell per smallest spacing: 1e-300 kPa apart
# asked for 1e302 cells)
MAX_KPA = 1000.0
MIN_KNOT_SPACING_KPA = 0.01


def check_finite(values: list[float], what: str) -> None:
    for i, v in enumerate(values):
        if not math.isfinite(v):
            raise ValueError(f"{what}[{i}] is not finite")


def check_pressure_knots(v: list[float]) -> list[float]:
    """A table's pressures: finite, from 0 kPa (the vented state every run returns to),
    strictly increasing."""
    check_finite(v, "pressure_kpa")
    if v[0] != 0.0:
        raise ValueError("must start at 0 kPa (the vented state every run returns to)")
    for i in range(1, len(v)):
        if not v[i] > v[i - 1]:
            raise ValueError(f"must be strictly increasing (entry {i}: {v[i]} <= {v[i - 1]})")
        if v[i] - v[i - 1] < MIN_KNOT_SPACING_KPA:
            raise ValueError(
                f"entries {i - 1} and {i} ({v[i - 1]}, {v[i]}) must be at least "
                f"{MIN_KNOT_SPACING_KPA:g} kPa apart"
            )
    if v[-1] > MAX_KPA:
        raise ValueError(f"must stay within {MAX_KPA:g} kPa (entry {len(v) - 1}: {v[-1]})")
    return v


def check_lengths(values: list[float], what: str) -> list[float]:
    """Finite lengths above 0 and at most :data:`MAX_LENGTH_MM`."""
    check_finite(values, what)
    for i, x in enumerate(values):
        if not 0 < x <= MAX_LENGTH_MM:
            raise ValueError(
                f"entry {i} ({x}) must be a length above 0, at most {MAX_LENGTH_MM:g} mm"
            )
    return values
