"""Value checks shared by the YAML files that describe an arm: the model's arm file
(:mod:`armctl.model.schema`) and the fake rig's true arm (:mod:`armctl.sim.truearm_schema`).
Each raises ValueError with the entry it found wrong (pydantic adds the field's path)."""

from __future__ import annotations

import math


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
    return v
