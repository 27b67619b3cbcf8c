"""The true-arm file (YAML) the fake rig's tracker sees, validated with pydantic.

The format is documented in ``armctl/data/true_arm.yaml`` and docs/analysis.md (*The simulated
true arm*). Everything here is the true arm's own physics: it is held in this file, not in the
model's arm format, so a test bench can stand for an arm the model was never written for.
Checks that need the arm the true arm is built on (how many segments, the calibrated range)
are made by :func:`armctl.sim.truearm.load_true_arm`, with the file's line.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from armctl.model.checks import check_finite, check_pressure_knots


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


def _non_decreasing(v: list[float], what: str) -> None:
    for i in range(1, len(v)):
        if v[i] < v[i - 1]:
            raise ValueError(
                f"{what} must not decrease with pressure (entry {i}: {v[i]} < {v[i - 1]})"
            )


class BallooningTable(_Strict):
    """A tabulated ballooning law: g(p) and the lost elongation, linear between the points."""

    pressure_kpa: list[float] = Field(min_length=2, description="strictly increasing, from 0 kPa")
    offset_growth: list[float] = Field(
        min_length=2, description="g(p) >= 0, non-decreasing: d_eff = d (1 + g)"
    )
    length_loss: list[float] | None = Field(
        None, description="fraction of the elongation lost (0..1), non-decreasing; none: 0"
    )

    @field_validator("pressure_kpa")
    @classmethod
    def _pressures(cls, v: list[float]) -> list[float]:
        return check_pressure_knots(v)

    @field_validator("offset_growth")
    @classmethod
    def _growth(cls, v: list[float]) -> list[float]:
        check_finite(v, "offset_growth")
        if min(v) < 0:
            raise ValueError("must be >= 0 (a chamber does not shrink towards the axis)")
        _non_decreasing(v, "offset_growth")
        return v

    @field_validator("length_loss")
    @classmethod
    def _loss(cls, v: list[float] | None) -> list[float] | None:
        if v is None:
            return v
        check_finite(v, "length_loss")
        if min(v) < 0 or max(v) >= 1:
            raise ValueError("must lie in 0 <= loss < 1")
        _non_decreasing(v, "length_loss")
        return v

    @model_validator(mode="after")
    def _sizes(self) -> BallooningTable:
        n = len(self.pressure_kpa)
        for name in ("offset_growth", "length_loss"):
            col = getattr(self, name)
            if col is not None and len(col) != n:
                raise ValueError(f"pressure_kpa has {n} points but {name} has {len(col)}")
        return self


_LOGISTIC = ("gradual_per_kpa", "onset_kpa", "width_kpa", "steep_gain", "length_loss")


class Ballooning(_Strict):
    """``law: logistic`` (the default): g(p) = gradual p + steep_gain s(p), s a logistic step;
    ``law: table``: g(p) and the length loss from ``table``, linear between its points."""

    law: Literal["logistic", "table"] = "logistic"
    gradual_per_kpa: float = Field(0.0, ge=0, description="offset growth per kPa (gradual)")
    onset_kpa: float = Field(77.0, description="pressure of the steep rise's midpoint")
    width_kpa: float = Field(1.5, gt=0, description="width of the steep rise")
    steep_gain: float = Field(0.0, ge=0, description="offset growth of the steep part")
    length_loss: float = Field(0.0, ge=0, le=1, description="elongation lost at full rise")
    table: BallooningTable | None = None

    @model_validator(mode="after")
    def _law(self) -> Ballooning:
        if self.law == "table":
            if self.table is None:
                raise ValueError("law: table needs a `table` (pressure_kpa, offset_growth)")
            given = sorted(set(_LOGISTIC) & self.model_fields_set)
            if given:
                raise ValueError(f"{', '.join(given)}: logistic parameters, not used by law: table")
        elif self.table is not None:
            raise ValueError("a `table` needs law: table")
        return self


class GravitySag(_Strict):
    per_mm2: float = Field(0.0, ge=0, description="sag (mm) per squared lever arm (mm^2)")
    direction: list[float] = Field(default_factory=lambda: [0.0, 0.0, -1.0])

    @field_validator("direction")
    @classmethod
    def _unit(cls, v: list[float]) -> list[float]:
        if len(v) != 3:
            raise ValueError("expected 3 values")
        n = float(np.linalg.norm(v))
        if not np.isfinite(n) or n == 0:
            raise ValueError("must be a non-zero vector")
        return [float(x) / n for x in v]


def _xyz(v: list[float]) -> list[float]:
    if len(v) != 3:
        raise ValueError("expected 3 values (x, y, z in mm)")
    check_finite(v, "offset")
    return v


class TrackerConfig(_Strict):
    rate_hz: float = Field(50.0, gt=0, le=1000)
    marker_offset_mm: list[float] = Field(
        default_factory=lambda: [0.0, 0.0, 0.0],
        description="where each marker sits in its segment-end frame (mm)",
    )
    marker_offsets_mm: dict[str, list[float]] = Field(
        default_factory=dict,
        description="per marker (s1_end, ..., tip): its own offset, instead of marker_offset_mm",
    )
    noise_sd_mm: float = Field(0.40, ge=0)
    seed: int | None = 1
    lose_tip_after_s: float | None = Field(
        None, ge=0, description="fault injection: the tip marker is not seen from this time on"
    )

    @field_validator("marker_offset_mm")
    @classmethod
    def _offset(cls, v: list[float]) -> list[float]:
        return _xyz(v)

    @field_validator("marker_offsets_mm")
    @classmethod
    def _offsets(cls, v: dict[str, list[float]]) -> dict[str, list[float]]:
        for name, xyz in v.items():
            try:
                _xyz(xyz)
            except ValueError as e:
                raise ValueError(f"{name}: {e}") from None
        return v


class ChamberCurve(_Strict):
    """A chamber's length against its own pressure (alone), strictly increasing."""

    pressure_kpa: list[float] = Field(min_length=2, description="strictly increasing, from 0 kPa")
    length_mm: list[float] = Field(min_length=2, description="length at each pressure (mm)")

    @field_validator("pressure_kpa")
    @classmethod
    def _pressures(cls, v: list[float]) -> list[float]:
        return check_pressure_knots(v)

    @field_validator("length_mm")
    @classmethod
    def _lengths(cls, v: list[float]) -> list[float]:
        check_finite(v, "length_mm")
        if not v[0] > 0:
            raise ValueError("lengths must be positive")
        for i in range(1, len(v)):
            if not v[i] > v[i - 1]:
                raise ValueError(
                    f"must be strictly increasing with pressure (entry {i}: {v[i]} <= {v[i - 1]})"
                )
        return v

    @model_validator(mode="after")
    def _same_size(self) -> ChamberCurve:
        if len(self.pressure_kpa) != len(self.length_mm):
            raise ValueError(
                f"pressure_kpa has {len(self.pressure_kpa)} points but length_mm has "
                f"{len(self.length_mm)}"
            )
        return self


