"""Fixed-size ROS 2 CDR messages described once, packed and read as numpy structured arrays.

A :class:`Layout` is one message type: its ``ros2msg`` schema text, its numpy dtype and its
byte length all come from the same list of fields, so the shape of a message is spelled out
in exactly one place. Only fixed-size fields are allowed (scalars and fixed arrays, no
strings, no sequences), so every message of a topic has the same length and a run of them is
a strided array that numpy reads without a parser.

The encoding is plain little-endian CDR (XCDR1), MCAP's well-known ``cdr`` message encoding:

* a 4-byte encapsulation header ``00 01 00 00``;
* each field aligned to its own size (8 for int64/float64, 4 for int32/uint32/float32, ...),
  the alignment counted from the end of that header;
* a fixed array ``float64[6]`` is its elements back to back, without a length prefix;
* no padding after the last field.

Decoders that know nothing of armctl read these messages from the schema text alone (the
``mcap-ros2-support`` package in Python, Foxglove's ``@foxglove/rosmsg2-serialization``).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np

HEADER = b"\x00\x01\x00\x00"  # CDR_LE, no options
HEADER_LEN = len(HEADER)

#: ros2msg primitive -> numpy type (little-endian)
PRIMITIVES: dict[str, str] = {
    "bool": "?",
    "byte": "u1",
    "uint8": "u1",
    "int8": "i1",
    "uint16": "<u2",
    "int16": "<i2",
    "uint32": "<u4",
    "int32": "<i4",
    "uint64": "<u8",
    "int64": "<i8",
    "float32": "<f4",
    "float64": "<f8",
}


#: ros2msg primitive -> struct code (standard sizes under "<")
_STRUCT = {
    "bool": "?",
    "byte": "B",
    "uint8": "B",
    "int8": "b",
    "uint16": "H",
    "int16": "h",
    "uint32": "I",
    "int32": "i",
    "uint64": "Q",
    "int64": "q",
    "float32": "f",
    "float64": "d",
}


@dataclass(frozen=True)
class Field:
    """One field: a ros2msg primitive, ``count`` elements when it is a fixed array."""

    name: str
    type: str
    count: int | None = None
    doc: str = ""  # a comment in the schema text (units, meaning)

    def __post_init__(self) -> None:
        if self.type not in PRIMITIVES:
            raise ValueError(f"{self.name}: {self.type!r} is not a fixed-size ros2msg primitive")
        if self.count is not None and self.count < 1:
            raise ValueError(f"{self.name}: a fixed array needs at least one element")

    @property
    def size(self) -> int:
        return np.dtype(PRIMITIVES[self.type]).itemsize

    def msg_line(self) -> str:
        t = self.type if self.count is None else f"{self.type}[{self.count}]"
        return f"{t} {self.name}" + (f"  # {self.doc}" if self.doc else "")


def _align(offset: int, size: int) -> int:
    return (offset + size - 1) // size * size


@dataclass(frozen=True)
class Layout:
    """A fixed-size message type (see the module docstring)."""

    name: str  # the schema name, e.g. "armctl/msg/PressureCommand"
    fields: tuple[Field, ...]
    doc: str = ""

    def __post_init__(self) -> None:
        names = [f.name for f in self.fields]
        if len(set(names)) != len(names):
            raise ValueError(f"{self.name}: duplicate field names")
        if not self.fields:
            raise ValueError(f"{self.name}: no fields")

    @property
    def msg_text(self) -> str:
        """The ros2msg schema text (MCAP schema encoding ``ros2msg``)."""
        head = "".join(f"# {line}\n" for line in self.doc.splitlines()) if self.doc else ""
        return head + "".join(f.msg_line() + "\n" for f in self.fields)

    @property
    def offsets(self) -> dict[str, int]:
        """Each field's byte offset in the message (the 4-byte header included)."""
        out: dict[str, int] = {}
        pos = 0
        for f in self.fields:
            pos = _align(pos, f.size)
            out[f.name] = HEADER_LEN + pos
            pos += f.size * (f.count or 1)
        return out

    @property
    def length(self) -> int:
        """Bytes per message, header included."""
        last = self.fields[-1]
        return self.offsets[last.name] + last.size * (last.count or 1)

    def dtype(self, prefix: int = 0, stride: int | None = None) -> np.dtype:
        """The message as a structured dtype: field ``_cdr`` is the header. ``prefix`` bytes
        come before the message (an MCAP record header) and ``stride`` is the item size
        (default: prefix + length)."""
        offs = self.offsets
        names = ["_cdr"] + [f.name for f in self.fields]
        formats: list[Any] = ["V4"] + [
            PRIMITIVES[f.type] if f.count is None else (PRIMITIVES[f.type], (f.count,))
            for f in self.fields
        ]
        return np.dtype(
            {
                "names": names,
                "formats": formats,
                "offsets": [prefix] + [prefix + offs[f.name] for f in self.fields],
                "itemsize": prefix + self.length if stride is None else stride,
            }
        )

    @cached_property
    def packer(self) -> struct.Struct:
        """A ``struct`` that packs one message from its values in field order, fixed arrays
        flattened: ``layout.packer.pack(cdr.HEADER, sample, t, *kpa)`` (the fast way for one
        message at a time, e.g. the run loop's log thread)."""
        fmt = ["<4s"]
        pos = HEADER_LEN
        for f in self.fields:
            at = self.offsets[f.name]
            if at > pos:
                fmt.append(f"{at - pos}x")
            code = _STRUCT[f.type]
            fmt.append(f"{f.count or 1}{code}")
            pos = at + f.size * (f.count or 1)
        return struct.Struct("".join(fmt))

    def empty(self, n: int) -> np.ndarray:
        """``n`` zeroed messages with their header set, to fill field by field."""
        a = np.zeros(n, dtype=self.dtype())
        a["_cdr"] = np.void(HEADER)
        return a

    def pack(self, **values: Any) -> bytes:
        """One message's bytes (fields not given are 0)."""
        a = self.empty(1)
        for k, v in values.items():
            a[k] = v
        return a.tobytes()

    def unpack(self, data: bytes | memoryview | np.ndarray) -> np.ndarray:
        """Messages laid end to end (``n * length`` bytes) as a structured array (a view)."""
        buf = np.frombuffer(data, dtype=np.uint8) if not isinstance(data, np.ndarray) else data
        if buf.size % self.length:
            raise ValueError(
                f"{self.name}: {buf.size} bytes is not a whole number of {self.length}-byte "
                "messages"
            )
        return buf.view(self.dtype())

    def valid_header(self, arr: np.ndarray) -> np.ndarray:
        """Boolean mask: messages whose encapsulation header is plain little-endian CDR."""
        return arr["_cdr"] == np.void(HEADER)


