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

import json
import re
import struct
from dataclasses import dataclass
from functools import cached_property
from typing import Any, NamedTuple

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
    """One field: a ros2msg primitive (``count`` elements when it is a fixed array), a
    ``string`` whose ``value`` is the same in every message of the topic (so that the message
    keeps one length), or a nested message type (a :class:`Layout`)."""

    name: str
    type: str | Layout
    count: int | None = None
    doc: str = ""  # a comment in the schema text (units, meaning)
    value: str | None = None  # a string field's constant value

    def __post_init__(self) -> None:
        if isinstance(self.type, Layout) or self.type == "string":
            if self.count is not None:
                raise ValueError(f"{self.name}: arrays of strings or messages are not fixed-size")
            if self.type == "string" and (self.value is None or "\0" in self.value):
                raise ValueError(f"{self.name}: a string field needs its constant value")
            return
        if self.type not in PRIMITIVES:
            raise ValueError(f"{self.name}: {self.type!r} is not a fixed-size ros2msg primitive")
        if self.count is not None and self.count < 1:
            raise ValueError(f"{self.name}: a fixed array needs at least one element")

    @property
    def size(self) -> int:
        """Bytes of one element (of a primitive; a string's bytes: length, text, NUL)."""
        if self.type == "string":
            return 4  # what it aligns to: its uint32 length
        return np.dtype(PRIMITIVES[str(self.type)]).itemsize

    @property
    def nbytes(self) -> int:
        """Bytes the field takes in a message (a primitive or string)."""
        if self.type == "string":
            return len(self.encoded_value)
        return self.size * (self.count or 1)

    @property
    def encoded_value(self) -> bytes:
        """A string field's CDR bytes: uint32 length (NUL included), the text, NUL."""
        raw = (self.value or "").encode("utf-8") + b"\0"
        return struct.pack("<I", len(raw)) + raw

    def msg_line(self) -> str:
        if isinstance(self.type, Layout):
            t = _short(self.type.name)
        else:
            t = self.type if self.count is None else f"{self.type}[{self.count}]"
        doc = self.doc
        if self.type == "string":  # the value each message holds, for a reader of the text
            doc = (doc + "; " if doc else "") + f"{FIXED}{json.dumps(self.value)}"
        return f"{t} {self.name}" + (f"  # {doc}" if doc else "")


FIXED = "fixed: "  # a string field's comment ends with its value: ``# frame; fixed: "base"``
SEPARATOR = "=" * 80


def _short(name: str) -> str:
    """``pkg/msg/Name`` -> ``pkg/Name`` (how ros2msg texts name a nested type)."""
    parts = name.split("/")
    return f"{parts[0]}/{parts[-1]}" if len(parts) > 1 else name


def _align(offset: int, size: int) -> int:
    return (offset + size - 1) // size * size


class _Leaf(NamedTuple):
    """A primitive or string of a (possibly nested) message: its dotted path and offset."""

    name: str
    field: Field
    offset: int  # in the message, header included