class TrueChamber(_Strict):
    """How one chamber of the true arm differs from the arm it is built on (all optional)."""

    angle_deg: float | None = Field(None, description="around the axis, ccw from +x")
    offset_mm: float | None = Field(None, gt=0, description="d: centre line to the chamber")
    rest_length_mm: float | None = Field(None, gt=0, description="length at 0 kPa")
    curve: ChamberCurve | None = Field(
        None, description="its length against its own pressure; else the arm's actuated curve"
    )
    elongation_scale: float = Field(
        1.0, gt=0, description="factor on its own elongation (curve(p) - curve(0))"
    )

    @field_validator("angle_deg", "offset_mm", "rest_length_mm")
    @classmethod
    def _finite_value(cls, v: float | None) -> float | None:
        if v is not None and not math.isfinite(v):
            raise ValueError("must be finite")
        return v

    @model_validator(mode="after")
    def _one_rest(self) -> TrueChamber:
        if self.curve is not None and self.rest_length_mm is not None:
            raise ValueError(
                "give rest_length_mm or a curve, not both (a curve's 0 kPa length is the rest)"
            )
        return self

    @property
    def changes(self) -> bool:
        return (
            self.angle_deg is not None
            or self.offset_mm is not None
            or self.rest_length_mm is not None
            or self.curve is not None
            or self.elongation_scale != 1.0
        )


class TrueSegment(_Strict):
    chambers: list[TrueChamber] = Field(
        default_factory=lambda: [TrueChamber(), TrueChamber(), TrueChamber()],
        min_length=3,
        max_length=3,
        description="the segment's three chambers, c1 c2 c3",
    )


class TrueArmConfig(_Strict):
    arm: str | None = None
    segments: list[TrueSegment] | None = Field(
        None, description="per segment of the arm, base first: its chambers as they really are"
    )
    ballooning: Ballooning = Field(default_factory=Ballooning)
    gravity_sag: GravitySag = Field(default_factory=GravitySag)
    tracker: TrackerConfig = Field(default_factory=TrackerConfig)

    @property
    def changes_chambers(self) -> bool:
        return any(c.changes for s in self.segments or [] for c in s.chambers)
