"""Chamber references and pressure maps as written in protocol files.

A chamber is named by its 1-based index in segment-major order (``4`` is segment 2 chamber 1
on a three-chamber arm) or by ``"s<segment>c<chamber>"`` (``"s2c1"``). ``"s<segment>"`` means
every chamber of that segment and ``"all"`` every chamber.

A *pressure map* (``kpa`` of ``set``, ``target_kpa`` of ``ramp``, ``limits.max_pressure_kpa``)
is one of:

* a number: every chamber,
* a list of numbers: one per chamber, in chamber order (its length must match the arm),
* a mapping from chamber references to numbers; a segment key (``s1``) may also map to a list
  of one number per chamber of the segment or to a mapping ``{c1: 20, c3: 10}`` (or
  ``{1: 20, 3: 10}``). Chambers not named keep their value.

Parsing is split in two: :func:`parse_pressure_map` checks syntax and values at load time
(no arm needed) and :func:`resolve_pressure_map` maps references to channel indices once the
arm's shape is known. Every error carries the location (field path) of the offending value.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Any

Loc = tuple[int | str, ...]

_NAME_RE = re.compile(r"^s(\d+)c(\d+)$")
_SEG_RE = re.compile(r"^s(\d+)$")
_CH_RE = re.compile(r"^c(\d+)$")


class SpecError(ValueError):
    """A malformed chamber reference or pressure map; ``loc`` is the offending value's path."""

    def __init__(self, message: str, loc: Loc) -> None:
        super().__init__(message)
        self.message = message
        self.loc = loc


@dataclass(frozen=True, slots=True)
class ChamberRef:
    """``kind`` is "index" (index), "name" (segment, chamber), "segment" (segment) or "all"."""

    kind: str
    index: int = 0
    segment: int = 0
    chamber: int = 0

    def text(self) -> str:
        if self.kind == "index":
            return str(self.index)
        if self.kind == "name":
            return f"s{self.segment}c{self.chamber}"
        if self.kind == "segment":
            return f"s{self.segment}"
        return "all"


@dataclass(frozen=True, slots=True)
class PressureEntry:
    ref: ChamberRef
    kpa: float
    loc: Loc  # path of the number in the YAML


@dataclass(frozen=True, slots=True)
class PressureMap:
    entries: tuple[PressureEntry, ...]
    list_len: int | None = None  # given as a list of this many values (one per chamber)
    segment_lists: tuple[tuple[int, int, Loc], ...] = ()  # (segment, values, loc) of s<i>: [...]


@dataclass(frozen=True, slots=True)
class ChamberShape:
    """How many segments and chambers per segment the arm has."""

    n_segments: int
    per_segment: int

    @property
    def n_chambers(self) -> int:
        return self.n_segments * self.per_segment

    def names(self) -> list[str]:
        return [
            f"s{s + 1}c{c + 1}" for s in range(self.n_segments) for c in range(self.per_segment)
        ]

    def name(self, channel: int) -> str:
        return f"s{channel // self.per_segment + 1}c{channel % self.per_segment + 1}"


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def check_kpa(v: Any, loc: Loc, what: str = "pressure") -> float:
    """A finite, non-negative number of kPa."""
    if not _is_number(v):
        raise SpecError(f"{what} must be a number of kPa, got {_show(v)}", loc)
    f = float(v)
    if not math.isfinite(f):
        raise SpecError(f"{what} must be finite, got {v}", loc)
    if f < 0:
        raise SpecError(f"{what} must not be negative (got {_fmt(f)} kPa; 0 kPa vents)", loc)
    return f


def _show(v: Any) -> str:
    if v is None:
        return "nothing (null)"
    if isinstance(v, str):
        return f"the text {v!r}"
    if isinstance(v, bool):
        return f"a boolean ({str(v).lower()})"
    if isinstance(v, dict):
        return "a mapping"
    if isinstance(v, list):
        return "a list"
    return repr(v)


def _fmt(x: float) -> str:
    return f"{x:g}"