class SchemaError(ValueError):
    """A ros2msg text outside the fixed-size subset :class:`Layout` reads."""


def parse_msg(name: str, text: str) -> Layout:
    """The :class:`Layout` of a ros2msg schema text of fixed-size fields (comments and blank
    lines ignored). SchemaError for anything else (strings, sequences, nested types,
    constants): such a topic is not read as columns."""
    fields: list[Field] = []
    for raw in text.splitlines():
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.split()
        if len(parts) != 2 or "=" in line:
            raise SchemaError(f"{name}: unsupported schema line {raw.strip()!r}")
        typ, field_name = parts
        count: int | None = None
        if typ.endswith("]"):
            typ, _, n = typ[:-1].partition("[")
            if not n.isdigit():
                raise SchemaError(f"{name}: {field_name} is not a fixed-size array")
            count = int(n)
        if typ not in PRIMITIVES:
            raise SchemaError(f"{name}: {field_name} has type {typ!r}, not a fixed-size primitive")
        try:
            fields.append(Field(field_name, typ, count))
        except ValueError as e:
            raise SchemaError(str(e)) from None
    try:
        return Layout(name, tuple(fields))
    except ValueError as e:
        raise SchemaError(str(e)) from None


def as_dicts(layout: Layout, arr: np.ndarray) -> list[dict[str, Any]]:
    """Decoded messages as plain dicts (fixed arrays as lists), for message-by-message use."""
    cols = {f.name: arr[f.name].tolist() for f in layout.fields}
    for f in layout.fields:
        if f.type == "bool":
            v = cols[f.name]
            cols[f.name] = (
                [bool(x) for x in v] if f.count is None else [[bool(x) for x in r] for r in v]
            )
    names = list(cols)
    return [dict(zip(names, row, strict=True)) for row in zip(*cols.values(), strict=True)]