@dataclass(frozen=True)
class Layout:
    """A fixed-size message type (see the module docstring). ``members`` are the declared
    fields, nested types included; :attr:`fields` are the numeric leaves with dotted names
    (``pose.position.x``), what the dtype and the table hold."""

    name: str  # the schema name, e.g. "armctl/msg/PressureCommand"
    members: tuple[Field, ...]
    doc: str = ""

    def __post_init__(self) -> None:
        names = [f.name for f in self.members]
        if len(set(names)) != len(names):
            raise ValueError(f"{self.name}: duplicate field names")
        if not self.members:
            raise ValueError(f"{self.name}: no fields")

    # -- the leaves ----------------------------------------------------------------
    @cached_property
    def leaves(self) -> tuple[_Leaf, ...]:
        """Every primitive and string in message order, with its offset (CDR alignment
        counted from the end of the encapsulation header, nested types included)."""
        out: list[_Leaf] = []

        def walk(lay: Layout, prefix: str, pos: int) -> int:
            for f in lay.members:
                if isinstance(f.type, Layout):
                    pos = walk(f.type, f"{prefix}{f.name}.", pos)
                    continue
                pos = _align(pos, 4 if f.type == "string" else f.size)
                out.append(_Leaf(prefix + f.name, f, HEADER_LEN + pos))
                pos += f.nbytes
            return pos

        walk(self, "", 0)
        return tuple(out)

    @cached_property
    def fields(self) -> tuple[Field, ...]:
        """The numeric leaves as fields named by their dotted paths (strings left out: a
        string is the same in every message)."""
        return tuple(
            Field(lf.name, lf.field.type, lf.field.count, lf.field.doc)
            for lf in self.leaves
            if lf.field.type != "string"
        )

    @property
    def strings(self) -> dict[str, str]:
        """Each string leaf's constant value."""
        return {lf.name: lf.field.value or "" for lf in self.leaves if lf.field.type == "string"}

    def _types(self) -> list[Layout]:
        """The nested types, each once, in the order a ros2msg text lists them."""
        seen: dict[str, Layout] = {}

        def walk(lay: Layout) -> None:
            for f in lay.members:
                if isinstance(f.type, Layout) and f.type.name not in seen:
                    seen[f.type.name] = f.type
                    walk(f.type)

        walk(self)
        return list(seen.values())

    @property
    def msg_text(self) -> str:
        """The ros2msg schema text (MCAP schema encoding ``ros2msg``): the message, then each
        nested type after a separator line and ``MSG: pkg/Name``."""
        text = self._own_text()
        for t in self._types():
            text += f"{SEPARATOR}\nMSG: {_short(t.name)}\n" + t._own_text()
        return text

    def _own_text(self) -> str:
        head = "".join(f"# {line}\n" for line in self.doc.splitlines()) if self.doc else ""
        return head + "".join(f.msg_line() + "\n" for f in self.members)

    @property
    def offsets(self) -> dict[str, int]:
        """Each leaf's byte offset in the message (the 4-byte header included)."""
        return {lf.name: lf.offset for lf in self.leaves}

    @property
    def length(self) -> int:
        """Bytes per message, header included."""
        last = self.leaves[-1]
        return last.offset + last.field.nbytes

    def dtype(self, prefix: int = 0, stride: int | None = None) -> np.dtype:
        """The message as a structured dtype: field ``_cdr`` is the header, a string leaf is
        a void field ``_str:<path>`` (its bytes). ``prefix`` bytes come before the message
        (an MCAP record header) and ``stride`` is the item size (default: prefix + length).
        Built once per (prefix, stride)."""
        key = (prefix, stride)
        got = self._dtypes.get(key)
        if got is None:
            got = self._dtypes[key] = self._make_dtype(prefix, stride)
        return got

    @cached_property
    def _dtypes(self) -> dict[tuple[int, int | None], np.dtype]:
        return {}

    def _make_dtype(self, prefix: int, stride: int | None) -> np.dtype:
        names = ["_cdr"]
        formats: list[Any] = ["V4"]
        offsets = [prefix]
        for lf in self.leaves:
            f = lf.field
            if f.type == "string":
                names.append(f"_str:{lf.name}")
                formats.append(f"V{len(f.encoded_value)}")
            else:
                names.append(lf.name)
                code = PRIMITIVES[str(f.type)]
                formats.append(code if f.count is None else (code, (f.count,)))
            offsets.append(prefix + lf.offset)
        return np.dtype(
            {
                "names": names,
                "formats": formats,
                "offsets": offsets,
                "itemsize": prefix + self.length if stride is None else stride,
            }
        )

    @cached_property
    def packer(self) -> struct.Struct:
        """A ``struct`` that packs one message from its values in field order, fixed arrays
        flattened: ``layout.packer.pack(cdr.HEADER, sample, t, *kpa)`` (the fast way for one
        message at a time, e.g. the run loop's log thread). A string is packed as its
        :attr:`Field.encoded_value` bytes."""
        fmt = ["<4s"]
        pos = HEADER_LEN
        for lf in self.leaves:
            f = lf.field
            if lf.offset > pos:
                fmt.append(f"{lf.offset - pos}x")
            if f.type == "string":
                n = len(f.encoded_value)
                fmt.append(f"{n}s")
                pos = lf.offset + n
                continue
            fmt.append(f"{f.count or 1}{_STRUCT[str(f.type)]}")
            pos = lf.offset + f.size * (f.count or 1)
        return struct.Struct("".join(fmt))

    def empty(self, n: int) -> np.ndarray:
        """``n`` zeroed messages with their header and strings set, to fill field by field."""
        a = np.zeros(n, dtype=self.dtype())
        a["_cdr"] = np.void(HEADER)
        for lf in self.leaves:
            if lf.field.type == "string":
                a[f"_str:{lf.name}"] = np.void(lf.field.encoded_value)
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
        """Boolean mask: messages whose encapsulation header is plain little-endian CDR and
        whose strings hold the layout's values."""
        ok = arr["_cdr"] == np.void(HEADER)
        for lf in self.leaves:
            if lf.field.type == "string":
                ok &= arr[f"_str:{lf.name}"] == np.void(lf.field.encoded_value)
        return ok