def parse_ref(v: Any, loc: Loc) -> ChamberRef:
    """Parse one chamber reference: 1-based index, "s1c2", "s1" or "all"."""
    if isinstance(v, bool):
        raise SpecError(f"a chamber is an index (1, 2, ...) or a name like 's1c2', got {v}", loc)
    if isinstance(v, int):
        if v < 1:
            raise SpecError(f"chamber indices start at 1, got {v}", loc)
        return ChamberRef("index", index=v)
    if isinstance(v, str):
        t = v.strip().lower()
        if t == "all":
            return ChamberRef("all")
        m = _NAME_RE.match(t)
        if m:
            s, c = int(m.group(1)), int(m.group(2))
            if s < 1 or c < 1:
                raise SpecError(f"segments and chambers count from 1: {v!r}", loc)
            return ChamberRef("name", segment=s, chamber=c)
        m = _SEG_RE.match(t)
        if m:
            s = int(m.group(1))
            if s < 1:
                raise SpecError(f"segments count from 1: {v!r}", loc)
            return ChamberRef("segment", segment=s)
        if t.isdigit():
            return parse_ref(int(t), loc)
    raise SpecError(
        f"unknown chamber {_show(v) if not isinstance(v, str) else repr(v)}: use an index "
        "(1, 2, ...), a name like 's1c2', a segment like 's1', or 'all'",
        loc,
    )


def parse_pressure_map(v: Any, loc: Loc, what: str = "pressure") -> PressureMap:
    """Syntax and value check of a pressure map (see the module docstring)."""
    if _is_number(v):
        return PressureMap((PressureEntry(ChamberRef("all"), check_kpa(v, loc, what), loc),))
    if isinstance(v, list):
        if not v:
            raise SpecError("an empty list names no chamber", loc)
        entries = tuple(
            PressureEntry(
                ChamberRef("index", index=i + 1), check_kpa(x, (*loc, i), what), (*loc, i)
            )
            for i, x in enumerate(v)
        )
        return PressureMap(entries, list_len=len(v))
    if isinstance(v, dict):
        if not v:
            raise SpecError("an empty mapping names no chamber", loc)
        out: list[PressureEntry] = []
        seg_lists: list[tuple[int, int, Loc]] = []
        for key, val in v.items():
            kloc = (*loc, key)
            ref = parse_ref(key, kloc)
            if ref.kind == "segment" and isinstance(val, (list, dict)):
                out.extend(_segment_values(ref.segment, val, kloc, what))
                if isinstance(val, list):
                    seg_lists.append((ref.segment, len(val), kloc))
            else:
                out.append(PressureEntry(ref, check_kpa(val, kloc, what), kloc))
        return PressureMap(tuple(out), segment_lists=tuple(seg_lists))
    raise SpecError(
        f"expected a number, a list of numbers or a mapping of chambers to kPa, got {_show(v)}",
        loc,
    )


def _segment_values(seg: int, val: Any, loc: Loc, what: str) -> list[PressureEntry]:
    if isinstance(val, list):
        if not val:
            raise SpecError("an empty list names no chamber", loc)
        return [
            PressureEntry(
                ChamberRef("name", segment=seg, chamber=i + 1),
                check_kpa(x, (*loc, i), what),
                (*loc, i),
            )
            for i, x in enumerate(val)
        ]
    out = []
    if not val:
        raise SpecError("an empty mapping names no chamber", loc)
    for key, x in val.items():
        kloc = (*loc, key)
        if isinstance(key, int) and not isinstance(key, bool):
            c = key
        elif isinstance(key, str) and _CH_RE.match(key.strip().lower()):
            c = int(_CH_RE.match(key.strip().lower()).group(1))  # type: ignore[union-attr]
        else:
            raise SpecError(
                f"inside segment s{seg}, name chambers as c1, c2, ... or 1, 2, ...; got {key!r}",
                kloc,
            )
        if c < 1:
            raise SpecError(f"chambers count from 1, got {key!r}", kloc)
        out.append(
            PressureEntry(
                ChamberRef("name", segment=seg, chamber=c), check_kpa(x, kloc, what), kloc
            )
        )
    return out


