"""YAML loading with source positions, so validation errors name file, line, column and field.

``load_model(path, Model)`` parses YAML, validates it with a pydantic model, and turns the
first validation error into an :class:`InputError` pointing at the offending YAML node.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, TypeVar

import yaml
from pydantic import BaseModel, ValidationError

from armctl.errors import InputError

M = TypeVar("M", bound=BaseModel)

Loc = tuple[int | str, ...]


class _PosLoader(yaml.SafeLoader):
    pass


def _construct(node: yaml.Node, path: Loc, marks: dict[Loc, tuple[int, int]], loader) -> Any:
    marks[path] = (node.start_mark.line + 1, node.start_mark.column + 1)
    if isinstance(node, yaml.MappingNode):
        out: dict[Any, Any] = {}
        loader.flatten_mapping(node)
        for knode, vnode in node.value:
            key = loader.construct_object(knode, deep=True)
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
    return loader.construct_object(node, deep=True)


def parse_yaml(text: str, file: str | None = None) -> tuple[Any, dict[Loc, tuple[int, int]]]:
    """Parse YAML text; return (data, marks) where marks maps a key path to (line, column)."""
    loader = _PosLoader(text)
    try:
        node = loader.get_single_node()
        marks: dict[Loc, tuple[int, int]] = {}
        if node is None:
            return None, marks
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
        raise InputError(f"YAML error: {e}", file=file) from None
    except InputError as e:
        e.file = file
        raise
    finally:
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
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError("file not found", file=str(path)) from None
    except IsADirectoryError:
        raise InputError("is a directory, not a file", file=str(path)) from None
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"cannot read: {e}", file=str(path)) from None
    data, marks = parse_yaml(text, file=str(path))
    if data is None:
        raise InputError("file is empty", file=str(path), line=1)
    if not isinstance(data, dict):
        raise InputError("expected a mapping at the top level", file=str(path), line=1, column=1)
    return validate_data(data, marks, model, file=str(path), context=context)
