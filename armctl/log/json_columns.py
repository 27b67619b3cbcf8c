"""Columns from decoded JSON messages: one numpy array per field, checked a column at a time.

A format-1 log's per-sample topics are JSON; orjson decodes them (:mod:`armctl.log.json_reads`)
and these helpers turn one field of every message into one array, with a mask of the rows
whose value has the documented shape. They accept and refuse exactly what the per-value
checks of :mod:`armctl.log.shapes` do (null is NaN, booleans and text are not numbers,
infinities and magnitudes >= 1e300 are refused), but check the whole column at once: numpy
converts the lists, a set of the values' types rules out text and booleans, and only a
column holding an odd value is checked value by value.

    objs, ok = dicts(objs)                       # non-objects -> {} and not ok
    s, ok_s = integers([o.get("sample") for o in objs], lo=0)
    kpa, ok_k = vectors([o.get("kpa") for o in objs], 6)
"""

from __future__ import annotations

from itertools import chain, repeat
from operator import itemgetter
from typing import Any

import numpy as np

from armctl.log import shapes

LIMIT = shapes.LIMIT  # what shapes.vector refuses, checked a column at a time
_FINITE_TYPES = {float, int}
_NUMBER_TYPES = {float, int, type(None)}
_EMPTY: dict[str, Any] = {}


def dicts(vals: list[Any]) -> tuple[list[dict[str, Any]], np.ndarray]:
    """The objects, a non-object replaced by ``{}`` (so that ``.get`` works on every row),
    and the mask of the rows that are objects."""
    if set(map(type, vals)) <= {dict}:  # the usual case, without a Python loop
        return vals, np.ones(len(vals), bool)
    ok = np.fromiter((type(v) is dict for v in vals), bool, len(vals))
    return [v if type(v) is dict else _EMPTY for v in vals], ok


def integers(vals: list[Any], lo: int = -shapes.MAX_INT) -> tuple[np.ndarray, np.ndarray]:
    """int64 column (0 where refused) and mask: integers (not booleans) in [lo, MAX_INT)."""
    if set(map(type, vals)) <= {int}:
        try:
            a = np.array(vals, dtype=np.int64)
        except OverflowError:
            pass
        else:
            return a, (a >= lo) & (a < shapes.MAX_INT)
    ok = np.fromiter((type(v) is int and lo <= v < shapes.MAX_INT for v in vals), bool, len(vals))
    return np.array([v if k else 0 for v, k in zip(vals, ok, strict=True)], np.int64), ok


def numbers(vals: list[Any]) -> tuple[np.ndarray, np.ndarray]:
    """float64 column (null -> NaN; NaN where refused) and mask of the accepted values."""
    if set(map(type, vals)) <= _NUMBER_TYPES:
        try:
            a = np.array(vals, dtype=float)  # null -> NaN
        except OverflowError:  # an integer beyond float range
            pass
        else:
            return a, ~(np.abs(a) >= LIMIT)
    a = np.full(len(vals), np.nan)
    ok = np.zeros(len(vals), bool)
    for i, v in enumerate(vals):
        try:
            a[i] = shapes.vector([v], 1, "value")[0]
        except shapes.BadShape:
            continue
        ok[i] = True
    return a, ok


def vectors(vals: list[Any], width: int) -> tuple[np.ndarray, np.ndarray]:
    """(n, width) float64 column and mask: each value a list of ``width`` numbers (null ->
    NaN); a refused row is all NaN."""
    n = len(vals)
    if width and set(map(type, vals)) == {list} and set(map(len, vals)) == {width}:
        types = set(map(type, chain.from_iterable(vals)))  # the usual column: one conversion
        a: np.ndarray | None
        try:
            if types <= _FINITE_TYPES:
                a = np.fromiter(chain.from_iterable(vals), float, n * width).reshape(n, width)
            else:
                a = np.array(vals, dtype=float) if types <= _NUMBER_TYPES else None
        except OverflowError:  # an integer beyond float range
            a = None
        if a is not None:
            ok: np.ndarray = ~(np.abs(a) >= LIMIT).any(axis=1)
            if not ok.all():
                a[~ok] = np.nan
            return a, ok
    out = np.full((n, width), np.nan)
    shaped = np.fromiter((type(v) is list and len(v) == width for v in vals), bool, n)
    if width == 0 or not shaped.any():
        return out, shaped
    rows = vals if shaped.all() else [v for v, k in zip(vals, shaped, strict=True) if k]
    flat, ok = numbers(list(chain.from_iterable(rows)))
    ok_rows = np.asarray(ok.reshape(-1, width).all(axis=1))
    out[shaped] = np.where(ok_rows[:, None], flat.reshape(-1, width), np.nan)
    shaped[shaped] = ok_rows
    return out, shaped


def column(objs: list[dict[str, Any]], key: str, default: Any = None) -> list[Any]:
    """``[o.get(key, default) for o in objs]``, without a Python loop."""
    return list(map(dict.get, objs, repeat(key, len(objs)), repeat(default, len(objs))))


def columns(objs: list[dict[str, Any]], keys: dict[str, Any]) -> dict[str, list[Any]]:
    """:func:`column` of each key (``keys``: key -> default) in one pass over the objects
    when every object has every key (each pass over millions of objects is memory-bound)."""
    if len(keys) > 1 and objs:
        try:
            got = list(zip(*map(itemgetter(*keys), objs), strict=True))
        except KeyError:  # a key some object leaves out: one pass per key
            pass
        else:
            return {k: list(v) for k, v in zip(keys, got, strict=True)}
    return {k: column(objs, k, d) for k, d in keys.items()}


__all__ = ["column", "columns", "dicts", "integers", "numbers", "vectors"]
