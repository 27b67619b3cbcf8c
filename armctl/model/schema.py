"""The arm description file (YAML), validated with pydantic; unknown keys are rejected.

An arm is 1..N segments, base first. Each segment has three chambers at ``chamber_angles_deg``
(counter-clockwise from +x, default 90/210/330), ``chamber_offset_mm`` from the segment's
centre line, rest chamber lengths, a rigid ("dead") section after the bending section, and a
pressure -> length calibration (see :mod:`armctl.model.calibration` for how it is used).
"""

from __future__ import annotations

import math

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from armctl.model import plain
from armctl.model.checks import (
    MAX_LENGTH_MM,
    MIN_OFFSET_MM,
    check_finite,
    check_lengths,
    check_pressure_knots,
)
from armctl.model.plain import DEFAULT_ANGLES_DEG


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class CurveTable(_Strict):
    """Identified (pressure, length) points of one chamber kind, in increasing pressure."""

    pressure_kpa: list[float] = Field(min_length=2, description="strictly increasing, from 0 kPa")
    length_mm: list[float] = Field(min_length=2, description="chamber length at each pressure")

    @field_validator("pressure_kpa")
    @classmethod
    def _pressures(cls, v: list[float]) -> list[float]:
        return check_pressure_knots(v)

    @field_validator("length_mm")
    @classmethod
    def _lengths(cls, v: list[float]) -> list[float]:
        return check_lengths(v, "length_mm")

    @model_validator(mode="after")
    def _same_size(self) -> CurveTable:
        if len(self.pressure_kpa) != len(self.length_mm):
            raise ValueError(
                f"pressure_kpa has {len(self.pressure_kpa)} points but length_mm has "
                f"{len(self.length_mm)}"
            )
        return self


class Calibration(_Strict):
    """Per-segment pressure -> length curves.

    ``actuated``: length of a chamber against its own pressure (strictly increasing).
    ``passive``: length of each of the other two chambers of the segment against the pressure
    of the pressurised one (optional; absent means the passive chambers keep their length).
    """

    actuated: CurveTable
    passive: CurveTable | None = None

    @field_validator("actuated")
    @classmethod
    def _increasing(cls, v: CurveTable) -> CurveTable:
        ls = v.length_mm
        for i in range(1, len(ls)):
            if not ls[i] > ls[i - 1]:
                raise ValueError(
                    f"length_mm must be strictly increasing with pressure (entry {i}: "
                    f"{ls[i]} <= {ls[i - 1]}), or the calibration cannot be inverted"
                )
        return v

    @model_validator(mode="after")
    def _passive_covers(self) -> Calibration:
        if self.passive is not None and (
            self.passive.pressure_kpa[-1] < self.actuated.pressure_kpa[-1]
        ):
            raise ValueError(
                f"passive.pressure_kpa ends at {self.passive.pressure_kpa[-1]} kPa but actuated "
                f"goes to {self.actuated.pressure_kpa[-1]} kPa: passive must cover the range"
            )
        return self


class Ballooning(_Strict):
    """The effective chamber offset d(p) against the segment's highest chamber pressure: a
    non-decreasing table starting at 0 kPa with the segment's ``chamber_offset_mm``."""

    pressure_kpa: list[float] = Field(min_length=2, description="strictly increasing, from 0 kPa")
    offset_mm: list[float] = Field(min_length=2, description="effective offset d(p), mm")
    length_loss: list[float] | None = Field(
        default=None,
        description="fraction of the segment's mean elongation lost at each pressure (from 0)",
    )

    @field_validator("pressure_kpa")
    @classmethod
    def _pressures(cls, v: list[float]) -> list[float]:
        return check_pressure_knots(v)

    @field_validator("offset_mm")
    @classmethod
    def _offsets(cls, v: list[float]) -> list[float]:
        check_lengths(v, "offset_mm")
        for i in range(1, len(v)):
            if v[i] < v[i - 1]:
                raise ValueError(
                    f"must not decrease with pressure (entry {i}: {v[i]} < {v[i - 1]})"
                )
        return v

    @field_validator("length_loss")
    @classmethod
    def _loss(cls, v: list[float] | None) -> list[float] | None:
        if v is None:
            return v
        check_finite(v, "length_loss")
        if v[0] != 0.0:
            raise ValueError(f"must start at 0 (no loss at 0 kPa), not {v[0]}")
        for i in range(1, len(v)):
            if v[i] < v[i - 1] or v[i] >= 1.0:
                raise ValueError(
                    f"must not decrease with pressure and stay below 1 (entry {i}: {v[i]})"
                )
        return v

    @model_validator(mode="after")
    def _same_size(self) -> Ballooning:
        if len(self.pressure_kpa) != len(self.offset_mm):
            raise ValueError(
                f"pressure_kpa has {len(self.pressure_kpa)} points but offset_mm has "
                f"{len(self.offset_mm)}"
            )
        if self.length_loss is not None and len(self.length_loss) != len(self.pressure_kpa):
            raise ValueError(
                f"pressure_kpa has {len(self.pressure_kpa)} points but length_loss has "
                f"{len(self.length_loss)}"
            )
        return self


