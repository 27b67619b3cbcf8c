"""Columns from a topic's messages: every column a named 1-D numpy array.

Two sources, both generic (no topic is special-cased):

- a numpy structured array (``Log.table``): each field a column; a fixed array field becomes
  one column per element, named by chamber when it has one element per chamber (``kpa`` ->
  ``s1c1_kpa``, ``channel_faults`` -> ``s1c1_faults``), by x/y/z for 3-vectors, else by index;
- decoded JSON messages: nested objects join their keys with ``_``; a short list of numbers
  becomes one column per element; a list of objects that each have a ``name`` (markers, tf
  frames) is keyed by that name (wide: ``markers_tip_position_x_mm``, one row per message);
  a list under a key naming chambers numbers them from 1 (``chamber_lengths_c1_mm``); any
  other list of objects by index; a long or ragged list is kept as its JSON text. Columns are
  the union over the messages (a missing value is NaN, or empty text).

Column types: int64 when every value is an integer, float64 when numbers (None/missing is
NaN), bool when every value is a boolean, else text (an object array of ``str``/``None``).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import orjson

from armctl.export.names import element, identifier, unique

Columns = dict[str, np.ndarray]
MAX_EXPAND = 32  # longer lists stay one text column (a backbone's points, an image's bytes)


# ---------------------------------------------------------------- structured arrays
def _element_names(field: str, shape: tuple[int, ...], channels: Sequence[str]) -> list[str]:
    if len(shape) == 1 and channels and shape[0] == len(channels):
        base = field.removeprefix("channel_")
        return [f"{ch}_{base}" for ch in channels]
    names = [field]
    for k in shape:
        names = [element(n, i, k) for n in names for i in range(k)]
    return names


def from_structured(arr: np.ndarray, channels: Sequence[str] = ()) -> Columns:
    """Every field of ``arr`` as 1-D columns (see the module doc); names are identifiers."""
    out: Columns = {}
    taken: set[str] = set()
    n = len(arr)
    assert arr.dtype.names is not None
    for field in arr.dtype.names:
        col = arr[field]
        if col.ndim == 1:
            out[unique(identifier(field, "f"), taken)] = np.ascontiguousarray(col)
            continue
        names = _element_names(field, col.shape[1:], channels)
        flat = col.reshape(n, -1)
        for j, name in enumerate(names):
            out[unique(identifier(name, "f"), taken)] = np.ascontiguousarray(flat[:, j])
    return out


# ---------------------------------------------------------------- JSON messages
def _is_number(v: Any) -> bool:
    return v is None or (isinstance(v, (int, float)) and not isinstance(v, bool))


def _flat(obj: Any, prefix: str, out: dict[str, Any]) -> None:
    if isinstance(obj, dict):
        for k, v in obj.items():
            _flat(v, f"{prefix}_{k}" if prefix else str(k), out)
    elif isinstance(obj, list):
        n = len(obj)
        if n > MAX_EXPAND:
            out[prefix] = orjson.dumps(obj).decode()
        elif all(_is_number(v) for v in obj):
            per_chamber = "chamber" in prefix
            for i, v in enumerate(obj):
                out[element(prefix, i, 0 if per_chamber else n, chamber=per_chamber)] = v
        elif all(isinstance(v, dict) for v in obj):
            named = all(isinstance(v.get("name"), str) for v in obj)
            for i, v in enumerate(obj):
                if named:
                    rest = {k: x for k, x in v.items() if k != "name"}
                    _flat(rest, f"{prefix}_{v['name']}", out)
                else:
                    _flat(v, f"{prefix}_{i}", out)
        else:
            out[prefix] = orjson.dumps(obj).decode()
    else:
        out[prefix or "value"] = obj


def flat_message(obj: Any) -> dict[str, Any]:
    """One decoded message as {column: scalar} (keys not yet identifiers)."""
    out: dict[str, Any] = {}
    _flat(obj, "", out)
    return out


def _column(values: list[Any]) -> np.ndarray:
    kinds = {type(v) for v in values}
    kinds.discard(type(None))
    missing = any(v is None for v in values)
    if kinds == {bool} and not missing:
        return np.array(values, dtype=bool)
    if kinds and kinds <= {int} and not missing:
        try:
            return np.array(values, dtype=np.int64)
        except OverflowError:
            return np.array(values, dtype=np.float64)
    if kinds and kinds <= {int, float, bool}:
        return np.array([np.nan if v is None else float(v) for v in values], dtype=np.float64)
    if not kinds:  # nothing but missing values
        return np.full(len(values), np.nan)
    out = np.empty(len(values), dtype=object)
    out[:] = [v if v is None or isinstance(v, str) else orjson.dumps(v).decode() for v in values]
    return out


def from_json(objs: Sequence[Any], reserved: Sequence[str] = ()) -> Columns:
    """Columns of decoded JSON messages (see the module doc); ``reserved`` names (the time
    columns) are not used for message fields."""
    flats = [flat_message(o) for o in objs]
    keys: dict[str, None] = {}
    for f in flats:
        keys.update(dict.fromkeys(f))
    taken = set(reserved)
    out: Columns = {}
    for k in keys:
        name = unique(identifier(k, "f"), taken)
        out[name] = _column([f.get(k) for f in flats])
    return out
