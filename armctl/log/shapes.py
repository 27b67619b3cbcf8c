"""Shape checks for decoded log messages, used by readers of logs that may be damaged.

A message that decodes as JSON can still have the wrong shape (a list where an object
belongs, a string for a sample number, a pressure vector of the wrong length). Readers call
these on every message they use; each raises :class:`BadShape` (a ValueError) so the caller
skips the message and counts it, and nothing downstream meets a surprise.

    sample_row(o, "kpa", 6)  -> (sample, t_mono_ns, [6 floats, NaN for null])
    step(o), capture(o)      -> the message itself, checked
"""

from __future__ import annotations

import math
from typing import Any

MAX_INT = 2**62  # samples and nanosecond times fit numpy int64 with room to subtract
LIMIT = 1e300  # a number's magnitude from here on (and infinity) is refused


class BadShape(ValueError):
    """A message does not have the documented shape."""


def integer(v: Any, name: str, lo: int = -MAX_INT) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or not lo <= v < MAX_INT:
        raise BadShape(f"{name} is not an integer in range")
    return v


def vector(v: Any, width: int, name: str) -> list[float]:
    """``width`` numbers (null -> NaN); infinities are refused."""
    if not isinstance(v, list) or len(v) != width:
        raise BadShape(f"{name} is not a list of {width} numbers")
    out: list[float] = []
    for x in v:
        if x is None:
            out.append(math.nan)
        elif isinstance(x, (int, float)) and not isinstance(x, bool) and abs(x) < LIMIT:
            out.append(float(x))
        else:
            raise BadShape(f"{name} holds a value that is not a number")
    return out


def mapping(o: Any, what: str) -> dict[str, Any]:
    if not isinstance(o, dict):
        raise BadShape(f"{what} message is not an object")
    return o


def sample_row(o: Any, key: str, width: int, t_default: int | None = None) -> tuple:
    """(sample, t_mono_ns, values) of a per-sample message with ``key`` holding the values."""
    o = mapping(o, key)
    s = integer(o.get("sample"), "sample", 0)
    t_raw = o.get("t_mono_ns", t_default) if t_default is not None else o.get("t_mono_ns")
    return s, integer(t_raw, "t_mono_ns"), vector(o.get(key), width, key)


def _tagged(o: dict[str, Any], what: str) -> dict[str, Any]:
    integer(o.get("sample"), "sample", 0)
    integer(o.get("step_index", 0), "step_index")
    tags = o.get("tags") or {}
    if not isinstance(tags, dict) or not isinstance(o.get("label", ""), (str, type(None))):
        raise BadShape(f"{what} tags or label of the wrong type")
    return o


def step(o: Any) -> dict[str, Any]:
    o = _tagged(mapping(o, "step"), "step")
    integer(o.get("n_samples", 0), "n_samples", 0)
    return o


def capture(o: Any) -> dict[str, Any]:
    o = _tagged(mapping(o, "capture"), "capture")
    integer(o.get("t_mono_ns", 0), "t_mono_ns")
    return o


def markers(o: Any) -> tuple[int, int, list[tuple[str, list[float]]]]:
    """(sample, t_mono_ns, [(name, xyz with NaN for null)]) of a markers message."""
    o = mapping(o, "markers")
    s = integer(o.get("sample"), "sample", 0)
    t = integer(o.get("t_mono_ns"), "t_mono_ns")
    items = o.get("markers", [])
    if not isinstance(items, list):
        raise BadShape("markers is not a list")
    out = []
    for mk in items:
        mk = mapping(mk, "marker")
        name = mk.get("name")
        if not isinstance(name, str):
            raise BadShape("marker name is not a string")
        pos = mk.get("position_mm")
        out.append((name, [math.nan] * 3 if pos is None else vector(pos, 3, "position_mm")))
    return s, t, out


__all__ = ["BadShape", "capture", "integer", "markers", "mapping", "sample_row", "step", "vector"]