class GravitySag(_Strict):
    """Each marker moves along ``direction`` (base frame) by per_mm2 * r^2, r its distance
    from the base's axis along ``direction``."""

    per_mm2: float = Field(ge=0, description="sag (mm) per squared lever arm (mm^2)")
    direction: list[float] = Field(
        default_factory=lambda: [0.0, 0.0, -1.0], min_length=3, max_length=3
    )

    @field_validator("per_mm2")
    @classmethod
    def _finite(cls, v: float) -> float:
        if not math.isfinite(v):
            raise ValueError("must be finite")
        return v

    @field_validator("direction")
    @classmethod
    def _unit(cls, v: list[float]) -> list[float]:
        check_finite(v, "direction")
        n = math.sqrt(sum(x * x for x in v))
        if not n > 0:
            raise ValueError("must be a non-zero vector")
        return [x / n for x in v]


class SegmentConfig(_Strict):
    name: str | None = Field(default=None, description="label, default s1, s2, ...")
    chamber_offset_mm: float = Field(
        ge=MIN_OFFSET_MM, le=MAX_LENGTH_MM, description="d: centre line to chamber (outer wall)"
    )
    chamber_angles_deg: list[float] = Field(
        default_factory=lambda: list(DEFAULT_ANGLES_DEG), min_length=3, max_length=3
    )
    rest_lengths_mm: list[float] = Field(min_length=3, max_length=3)
    dead_length_mm: float = Field(
        ge=0, le=MAX_LENGTH_MM, description="rigid section after the bending section"
    )
    calibration: Calibration | None = Field(
        default=None, description="the segment's curves (every chamber); see chamber_calibration"
    )
    chamber_calibration: list[Calibration] | None = Field(
        default=None,
        min_length=3,
        max_length=3,
        description="per-chamber curves c1, c2, c3 (override calibration): a chamber's own "
        "length against its pressure, and the others' against it",
    )
    ballooning: Ballooning | None = Field(default=None, description="effective offset d(p)")
    marker_offset_mm: list[float] | None = Field(
        default=None,
        min_length=3,
        max_length=3,
        description="the segment-end marker in the segment's end frame (mm)",
    )

    @field_validator("marker_offset_mm")
    @classmethod
    def _marker(cls, v: list[float] | None) -> list[float] | None:
        if v is not None:
            check_finite(v, "marker_offset_mm")
        return v

    @model_validator(mode="after")
    def _curves(self) -> SegmentConfig:
        if self.calibration is None and self.chamber_calibration is None:
            raise ValueError("needs calibration (the segment's curves) or chamber_calibration")
        if self.ballooning is not None:
            b = self.ballooning
            if abs(b.offset_mm[0] - self.chamber_offset_mm) > 1e-9 * self.chamber_offset_mm:
                raise ValueError(
                    f"ballooning.offset_mm starts at {b.offset_mm[0]} mm but chamber_offset_mm "
                    f"is {self.chamber_offset_mm}: d(0) is the chamber offset"
                )
            top = max(c.actuated.pressure_kpa[-1] for c in self.curves())
            if b.pressure_kpa[-1] < top:
                raise ValueError(
                    f"ballooning.pressure_kpa ends at {b.pressure_kpa[-1]} kPa but the "
                    f"calibration goes to {top} kPa: it must cover the range"
                )
        return self

    def curves(self) -> list[Calibration]:
        """The curves of chambers c1, c2, c3 (the per-chamber ones, else the segment's)."""
        return plain.chamber_curves(self)

    @field_validator("chamber_offset_mm", "dead_length_mm")
    @classmethod
    def _finite(cls, v: float) -> float:
        if not math.isfinite(v):
            raise ValueError("must be finite")
        return v

    @field_validator("rest_lengths_mm")
    @classmethod
    def _rest(cls, v: list[float]) -> list[float]:
        return check_lengths(v, "rest_lengths_mm")

    @field_validator("chamber_angles_deg")
    @classmethod
    def _angles(cls, v: list[float]) -> list[float]:
        check_finite(v, "chamber_angles_deg")
        # the three chambers must span the plane: (cos, sin) differences not collinear
        c = [math.cos(math.radians(a)) for a in v]
        s = [math.sin(math.radians(a)) for a in v]
        det = (c[1] - c[0]) * (s[2] - s[0]) - (c[2] - c[0]) * (s[1] - s[0])
        if abs(det) < 0.1:
            raise ValueError("the three chamber angles must be well spread around the axis")
        return v


class ArmConfig(_Strict):
    name: str = "arm"
    description: str | None = None
    segments: list[SegmentConfig] = Field(min_length=1)
    gravity_sag: GravitySag | None = Field(default=None, description="optional marker sag")

    @model_validator(mode="after")
    def _names(self) -> ArmConfig:
        names = self.segment_names()
        if len(set(names)) != len(names):
            raise ValueError(f"segment names must be unique, got {names}")
        return self

    def segment_names(self) -> list[str]:
        return plain.segment_names(self.segments)

    def chamber_names(self) -> list[str]:
        """Segment-major chamber names s1c1, s1c2, s1c3, s2c1, ... (whatever the segment names)."""
        return plain.chamber_names(len(self.segments))
