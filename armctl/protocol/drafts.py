"""What compiling a protocol builds before the schedule: the flattened step list
(:class:`StepInfo`, what ``Segment.step_index`` indexes) and one :class:`Draft` per future
segment, at the protocol's nominal timing, remembering the YAML field that produced it.

:class:`StepBuilder` is what a step kind compiled outside the compiler (the sweep,
:mod:`armctl.protocol.sweep`; goto and path, :func:`armctl.control.steps.compile_tip_step`)
builds its drafts with."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from armctl.errors import InputError
from armctl.protocol import chambers as ch
from armctl.yamlio import Loc, _fmt_loc


@dataclass(frozen=True)
class StepInfo:
    """One entry of the flattened step list (what ``Segment.step_index`` indexes)."""

    index: int
    kind: str
    label: str
    loc: Loc
    line: int | None
    tags: dict[str, Any] = field(default_factory=dict)

    @property
    def field(self) -> str:
        return _fmt_loc(self.loc)


@dataclass
class Draft:
    step_index: int
    kind: str
    label: str
    start: np.ndarray
    end: np.ndarray
    duration_s: float | None  # nominal; None = exactly one sample
    loc: Loc  # the field that sets the timing (or the step)
    value_locs: dict[int, Loc]  # channel -> field that set its end value
    settle: tuple[float, float] | None = None  # (tol_kpa, settle_s)
    capture: bool = False
    tags: dict[str, Any] = field(default_factory=dict)
    ceil_samples: bool = False  # round the duration up (rate-given ramps never exceed the rate)
    n_nominal: int = 1


def n_samples(duration_s: float, rate_hz: float, ceil: bool = False) -> int:
    """Samples of ``duration_s`` at ``rate_hz``: the nearest whole number, or rounded up."""
    x = duration_s * rate_hz
    return math.ceil(x - 1e-9) if ceil else math.floor(x + 0.5)


@runtime_checkable
class StepBuilder(Protocol):
    """The compiler as a step kind sees it: the pressures reached so far, the arm, the
    protocol's chamber names and shape, and how to add steps, drafts and errors."""

    cur: np.ndarray  # kPa per chamber after the drafts so far
    arm: Any
    names: list[str]
    shape: ch.ChamberShape

    def err(self, msg: str, loc: Loc) -> InputError: ...

    def spec(self, fn: Any, *args: Any) -> Any: ...

    def chamber_list(self, value: Any, loc: Loc) -> list[int]: ...

    def new_step(
        self, kind: str, label: str, loc: Loc, tags: dict[str, Any] | None = None
    ) -> int: ...

    def add(
        self,
        step_index: int,
        kind: str,
        label: str,
        end: np.ndarray,
        duration_s: float | None,
        loc: Loc,
        value_locs: dict[int, Loc] | None = None,
        **kw: Any,
    ) -> None: ...
