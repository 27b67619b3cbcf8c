"""The protocol file's schema (pydantic v2; unknown keys are rejected everywhere).

Every step is a mapping with a ``kind``: ``set``, ``ramp``, ``hold``, ``capture``, ``repeat``,
``sweep``, ``vent``, or the tip-space ``goto`` and ``path`` (closed loop,
:mod:`armctl.control`). Pressure maps and chamber lists are kept as written (``Any``) and
checked by :mod:`armctl.protocol.chambers` with their exact YAML location; everything else is
typed here. docs/protocols.md documents every field.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Discriminator,
    Field,
    Tag,
    field_validator,
    model_validator,
)

#: Seconds, > 0, finite; ints accepted, strings and booleans rejected.
PosSeconds = Annotated[float, Field(strict=True, gt=0, allow_inf_nan=False)]
NonNegSeconds = Annotated[float, Field(strict=True, ge=0, allow_inf_nan=False)]
PosFloat = Annotated[float, Field(strict=True, gt=0, allow_inf_nan=False)]
NonNegKpa = Annotated[float, Field(strict=True, ge=0, allow_inf_nan=False)]
Count = Annotated[int, Field(strict=True, ge=1)]

MAX_RATE_HZ = 10_000.0


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


def _exactly_one(model: BaseModel, a: str, b: str) -> None:
    """ValueError unless exactly one of the fields ``a`` and ``b`` of ``model`` is given."""
    if (getattr(model, a) is None) == (getattr(model, b) is None):
        raise ValueError(f"give exactly one of {a} or {b}")


class SettleSpec(_Strict):
    """End a hold once every measured pressure is within ``tol_kpa`` of its command for
    ``settle_s`` in a row; give up (and go on) after ``timeout_s``."""

    tol_kpa: PosFloat
    settle_s: PosSeconds
    timeout_s: PosSeconds

    @model_validator(mode="after")
    def _order(self) -> SettleSpec:
        if self.timeout_s < self.settle_s:
            raise ValueError(
                f"timeout_s ({self.timeout_s:g}) must be at least settle_s ({self.settle_s:g})"
            )
        return self


class SetStep(_Strict):
    """Jump to the given pressures in one sample; chambers not named keep their pressure."""

    kind: Literal["set"]
    kpa: Any
    label: str | None = None


class RampStep(_Strict):
    """Move linearly to ``target_kpa`` over ``duration_s`` (or at ``rate_kpa_s``)."""

    kind: Literal["ramp"]
    target_kpa: Any
    duration_s: PosSeconds | None = None
    rate_kpa_s: PosFloat | None = None
    label: str | None = None

    @model_validator(mode="after")
    def _timing(self) -> RampStep:
        _exactly_one(self, "duration_s", "rate_kpa_s")
        return self


class HoldStep(_Strict):
    """Keep the pressures for ``duration_s``, or until they settle (``settle``)."""

    kind: Literal["hold"]
    duration_s: PosSeconds | None = None
    settle: SettleSpec | None = None
    label: str | None = None

    @model_validator(mode="after")
    def _timing(self) -> HoldStep:
        _exactly_one(self, "duration_s", "settle")
        return self


class CaptureStep(_Strict):
    """A capture mark: a measurement (and camera frames) is taken at its first sample."""

    kind: Literal["capture"]
    label: str | None = None
    duration_s: PosSeconds | None = None  # hold this long after the mark (default 1 sample)
    tags: dict[str, str | int | float | bool] = Field(default_factory=dict)


class VentStep(_Strict):
    """Command 0 kPa on the chambers (default every chamber), at once or over duration_s."""

    kind: Literal["vent"]
    chambers: Any = None
    duration_s: PosSeconds | None = None
    label: str | None = None


class RepeatStep(_Strict):
    """Run ``steps`` ``count`` times."""

    kind: Literal["repeat"]
    count: Count
    steps: list[Step] = Field(min_length=1)
    label: str | None = None


SweepAxis = Literal["group", "level", "repetition"]
#: What a sweep does between its levels: ``vent`` (each point rises from 0 kPa and is vented),
#: ``hold`` (a staircase: level to level without venting, vented at the end) or ``down`` (a
#: hysteresis loop: up through the levels, back down through them, vented at the end).
SweepReturn = Literal["vent", "hold", "down"]
LevelList = Annotated[list[NonNegKpa], Field(min_length=1)]
#: ``levels_kpa`` as a mapping: each chamber (``s1c1``, ``4``, ``s2``) or group of chambers
#: pressurised together (``s1c1+s1c2``) with its own levels.
GroupLevels = Annotated[dict[Any, LevelList], Field(min_length=1)]  # keys: chambers.parse_group_key


def _levels_form(v: Any) -> str:
    return "map" if isinstance(v, dict) else "list"


#: A list (every group the same levels) or a mapping (each group its own); errors name only
#: the form that was written.
LevelsKpa = Annotated[
    Annotated[LevelList, Tag("list")] | Annotated[GroupLevels, Tag("map")],
    Discriminator(_levels_form),
]


class SweepStep(_Strict):
    """levels x groups x repetitions: each point rises to the level, (settles,) is captured and
    held; with ``return: vent`` (the default) every point is then vented and rested, with
    ``hold`` or ``down`` only the last point of each run through the levels. A group is one
    chamber or several pressurised together; ``levels_kpa`` may give each group its levels."""

    kind: Literal["sweep"]
    name: str = Field(min_length=1)
    levels_kpa: LevelsKpa = Field(
        description="kPa: a list of levels for every group, or a mapping from a chamber or "
        "group (s1c1, 4, s2, s1c1+s1c2) to its own levels"
    )
    chambers: list[Any] | None = None
    segments: list[Count] | None = None
    segment_chambers: list[Count] = Field(default_factory=lambda: [1], min_length=1)
    repetitions: Count = 1
    return_: SweepReturn = Field(
        "vent",
        alias="return",
        description="between levels: vent (each point from 0 kPa), hold (a staircase) or down "
        "(a hysteresis loop: up through the levels and back down); hold and down vent at the end",
    )
    rise_s: NonNegSeconds = 0.0
    settle: SettleSpec | None = None
    hold_s: NonNegSeconds = 0.0
    vent_s: NonNegSeconds = 0.0
    rest_s: NonNegSeconds = 0.0
    capture: bool = True
    order: list[SweepAxis] = Field(default_factory=lambda: ["group", "level", "repetition"])
    label: str | None = None

    @field_validator("levels_kpa", mode="before")
    @classmethod
    def _levels_is_list_or_mapping(cls, v: Any) -> Any:
        if not isinstance(v, (list, dict)):
            raise ValueError(
                "levels_kpa is a list of levels ([20, 40]) or a mapping from chambers to their "
                f"levels ({{s1c1: [20, 40], s2c1: [10, 30]}}), got {v!r}"
            )
        return v

    @model_validator(mode="after")
    def _check(self) -> SweepStep:
        if isinstance(self.levels_kpa, dict):
            if self.chambers is not None or self.segments is not None:
                raise ValueError(
                    "levels_kpa as a mapping names the groups itself: leave out chambers and "
                    "segments"
                )
        else:
            _exactly_one(self, "chambers", "segments")
        if self.chambers is not None and not self.chambers:
            raise ValueError("chambers must name at least one chamber or group")
        if self.segments is not None and not self.segments:
            raise ValueError("segments must name at least one segment")
        if sorted(self.order) != ["group", "level", "repetition"]:
            raise ValueError("order must list group, level and repetition once each")
        return self

    @property
    def loop_order(self) -> list[SweepAxis]:
        """The loop nesting, outermost first. With ``return: hold`` or ``down`` the levels run
        in a row (innermost), so the default is then [group, repetition, level]."""
        if self.return_ != "vent" and "order" not in self.model_fields_set:
            return ["group", "repetition", "level"]
        return list(self.order)


TipMm = Annotated[
    list[Annotated[float, Field(strict=True, allow_inf_nan=False)]],
    Field(min_length=3, max_length=3),
]


class GotoStep(_Strict):
    """Closed loop: bring the measured tip to ``tip_mm`` within ``tolerance_mm`` (needs a live
    tracker); the run aborts (exit 1, safe state) if it cannot within ``timeout_s``."""

    kind: Literal["goto"]
    tip_mm: TipMm
    tolerance_mm: PosFloat = 0.5
    timeout_s: PosSeconds = 20.0
    max_iterations: Count = 15
    hold_s: NonNegSeconds = 0.0
    label: str | None = None


class PathStep(_Strict):
    """A tip-space path: ``closed`` runs the closed loop at every waypoint; ``learned`` runs it
    at the first and the last and goes open loop in between, with the tip correction learned
    at the waypoint before (measured tip minus the model's tip)."""

    kind: Literal["path"]
    waypoints_mm: list[TipMm] = Field(min_length=2)
    mode: Literal["closed", "learned"] = "closed"
    tolerance_mm: PosFloat = 0.5
    timeout_s: PosSeconds = 20.0  # per waypoint
    max_iterations: Count = 15
    hold_s: NonNegSeconds = 0.0  # per waypoint
    label: str | None = None


Step = Annotated[
    SetStep
    | RampStep
    | HoldStep
    | CaptureStep
    | VentStep
    | RepeatStep
    | SweepStep
    | GotoStep
    | PathStep,
    Field(discriminator="kind"),
]
RepeatStep.model_rebuild()


class Limits(_Strict):
    """Safety limits, checked over the whole compiled schedule before anything moves."""

    max_pressure_kpa: Any = 100.0
    max_slew_kpa_s: PosFloat | None = None
    max_step_kpa: PosFloat | None = None


class CamerasSpec(_Strict):
    """The protocol's cameras (``armctl run --cameras/--camera-config/--camera-opt`` override
    it): a backend, an optional camera config file (relative to the protocol file) and
    ``--camera-opt`` style overrides. Checked against the camera config before anything moves
    (:mod:`armctl.protocol.cameras`)."""

    backend: str
    config: str | None = Field(None, min_length=1)
    options: dict[str, Any] = Field(default_factory=dict)

    @field_validator("backend")
    @classmethod
    def _known_backend(cls, v: str) -> str:
        # lazy: the camera registry imports numpy; a protocol loads without it
        from armctl.cameras.registry import REGISTRY

        if v not in REGISTRY or v == "none":
            raise ValueError(
                f"unknown camera backend {v!r} (choose from {', '.join(REGISTRY.names())})"
            )
        return v


class Protocol(_Strict):
    name: str = Field(min_length=1)
    description: str = ""
    arm: str | None = None
    rig: str | None = None
    rate_hz: Annotated[float, Field(strict=True, gt=0, le=MAX_RATE_HZ, allow_inf_nan=False)] = 100.0
    limits: Limits = Field(default_factory=Limits)
    metadata: dict[str, str | int | float | bool] = Field(default_factory=dict)
    cameras: CamerasSpec | None = None
    steps: list[Step] = Field(min_length=1)
