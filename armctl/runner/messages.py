"""What the control loop sends the log thread: typed items (an IntEnum kind first, so the log
thread dispatches on ``item[0]``), NamedTuples as cheap as the tuples they replace."""

from __future__ import annotations

from enum import IntEnum
from typing import Any, NamedTuple

import numpy as np


class Kind(IntEnum):
    SAMPLE = 0
    STEP = 1
    CAPTURE = 2
    EVENT = 3
    FINAL = 4


class Sample(NamedTuple):
    kind: Kind
    sample: int
    t_ns: int  # host monotonic time of the exchange
    late_ns: int  # start of the sample after its deadline
    step_index: int
    cmd: np.ndarray  # kPa
    reading: Any  # armctl.hal.base.Reading
    position: int  # samples of the schedule done (progress)
    seg_index: int


class Step(NamedTuple):
    kind: Kind
    sample: int
    t_ns: int
    seg_index: int


class Capture(NamedTuple):
    kind: Kind
    sample: int
    t_ns: int
    segment: Any  # armctl.protocol.schedule.Segment


class Event(NamedTuple):
    kind: Kind
    sample: int | None
    t_ns: int
    name: str
    level: str
    message: str


class Final(NamedTuple):
    kind: Kind
    sample: int
    t_ns: int
    zeros: np.ndarray


Item = Sample | Step | Capture | Event | Final
