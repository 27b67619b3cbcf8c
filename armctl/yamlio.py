"""YAML loading with source positions, so validation errors name file, line, column and field.

``load_model(path, Model)`` parses YAML, validates it with a pydantic model, and turns the
first validation error into an :class:`InputError` pointing at the offending YAML node.

Every YAML file armctl reads (protocol, arm, rig, camera config, true arm, log attachments)
goes through here, and hostile input is refused with one InputError (exit 2) before anything
is built from it (limits documented in docs/protocols.md, "Limits of the YAML loader"):

- files: regular files only (a directory, device or FIFO is refused before reading; reads are
  bounded, so ``/dev/zero`` cannot hang), at most :data:`MAX_BYTES`; UTF-8, or UTF-16/32 with a
  byte-order mark; no NUL or other control characters (tab, CR, LF excepted);
- structure: at most :data:`MAX_DEPTH` levels of nesting (flow or block style) and at most
  :data:`MAX_NODES` nodes once aliases and merge keys (``<<``) are expanded (a "billion
  laughs" bomb is counted, never built); recursive aliases are refused;
- scalars: integers above :data:`MAX_INT` in size, numbers longer than :data:`MAX_NUMBER_CHARS`
  characters and float literals that overflow to infinity (write ``.inf``) are refused, as is
  any scalar its constructor rejects (a bad date, bad base64).
"""

from __future__ import annotations

import codecs
import os
import re
import stat
from pathlib import Path
from typing import Any, TypeVar

import yaml
from pydantic import BaseModel, ValidationError

from armctl.errors import InputError

M = TypeVar("M", bound=BaseModel)

Loc = tuple[int | str, ...]

MAX_BYTES = 1024 * 1024  # 1 MiB: a protocol of tens of thousands of steps
MAX_DEPTH = 64  # nesting levels of mappings and lists
MAX_NODES = 200_000  # nodes after alias and merge expansion
MAX_NUMBER_CHARS = 64  # characters in a number literal
MAX_INT = 2**63  # |integer| limit

_BAD_CHARS = re.compile(
    "[\\x00-\\x08\\x0b\\x0c\\x0e-\\x1f\\x7f-\\x84\\x86-\\x9f\\ufffe\\uffff\\ud800-\\udfff]"
)
_CHAR_NAMES = {0: "NUL", 0x1B: "ESC", 0x7F: "DEL"}


def _line_col(text: str, pos: int) -> tuple[int, int]:
    line = text.count("\n", 0, pos) + 1
    return line, pos - (text.rfind("\n", 0, pos) + 1) + 1


def read_yaml_file(path: str | Path, what: str = "file") -> str:
    """The text of a YAML file, read safely (see the module doc). InputError otherwise."""
    return read_text_file(path, MAX_BYTES, what)


def read_text_file(path: str | Path, max_bytes: int, what: str = "file") -> str:
    """A regular text file of at most ``max_bytes``, decoded (UTF-8, or UTF-16/32 with a
    BOM; a UTF-8 BOM is dropped). A directory, device or FIFO is refused without blocking."""
    file = str(path)
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError:
        raise InputError(f"{what} not found", file=file) from None
    except IsADirectoryError:
        raise InputError(f"is a directory, not a {what}", file=file) from None
    except OSError as e:
        raise InputError(f"cannot read: {e.strerror or e}", file=file) from None
    try:
        st = os.fstat(fd)
        if stat.S_ISDIR(st.st_mode):
            raise InputError(f"is a directory, not a {what}", file=file)
        if not stat.S_ISREG(st.st_mode):
            raise InputError(f"is a device or pipe, not a {what}", file=file)
        if st.st_size > max_bytes:
            raise InputError(f"too large: {st.st_size} bytes (the limit is {max_bytes})", file=file)
        chunks, total = [], 0
        while total <= max_bytes:  # bounded even if the file grows while we read
            b = os.read(fd, min(1 << 20, max_bytes + 1 - total))
            if not b:
                break
            chunks.append(b)
            total += len(b)
        if total > max_bytes:
            raise InputError(f"too large: more than {max_bytes} bytes", file=file)
    except OSError as e:
        raise InputError(f"cannot read: {e.strerror or e}", file=file) from None
    finally:
        os.close(fd)
    return decode_text(b"".join(chunks), file)


