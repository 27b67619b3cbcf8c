"""A plain, pydantic-free view of an arm description (the built-in arm's fast start-up).

:func:`armctl.model.load_arm` builds the built-in arm (a shipped, tested file) from this view,
so ``armctl predict`` does not import pydantic; ``Arm.config`` validates the same data with
:class:`armctl.model.schema.ArmConfig` on first use. The view has the attributes and defaults
of ``ArmConfig`` that the model reads (floats as floats, absent optional keys as their
defaults); ``tests/test_model_arm.py`` checks it equals the validated model.
"""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

CHAMBERS_PER_SEGMENT = 3
DEFAULT_ANGLES_DEG = (90.0, 210.0, 330.0)


def segment_names(segments: list[Any]) -> list[str]:
    return [s.name or f"s{i + 1}" for i, s in enumerate(segments)]


def chamber_names(n_segments: int) -> list[str]:
    """Segment-major chamber names s1c1, s1c2, s1c3, s2c1, ... (whatever the segment names)."""
    return [f"s{i + 1}c{j + 1}" for i in range(n_segments) for j in range(CHAMBERS_PER_SEGMENT)]


def chamber_curves(seg: Any) -> list[Any]:
    """The calibration of each of a segment's chambers: its ``chamber_calibration`` (three
    per-chamber curve sets) when given, else the segment's ``calibration`` three times."""
    per = getattr(seg, "chamber_calibration", None)
    if per is not None:
        return list(per)
    return [seg.calibration] * CHAMBERS_PER_SEGMENT


def has_model_terms(spec: Any) -> bool:
    """Whether an arm uses any term beyond the paper's model (ballooning, markers, sag)."""
    if getattr(spec, "gravity_sag", None) is not None:
        return True
    return any(
        getattr(s, "ballooning", None) is not None
        or getattr(s, "marker_offset_mm", None) is not None
        for s in spec.segments
    )


def _floats(v: list[Any]) -> list[float]:
    return [float(x) for x in v]


def _curve(d: dict[str, Any] | None) -> SimpleNamespace | None:
    if d is None:
        return None
    return SimpleNamespace(
        pressure_kpa=_floats(d["pressure_kpa"]), length_mm=_floats(d["length_mm"])
    )


class ArmView:
    """``ArmConfig``'s attributes from already-valid data (no checks: see the module doc)."""

    def __init__(self, data: dict[str, Any]) -> None:
        self.name: str = data.get("name", "arm")
        self.description: str | None = data.get("description")
        self.segments: list[Any] = [
            SimpleNamespace(
                name=s.get("name"),
                chamber_offset_mm=float(s["chamber_offset_mm"]),
                chamber_angles_deg=_floats(s.get("chamber_angles_deg", DEFAULT_ANGLES_DEG)),
                rest_lengths_mm=_floats(s["rest_lengths_mm"]),
                dead_length_mm=float(s["dead_length_mm"]),
                calibration=SimpleNamespace(
                    actuated=_curve(s["calibration"]["actuated"]),
                    passive=_curve(s["calibration"].get("passive")),
                ),
                chamber_calibration=None,
                ballooning=None,
                marker_offset_mm=None,
            )
            for s in data["segments"]
        ]
        for s in data["segments"]:  # the built-in arm is the paper's: none of the new terms
            for key in ("chamber_calibration", "ballooning", "marker_offset_mm"):
                if s.get(key) is not None:
                    raise ValueError(f"{key}: not read by the plain view")
        if data.get("gravity_sag") is not None:
            raise ValueError("gravity_sag: not read by the plain view")
        self.gravity_sag = None

    def segment_names(self) -> list[str]:
        return segment_names(self.segments)

    def chamber_names(self) -> list[str]:
        return chamber_names(len(self.segments))
