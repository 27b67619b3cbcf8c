"""A parsed protocol file: its validated model, text and YAML positions, and how to name a
field of it in an error (file, line, column, field)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from armctl.errors import InputError
from armctl.protocol.models import Protocol
from armctl.yamlio import Loc, _fmt_loc, locate


@dataclass
class ProtocolFile:
    model: Protocol
    path: Path
    text: str
    marks: dict[Loc, tuple[int, int]] = field(repr=False, default_factory=dict)
    data: Any = field(repr=False, default=None)  # the parsed YAML (plain Python)

    @property
    def file(self) -> str:
        return str(self.path)

    def where(self, loc: Loc) -> tuple[int | None, int | None]:
        """(line, column) of a field path, or of its nearest enclosing node."""
        return where(tuple(loc), self.marks, self.data)

    def error(self, message: str, loc: Loc) -> InputError:
        line, col = self.where(loc)
        return InputError(
            message, file=self.file, line=line, column=col, field=_fmt_loc(loc) or None
        )

    def resolve_path(self, rel: str) -> Path:
        """A path written in the protocol, relative to the protocol file's directory."""
        p = Path(rel).expanduser()
        return p if p.is_absolute() else (self.path.parent / p)


def _value_at(data: Any, loc: Loc) -> Any:
    cur = data
    for part in loc:
        in_dict = isinstance(cur, dict) and part in cur
        in_list = isinstance(cur, list) and isinstance(part, int) and 0 <= part < len(cur)
        if in_dict or in_list:
            cur = cur[part]
        else:
            return None
    return cur


def where(loc: Loc, marks: dict[Loc, tuple[int, int]], data: Any) -> tuple[int | None, int | None]:
    """Like :func:`armctl.yamlio.locate`, but a mapping or list value written under its key
    (``settle:`` then an indented block) is located at its key, where a reader looks."""
    if loc and (*loc, "__key__") in marks and isinstance(_value_at(data, loc), (dict, list)):
        return marks[(*loc, "__key__")]
    return locate(loc, marks)