_BOMS = (
    (codecs.BOM_UTF32_LE, "utf-32-le"),
    (codecs.BOM_UTF32_BE, "utf-32-be"),
    (codecs.BOM_UTF8, "utf-8"),
    (codecs.BOM_UTF16_LE, "utf-16-le"),
    (codecs.BOM_UTF16_BE, "utf-16-be"),
)


def decode_text(data: bytes, file: str | None = None) -> str:
    """Bytes to text: UTF-8 unless a BOM says UTF-16/32. InputError at the first bad byte."""
    enc, skip = "utf-8", 0
    for bom, name in _BOMS:
        if data.startswith(bom):
            enc, skip = name, len(bom)
            break
    try:
        return data[skip:].decode(enc)
    except UnicodeDecodeError as e:
        pos = skip + e.start
        line = col = None
        if enc == "utf-8":  # the line and (byte) column of the bad byte
            line = data.count(b"\n", 0, pos) + 1
            col = pos - (data.rfind(b"\n", 0, pos) + 1) + 1
        label = enc.upper().removesuffix("-LE").removesuffix("-BE")
        raise InputError(
            f"not valid {label} text (byte 0x{data[pos]:02x} at offset {pos})",
            file=file,
            line=line,
            column=col,
        ) from None


def check_text(text: str, file: str | None = None) -> None:
    """Size and characters: InputError naming line:col of a NUL or other control character."""
    if len(text) > MAX_BYTES:
        raise InputError(f"too large: more than {MAX_BYTES} characters", file=file)
    m = _BAD_CHARS.search(text)
    if m is not None:
        code = ord(m.group())
        name = _CHAR_NAMES.get(code, "control character")
        line, col = _line_col(text, m.start())
        raise InputError(
            f"{name} (U+{code:04X}) is not allowed in YAML", file=file, line=line, column=col
        )


def _at(node: yaml.Node, msg: str) -> InputError:
    return InputError(msg, line=node.start_mark.line + 1, column=node.start_mark.column + 1)


def _number_text(node: yaml.Node) -> str:
    text = str(node.value)
    if len(text) > MAX_NUMBER_CHARS:
        raise _at(node, f"number literal of {len(text)} characters (at most {MAX_NUMBER_CHARS})")
    return text


class _PosLoader(yaml.SafeLoader):
    """The safe loader with a nesting bound while composing (flow and block style alike)."""

    _depth = 0

    def compose_node(self, parent, index):  # noqa: ANN001, ANN201 - PyYAML's signature
        self._depth += 1
        try:
            if self._depth > MAX_DEPTH:
                mark = self.peek_event().start_mark
                raise InputError(
                    f"nested more than {MAX_DEPTH} levels deep",
                    line=mark.line + 1,
                    column=mark.column + 1,
                )
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def construct_yaml_int(self, node):  # noqa: ANN001, ANN201
        text = _number_text(node)
        try:
            v = super().construct_yaml_int(node)
        except (ValueError, IndexError) as e:
            raise _at(node, f"invalid integer {text!r}: {e or 'empty'}") from None
        if abs(v) > MAX_INT:
            raise _at(node, f"integer {text} is too large (|value| at most 2**63)")
        return v

    def construct_yaml_float(self, node):  # noqa: ANN001, ANN201
        text = _number_text(node)
        try:
            v = super().construct_yaml_float(node)
        except (ValueError, IndexError, OverflowError) as e:
            raise _at(node, f"invalid number {text!r}: {e or 'empty'}") from None
        if v in (float("inf"), float("-inf")) and "inf" not in text.lower():
            raise _at(node, f"number {text} overflows (write .inf for infinity)")
        return v