class SchemaError(ValueError):
    """A ros2msg text outside the fixed-size subset :class:`Layout` reads."""


def parse_msg(name: str, text: str) -> Layout:
    """The :class:`Layout` of a ros2msg schema text of fixed-size fields: primitives, fixed
    arrays, nested types defined in the text (``MSG: pkg/Name`` sections) and strings whose
    comment gives their constant value (``# fixed: "base"``, as :class:`Layout` writes them).
    A primitive field's comment is its ``doc`` (what :class:`Field` writes there: units,
    meaning, what its elements are); other comments, blank lines and default values are
    ignored. SchemaError for anything else
    (other strings, sequences, constants, undefined types): such a topic is not read as
    columns."""
    sections: dict[str, str] = {}
    main = ""
    for i, part in enumerate(re.split(r"^={3,}\s*$", text, flags=re.MULTILINE)):
        m = re.search(r"^MSG:\s+(\S+)\s*$", part, flags=re.MULTILINE)
        if i == 0 and m is None:
            main = part
        elif m is not None:
            sections[_short(m.group(1))] = part[: m.start()] + part[m.end() :]
        else:
            raise SchemaError(f"{name}: a schema section without its MSG: line")

    def build(type_name: str, body: str, depth: int) -> Layout:
        if depth > 16:
            raise SchemaError(f"{name}: types nested too deep")
        package = type_name.split("/")[0]
        fields: list[Field] = []
        for raw in body.splitlines():
            line, _, comment = raw.partition("#")
            line = line.strip()
            if not line:
                continue
            parts = line.split()
            if len(parts) not in (2, 3) or "=" in line:
                raise SchemaError(f"{name}: unsupported schema line {raw.strip()!r}")
            typ, field_name = parts[:2]
            try:
                fields.append(_field(typ, field_name, comment, package, depth))
            except ValueError as e:
                raise SchemaError(f"{name}: {e}") from None
        try:
            return Layout(type_name, tuple(fields))
        except ValueError as e:
            raise SchemaError(str(e)) from None

    def _field(typ: str, field_name: str, comment: str, package: str, depth: int) -> Field:
        if typ == "string":
            at = comment.rfind(FIXED)
            if at < 0:
                raise SchemaError(f"{name}: {field_name} is a string of no fixed value")
            try:
                value = json.loads(comment[at + len(FIXED) :].strip())
            except ValueError:
                raise SchemaError(f"{name}: {field_name}: unreadable fixed value") from None
            if not isinstance(value, str):
                raise SchemaError(f"{name}: {field_name}: the fixed value is not a string")
            return Field(field_name, "string", value=value)
        count: int | None = None
        if typ.endswith("]"):
            typ, _, n = typ[:-1].partition("[")
            if not n.isdigit():
                raise SchemaError(f"{name}: {field_name} is not a fixed-size array")
            count = int(n)
        if typ in PRIMITIVES:  # the comment is the field's doc, as msg_line wrote it
            return Field(field_name, typ, count, comment.strip())
        ref = typ if "/" in typ else f"{package}/{typ}"
        ref = _short(ref)
        if ref not in sections:
            raise SchemaError(f"{name}: {field_name} has type {typ!r}, not a fixed-size type")
        if count is not None:
            raise SchemaError(f"{name}: {field_name}: arrays of messages are not read as columns")
        return Field(field_name, build(ref, sections[ref], depth + 1))

    return build(name, main, 0)


def as_dicts(layout: Layout, arr: np.ndarray) -> list[dict[str, Any]]:
    """Decoded messages as plain dicts (fixed arrays as lists, nested types as nested dicts,
    strings as their values), for message-by-message use."""
    cols: dict[str, list[Any]] = {}
    n = len(arr)
    for lf in layout.leaves:
        f = lf.field
        if f.type == "string":
            cols[lf.name] = [f.value] * n
            continue
        v = arr[lf.name].tolist()
        if f.type == "bool":
            v = [bool(x) for x in v] if f.count is None else [[bool(x) for x in r] for r in v]
        cols[lf.name] = v
    names = list(cols)
    if all("." not in k for k in names):
        return [dict(zip(names, row, strict=True)) for row in zip(*cols.values(), strict=True)]
    paths = [k.split(".") for k in names]
    out = []
    for row in zip(*cols.values(), strict=True):
        d: dict[str, Any] = {}
        for path, v in zip(paths, row, strict=True):
            node = d
            for key in path[:-1]:
                node = node.setdefault(key, {})
            node[path[-1]] = v
        out.append(d)
    return out