def parse_chamber_list(v: Any, loc: Loc) -> list[tuple[ChamberRef, Loc]]:
    """A list of chamber references (a single reference is accepted too)."""
    if isinstance(v, list):
        if not v:
            raise SpecError("an empty list names no chamber", loc)
        return [(parse_ref(x, (*loc, i)), (*loc, i)) for i, x in enumerate(v)]
    return [(parse_ref(v, loc), loc)]


def parse_group_key(key: Any, loc: Loc) -> list[tuple[ChamberRef, Loc]]:
    """A key of a sweep's ``levels_kpa`` mapping: one chamber reference (``s1c1``, ``4``,
    ``s2``, ``all``) or several joined by ``+`` (``s1c1+s1c2``), pressurised together."""
    if isinstance(key, str) and "+" in key:
        parts = [x.strip() for x in key.split("+")]
        if any(not x for x in parts):
            raise SpecError(f"a group joins chambers with '+' (s1c1+s1c2), got {key!r}", loc)
        return [(parse_ref(x, loc), loc) for x in parts]
    return [(parse_ref(key, loc), loc)]


def resolve_ref(ref: ChamberRef, loc: Loc, shape: ChamberShape) -> list[int]:
    """Channel indices (0-based) a reference names on this arm."""
    n = shape.n_chambers
    if ref.kind == "all":
        return list(range(n))
    if ref.kind == "index":
        if ref.index > n:
            raise SpecError(
                f"chamber {ref.index} does not exist: the arm has {n} chambers (1..{n})", loc
            )
        return [ref.index - 1]
    if ref.segment > shape.n_segments:
        raise SpecError(
            f"unknown chamber {ref.text()!r}: the arm has {shape.n_segments} segments "
            f"(chambers {shape.names()[0]}..{shape.names()[-1]})",
            loc,
        )
    base = (ref.segment - 1) * shape.per_segment
    if ref.kind == "segment":
        return list(range(base, base + shape.per_segment))
    if ref.chamber > shape.per_segment:
        raise SpecError(
            f"unknown chamber {ref.text()!r}: segment {ref.segment} has chambers "
            f"c1..c{shape.per_segment}",
            loc,
        )
    return [base + ref.chamber - 1]


def resolve_pressure_map(
    pmap: PressureMap, shape: ChamberShape, loc: Loc
) -> dict[int, tuple[float, Loc]]:
    """Map parsed entries to {channel: (kPa, loc of the value)}.

    The most specific entry wins: a chamber (``s1c1`` or ``1``) over its segment (``s1``)
    over ``all``, in any order (``{all: 0, s1: 20, s1c1: 40}``). A chamber named twice at
    the same level is an error.
    """
    if pmap.list_len is not None and pmap.list_len != shape.n_chambers:
        raise SpecError(
            f"a list of pressures gives one value per chamber: expected "
            f"{shape.n_chambers} ({', '.join(shape.names())}), got {pmap.list_len}",
            loc,
        )
    for seg, k, sloc in pmap.segment_lists:
        if seg <= shape.n_segments and k != shape.per_segment:
            raise SpecError(
                f"a list for segment s{seg} gives one value per chamber: expected "
                f"{shape.per_segment}, got {k}",
                sloc,
            )
    rank = {"all": 0, "segment": 1, "name": 2, "index": 2}
    out: dict[int, tuple[float, Loc]] = {}
    level: dict[int, int] = {}
    for e in pmap.entries:
        chans = resolve_ref(e.ref, e.loc if e.ref.kind != "all" else loc, shape)
        r = rank[e.ref.kind]
        for c in chans:
            if c in out and level[c] == r:
                raise SpecError(f"chamber {shape.name(c)} is given twice", e.loc)
            if c not in out or r > level[c]:
                out[c] = (e.kpa, e.loc)
                level[c] = r
    return out


def resolve_chamber_list(items: list[tuple[ChamberRef, Loc]], shape: ChamberShape) -> list[int]:
    out: list[int] = []
    for ref, loc in items:
        for ch in resolve_ref(ref, loc, shape):
            if ch in out:
                raise SpecError(f"chamber {shape.name(ch)} is listed twice", loc)
            out.append(ch)
    return out