_PosLoader.add_constructor("tag:yaml.org,2002:int", _PosLoader.construct_yaml_int)
_PosLoader.add_constructor("tag:yaml.org,2002:float", _PosLoader.construct_yaml_float)

_MERGE = "tag:yaml.org,2002:merge"
_PLAIN_TAGS = ("tag:yaml.org,2002:map", "tag:yaml.org,2002:seq")


def _expanded_size(root: yaml.Node) -> int:
    """Nodes in the tree once aliases and merge keys are expanded, computed per distinct node
    (linear time); InputError as soon as it passes MAX_NODES or a node contains itself."""
    sizes: dict[int, int] = {}
    active: set[int] = set()

    def size(node: yaml.Node) -> int:
        key = id(node)
        if key in sizes:
            return sizes[key]
        if key in active:
            raise _at(node, "recursive alias (a node that contains itself)")
        active.add(key)
        n = 1
        if isinstance(node, yaml.MappingNode):
            for k, v in node.value:
                if k.tag == _MERGE:  # merged pairs count as this mapping's own
                    subs = v.value if isinstance(v, yaml.SequenceNode) else [v]
                    for sub in subs:
                        n += size(sub) - 1
                else:
                    n += size(k) + size(v)
                if n > MAX_NODES:
                    break
        elif isinstance(node, yaml.SequenceNode):
            for v in node.value:
                n += size(v)
                if n > MAX_NODES:
                    break
        active.discard(key)
        if n > MAX_NODES:
            raise _at(
                node,
                f"more than {MAX_NODES} nodes once aliases and merge keys are expanded "
                "(an alias expansion bomb?)",
            )
        sizes[key] = n
        return n

    return size(root)


def _construct(node: yaml.Node, path: Loc, marks: dict[Loc, tuple[int, int]], loader) -> Any:
    marks[path] = (node.start_mark.line + 1, node.start_mark.column + 1)
    if isinstance(node, yaml.CollectionNode) and node.tag not in _PLAIN_TAGS:
        raise _at(node, f"tag {node.tag!r} is not allowed here (plain mappings and lists only)")
    if isinstance(node, yaml.MappingNode):
        out: dict[Any, Any] = {}
        loader.flatten_mapping(node)
        for knode, vnode in node.value:
            key = _construct_scalar(knode, loader)
            if not isinstance(key, (str, int, float, bool)) and key is not None:
                raise InputError(
                    "mapping keys must be plain values",
                    line=knode.start_mark.line + 1,
                    column=knode.start_mark.column + 1,
                )
            if key in out:
                raise InputError(
                    f"duplicate key {key!r}",
                    line=knode.start_mark.line + 1,
                    column=knode.start_mark.column + 1,
                    field=_fmt_loc((*path, key)),
                )
            # the key's own position, used when the key itself is the problem (unknown key)
            kmark = knode.start_mark
            marks[(*path, key, "__key__")] = (kmark.line + 1, kmark.column + 1)
            out[key] = _construct(vnode, (*path, key), marks, loader)
        return out
    if isinstance(node, yaml.SequenceNode):
        return [_construct(v, (*path, i), marks, loader) for i, v in enumerate(node.value)]
    return _construct_scalar(node, loader)


def _construct_scalar(node: yaml.Node, loader) -> Any:
    try:
        return loader.construct_object(node, deep=True)
    except (yaml.YAMLError, InputError):
        raise
    except Exception as e:  # noqa: BLE001 - any constructor failure is a bad value
        raise _at(node, f"invalid value: {e or type(e).__name__}") from None


