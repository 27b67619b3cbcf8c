"""Columns from a topic's messages: every column a named 1-D numpy array.

Two sources, both generic (no topic is special-cased):

- a numpy structured array (``Log.table``) or its fields (``Log.columns``): each field a
  column; a fixed array field becomes one column per element, named by segment when the
  layout's doc says it has one value (or one x, y, z) per segment (``s1_kappa_per_mm``,
  ``s1_end_x_mm``), else by chamber when it has
  one element per chamber (``kpa`` -> ``s1c1_kpa``, ``channel_faults`` -> ``s1c1_faults``),
  by item when the layout names its items (markers: ``tip_position_x_mm``,
  ``tip_residual_px``), by x/y/z for 3-vectors, else by index; the layout's constant strings
  (a tracker's ``source``) become text columns, and a longer ``uint8`` array that is not per
  chamber or item (a frame's ``sha256``) one hex text column;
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

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import orjson

from armctl.export.names import element, identifier, unique
from armctl.log.topics import PER_SEGMENT, PER_SEGMENT_XYZ

Columns = dict[str, np.ndarray]
MAX_BYTES_AS_COLUMNS = 8  # a longer uint8 array (not per chamber or item) is one hex column
MAX_EXPAND = 32  # longer lists stay one text column (a backbone's points, an image's bytes)


# ---------------------------------------------------------------- structured arrays
def _element_names(
    field: str,
    shape: tuple[int, ...],
    channels: Sequence[str],
    names: Sequence[str] = (),
    doc: str = "",
) -> list[str]:
    if len(shape) == 1 and PER_SEGMENT in doc:  # the layout says: one (x, y, z) per segment
        if PER_SEGMENT_XYZ in doc and shape[0] % 3 == 0:
            per = [f"s{i + 1}_{field}" for i in range(shape[0] // 3)]
            return [element(p, j, 3) for p in per for j in range(3)]
        return [f"s{i + 1}_{field}" for i in range(shape[0])]
    k = len(names)
    if len(shape) == 1 and k and shape[0] in (k, 3 * k):  # per named item (a marker)
        if shape[0] == k:
            return [f"{n}_{field}" for n in names]
        return [element(f"{n}_{field}", j, 3) for n in names for j in range(3)]
    if len(shape) == 1 and channels and shape[0] == len(channels):
        base = field.removeprefix("channel_")
        return [f"{ch}_{base}" for ch in channels]
    names = [field]
    for k in shape:
        names = [element(n, i, k) for n in names for i in range(k)]
    return names


def from_structured(
    arr: np.ndarray | Mapping[str, np.ndarray],
    channels: Sequence[str] = (),
    names: Sequence[str] = (),
    constants: dict[str, str] | None = None,
    docs: Mapping[str, str] | None = None,
) -> Columns:
    """Every field of ``arr`` (a structured array, or its fields as ``Log.columns`` gives
    them) as 1-D columns (see the module doc); names are identifiers. ``names``: the items of
    the layout's ``names`` string (markers), which name the elements of a field with one or
    three (x, y, z) values per item; ``constants``: the layout's other constant strings, added
    as text columns; ``docs``: the layout's field docs (a field one value or one x, y, z per
    segment, :data:`armctl.log.topics.PER_SEGMENT`, is named by segment, ``s1_kappa_per_mm``,
    ``s1_end_x_mm``, never by chamber). The columns are views of ``arr``, not copies (a
    chamber's ``flat[:, j]`` of ``Log.columns`` is contiguous: a writer takes it as it is)."""
    out: Columns = {}
    taken: set[str] = set()
    fields: Mapping[str, np.ndarray]
    if isinstance(arr, np.ndarray):
        assert arr.dtype.names is not None
        fields = {f: arr[f] for f in arr.dtype.names}
    else:
        fields = arr
    n = len(next(iter(fields.values()))) if fields else 0
    for field, col in fields.items():
        if col.ndim == 1:
            out[unique(identifier(field, "f"), taken)] = col
            continue
        flat = col.reshape(n, int(np.prod(col.shape[1:])))  # (0, k) too: an empty topic
        width = flat.shape[1]
        if col.dtype.base == np.uint8 and width > MAX_BYTES_AS_COLUMNS and width not in (
            len(channels), len(names), 3 * len(names)
        ):  # a digest or raw bytes (a frame's sha256): one hex text column
            digits = np.ascontiguousarray(flat).tobytes().hex()
            hexes = np.empty(n, dtype=object)
            hexes[:] = [digits[2 * width * i : 2 * width * (i + 1)] for i in range(n)]
            out[unique(identifier(field, "f"), taken)] = hexes
            continue
        doc = (docs or {}).get(field, "")
        for j, name in enumerate(_element_names(field, col.shape[1:], channels, names, doc)):
            out[unique(identifier(name, "f"), taken)] = flat[:, j]
    for key, value in (constants or {}).items():
        text = np.empty(n, dtype=object)
        text[:] = value
        out[unique(identifier(key, "f"), taken)] = text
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


def _column(values: list[Any], kinds: set[type] | None = None) -> np.ndarray:
    """``values`` as one typed column (see the module doc); ``kinds``: their types, when
    already known."""
    kinds = set(map(type, values)) if kinds is None else set(kinds)
    missing = type(None) in kinds
    kinds.discard(type(None))
    if kinds == {bool} and not missing:
        return np.array(values, dtype=bool)
    if kinds and kinds <= {int} and not missing:
        try:
            return np.array(values, dtype=np.int64)
        except OverflowError:
            return np.array(values, dtype=np.float64)
    if kinds and kinds <= {int, float, bool}:
        if not missing:  # one C-level conversion
            return np.array(values, dtype=np.float64)
        return np.array([np.nan if v is None else v for v in values], dtype=np.float64)
    if not kinds:  # nothing but missing values
        return np.full(len(values), np.nan)
    out = np.empty(len(values), dtype=object)
    out[:] = [v if v is None or isinstance(v, str) else orjson.dumps(v).decode() for v in values]
    return out


def _generic(objs: Sequence[Any], reserved: Sequence[str]) -> Columns:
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


# -- the same flattening, compiled for each shape of a topic's messages ----------------
# Messages of one topic come in a few shapes (a protocol step's tags: about 8 in a long
# protocol). For each shape, one generated function returns every leaf and a signature
# (every list's and object's length, the names of named lists), each container bound to a
# local once (a scene's 80 leaves, six levels deep: 2x faster than a walk from the root per
# leaf); a message is tried against the shape of the message before it, then the others,
# and a message that fits none (another signature, or KeyError, TypeError, IndexError)
# compiles its own shape, up to MAX_SHAPES; past that it is flattened by _flat. A leaf whose
# values change kind (a number that becomes a list) sends the whole topic to _flat. The
# columns are the same either way.
class _Shape:
    def __init__(self) -> None:
        self.leaves: list[tuple[str, str, str]] = []  # (column key, expression, kind)
        self.sig: list[str] = []  # expressions
        self.lines: list[str] = []  # the function's body before its return: one per container

    def _node(self, expr: str) -> str:
        """A container's expression bound to a local once (each leaf below it one subscript
        from there, not a walk from the message's root: a scene's 80 leaves six deep)."""
        if expr.isidentifier():  # the message itself, or a container already bound
            return expr
        name = f"v{len(self.lines)}"
        self.lines.append(f"    {name} = {expr}")
        return name

    def walk(self, obj: Any, prefix: str, expr: str) -> None:
        if isinstance(obj, dict):
            e = self._node(expr)
            self.sig.append(f"len({e})")
            for k, v in obj.items():
                self.walk(v, f"{prefix}_{k}" if prefix else str(k), f"{e}[{str(k)!r}]")
        elif isinstance(obj, list):
            n = len(obj)
            e = self._node(expr)
            self.sig.append(f"len({e})")
            if n > MAX_EXPAND:
                self.leaves.append((prefix, e, "json"))
            elif all(_is_number(v) for v in obj):
                per_chamber = "chamber" in prefix
                for i in range(n):
                    name = element(prefix, i, 0 if per_chamber else n, chamber=per_chamber)
                    self.leaves.append((name, f"{e}[{i}]", "num"))
            elif all(isinstance(v, dict) for v in obj):
                named = all(isinstance(v.get("name"), str) for v in obj)
                for i, v in enumerate(obj):
                    at = self._node(f"{e}[{i}]")
                    if named:
                        self.sig.append(f"{at}['name']")
                        rest = {k: x for k, x in v.items() if k != "name"}
                        self.walk(rest, f"{prefix}_{v['name']}", at)
                    else:
                        self.sig.append(f"isinstance({at}.get('name'), str)")
                        self.walk(v, f"{prefix}_{i}", at)
            else:  # a short list of text or mixed values: its JSON text, as _flat has it
                self.leaves.append((prefix, e, "json"))
        else:
            self.leaves.append((prefix or "value", expr, "scalar"))

    def compile(self, first: Any) -> tuple[Any, tuple] | None:
        self.walk(first, "", "o")
        if not self.leaves:
            return None
        vals = ", ".join(e for _, e, _ in self.leaves)
        sig = f"({', '.join(self.sig)},)" if self.sig else "()"
        body = "".join(line + "\n" for line in self.lines)
        ns: dict[str, Any] = {}
        exec(f"def f(o):\n{body}    return ({vals},), {sig}\n", ns)  # expressions built above
        fn = ns["f"]
        return fn, fn(first)[1]


_NUMBER_KINDS = {int, float, type(None)}


MAX_SHAPES = 32  # shapes compiled per batch of a topic (a protocol step's tags: about 8)
_FITS = (KeyError, TypeError, IndexError, AttributeError)  # a message that is not the shape


class _Compiled:
    """One compiled shape and the messages that have it: their leaves, their row numbers."""

    def __init__(self, shape: _Shape, fn: Any, sig: tuple) -> None:
        self.fn, self.sig = fn, sig
        self.leaves = shape.leaves
        # a key that two leaves flatten to holds the later leaf's value, as in _flat
        self.pos = {k: i for i, (k, _, _) in enumerate(shape.leaves)}
        self.rows: list[tuple] = []
        self.at: list[int] = []

    def take(self, o: Any) -> tuple | None:
        try:
            v, sig = self.fn(o)
        except _FITS:
            return None
        return v if sig == self.sig else None


def _dumped(v: Any) -> bool:
    """Whether _flat keeps ``v`` (a leaf's value) as one value: a list as its JSON text."""
    if not isinstance(v, list):
        return not isinstance(v, dict)
    if len(v) > MAX_EXPAND or (v and isinstance(v[0], str)):  # a long list, a list of text
        return True
    return not (all(_is_number(x) for x in v) or all(isinstance(x, dict) for x in v))


def _compiled(o: Any) -> _Compiled | None:
    shape = _Shape()
    got = shape.compile(o)
    return None if got is None else _Compiled(shape, *got)


def from_json(objs: Sequence[Any], reserved: Sequence[str] = ()) -> Columns:
    """Columns of decoded JSON messages (see the module doc); ``reserved`` names (the time
    columns) are not used for message fields."""
    if not objs:
        return {}
    shapes: list[_Compiled] = []
    slow: dict[int, dict[str, Any]] = {}
    keys: dict[str, None] = {}  # in order of first appearance, as _generic has them
    last: _Compiled | None = None
    tried = 0  # shapes compiled (or found not compilable)
    for i, o in enumerate(objs):
        if last is not None:  # the shape of the message before (inline: the common case)
            try:
                v, sig = last.fn(o)
            except _FITS:
                sig = None
            if sig == last.sig:
                last.rows.append(v)
                last.at.append(i)
                continue
        hit, v = None, None
        for s in shapes:
            if s is not last and (v := s.take(o)) is not None:
                hit = s
                break
        if hit is None and tried < MAX_SHAPES:
            tried += 1
            if (hit := _compiled(o)) is not None:
                shapes.append(hit)
                keys.update(dict.fromkeys(hit.pos))
                v = hit.take(o)
        if hit is None or v is None:
            slow[i] = f = flat_message(o)
            keys.update(dict.fromkeys(f))
            continue
        hit.rows.append(v)
        hit.at.append(i)
        last = hit
    # each shape's leaves as columns; a leaf whose values changed kind (a number that became
    # a list) sends the whole topic to the general path
    by_shape: list[tuple[_Compiled, list[list[Any]], list[set[type]]]] = []
    for s in shapes:
        if not s.rows:
            continue
        cols = [list(c) for c in zip(*s.rows, strict=True)]
        col_kinds = []
        for (_, _, kind), values in zip(s.leaves, cols, strict=True):
            kinds = set(map(type, values))
            if (
                (kind == "num" and not kinds <= _NUMBER_KINDS)
                or (kind == "scalar" and (list in kinds or dict in kinds))
                or (kind == "json" and (dict in kinds or not all(map(_dumped, values))))
            ):
                return _generic(objs, reserved)
            if kind == "json" and list in kinds:
                values[:] = [orjson.dumps(x).decode() if isinstance(x, list) else x for x in values]
                kinds = set(map(type, values))
            col_kinds.append(kinds)
        by_shape.append((s, cols, col_kinds))
    n = len(objs)
    taken = set(reserved)
    out: Columns = {}
    for k in keys:
        parts = [(s.at, cols[s.pos[k]], ks[s.pos[k]]) for s, cols, ks in by_shape if k in s.pos]
        kinds: set[type] | None = None
        if len(parts) == 1 and len(parts[0][0]) == n:  # every message has this shape
            values, kinds = parts[0][1], parts[0][2]
        else:
            values = [None] * n
            for at, col, _ in parts:
                for i, x in zip(at, col, strict=True):
                    values[i] = x
            for i, f in slow.items():
                values[i] = f.get(k)
        out[unique(identifier(k, "f"), taken)] = _column(values, kinds)
    return out


# -- joining the columns of consecutive batches of one topic ---------------------------
def _as_text(a: np.ndarray) -> np.ndarray:
    out = np.empty(len(a), dtype=object)
    if a.dtype.kind == "f":
        out[:] = [None if v != v else orjson.dumps(v).decode() for v in a.tolist()]
    else:
        out[:] = [orjson.dumps(v).decode() for v in a.tolist()]
    return out


def _concat_column(parts: list[tuple[int, np.ndarray | None]]) -> np.ndarray:
    present = [a for _, a in parts if a is not None]
    missing = len(present) < len(parts)
    kinds = {a.dtype.kind for a in present}
    if "O" in kinds:  # text somewhere: text everywhere, as one batch would have it
        return np.concatenate(
            [
                np.full(n, None, dtype=object) if a is None
                else a if a.dtype == object else _as_text(a)
                for n, a in parts
            ]  # fmt: skip
        )
    if not missing and len({a.dtype for a in present}) == 1:
        return np.concatenate(present)
    if not missing and kinds == {"i"}:
        return np.concatenate(present).astype(np.int64)
    return np.concatenate(
        [np.full(n, np.nan) if a is None else a.astype(np.float64) for n, a in parts]
    )


def concat(parts: list[tuple[int, Columns]]) -> Columns:
    """The columns of consecutive batches (``(rows, columns)`` each) as one table: the union
    of the columns in order of appearance, each typed as :func:`from_json` types the
    values of every batch together (a column a batch lacks is missing there)."""
    if len(parts) == 1:
        return parts[0][1]
    names: dict[str, None] = {}
    for _, cols in parts:
        names.update(dict.fromkeys(cols))
    return {k: _concat_column([(n, cols.get(k)) for n, cols in parts]) for k in names}