def parse_yaml(text: str, file: str | None = None) -> tuple[Any, dict[Loc, tuple[int, int]]]:
    """Parse YAML text; return (data, marks) where marks maps a key path to (line, column).
    Hostile text (see the module doc) is an InputError naming file, line and column."""
    check_text(text, file)
    loader = None
    try:
        loader = _PosLoader(text)
        node = loader.get_single_node()
        marks: dict[Loc, tuple[int, int]] = {}
        if node is None:
            return None, marks
        _expanded_size(node)
        return _construct(node, (), marks, loader), marks
    except yaml.MarkedYAMLError as e:
        mark = e.problem_mark or e.context_mark
        msg = (e.problem or e.context or "invalid YAML").strip()
        raise InputError(
            f"YAML syntax error: {msg}",
            file=file,
            line=mark.line + 1 if mark else None,
            column=mark.column + 1 if mark else None,
        ) from None
    except yaml.YAMLError as e:
        raise InputError(f"YAML error: {' '.join(str(e).split())}", file=file) from None
    except InputError as e:
        e.file = file
        raise
    except RecursionError:
        raise InputError(f"nested too deeply (limit {MAX_DEPTH} levels)", file=file) from None
    finally:
        if loader is not None:
            loader.dispose()


def _fmt_loc(loc: Loc) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out


def locate(loc: Loc, marks: dict[Loc, tuple[int, int]], unknown_key: bool = False):
    """Best (line, column) for a pydantic error location: the deepest known prefix."""
    loc = tuple(loc)
    if unknown_key and (*loc, "__key__") in marks:
        return marks[(*loc, "__key__")]
    for n in range(len(loc), -1, -1):
        if loc[:n] in marks:
            return marks[loc[:n]]
    return (None, None)


def _clean_loc(loc: Loc, data: Any) -> Loc:
    """Drop pydantic's union/tag members from a location, keeping only real data keys."""
    out: list[int | str] = []
    cur = data
    for part in loc:
        if (isinstance(cur, dict) and part in cur) or (
            isinstance(cur, list) and isinstance(part, int) and 0 <= part < len(cur)
        ):
            out.append(part)
            cur = cur[part]
        elif isinstance(cur, (dict, list)):
            # a tag or union branch name; skip it but keep walking if the next part is data
            continue
        else:
            out.append(part)
    return tuple(out)


def validation_error(e: ValidationError, marks, data, file: str | None) -> InputError:
    """Turn the first pydantic error into an InputError naming file:line:col and the field."""
    err = e.errors(include_url=False)[0]
    loc = _clean_loc(tuple(err["loc"]), data)
    unknown = err["type"] == "extra_forbidden"
    line, col = locate(loc, marks, unknown_key=unknown)
    msg = err["msg"]
    if unknown:
        msg = f"unknown key {loc[-1]!r}" if loc else "unknown key"
    elif err["type"] == "missing":
        msg = f"missing required field {err['loc'][-1]!r}"
    more = len(e.errors()) - 1
    if more > 0:
        msg += f" (and {more} more error{'s' if more > 1 else ''})"
    return InputError(msg, file=file, line=line, column=col, field=_fmt_loc(loc) or None)


def validate_data(data: Any, marks, model: type[M], file: str | None = None, context=None) -> M:
    try:
        return model.model_validate(data, context=context)
    except ValidationError as e:
        raise validation_error(e, marks, data, file) from None


def load_model(path: str | Path, model: type[M], context: dict | None = None) -> M:
    """Read ``path`` and validate it against ``model``. Every failure is an InputError."""
    return loads_model(read_yaml_file(path), model, str(path), context)


def loads_model(text: str, model: type[M], file: str, context: dict | None = None) -> M:
    """Parse YAML ``text`` (named ``file`` in errors) and validate it against ``model``."""
    data, marks = parse_yaml(text, file=file)
    if data is None:
        raise InputError("file is empty", file=file, line=1)
    if not isinstance(data, dict):
        raise InputError("expected a mapping at the top level", file=file, line=1, column=1)
    return validate_data(data, marks, model, file=file, context=context)
