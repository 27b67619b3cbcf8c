"""A plain command line read without typer: the start-up of ``armctl export`` and ``armctl
runs`` (typer 0.29 builds a pydantic TypeAdapter for every option it parses: about 0.2 s of
imports and schema building, more than an export of the per-sample tables writes in).

:func:`parse` reads exactly the options a command declares, in any order (``--opt value``,
``--opt=value``, the flags, the positional arguments) and returns None for anything else:
``--help``, an unknown, repeated or combined option, a missing value, a value that starts
with ``-``, a number it does not read as a plain decimal, ``--``. The command line then goes
through typer, which says what is wrong, so every message stays typer's. The command's typer
definition stays the one that ``--help`` shows; both call the same function.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

_NUMBER = re.compile(r"^[+-]?(\d+(\.\d*)?|\.\d+)([eE][+-]?\d+)?$")


def parse(
    args: Sequence[str],
    word: str,
    options: Mapping[str, tuple[str, type, Any]],
    flags: Mapping[str, str],
    positional: Sequence[tuple[str, Any]] = (),
    required: Sequence[str] = (),
) -> dict[str, Any] | None:
    """``args`` (``word`` first) as {name: value}, or None to let typer parse them.
    ``options``: option spelling -> (name, kind: str, float or Path, default); ``flags``:
    flag spelling -> name (False unless given); ``positional``: (name, default) in order;
    ``required``: names that must be given."""
    if not args or args[0] != word:
        return None
    out: dict[str, Any] = {name: default for name, _, default in options.values()}
    out.update(dict.fromkeys(flags.values(), False))
    out.update(positional)
    seen: set[str] = set()
    places = iter(name for name, _ in positional)
    i = 1
    while i < len(args):
        a = args[i]
        i += 1
        if a in flags:
            name = flags[a]
            if name in seen:
                return None
            seen.add(name)
            out[name] = True
            continue
        if not a.startswith("-"):
            name = next(places, None)
            if name is None:
                return None
            seen.add(name)
            out[name] = Path(a)
            continue
        spelling, eq, value = a.partition("=")
        if eq and (not spelling.startswith("--") or not value):
            return None  # click reads -o=x as the value "=x"; an empty value: typer's word
        if spelling not in options or (not eq and i >= len(args)):
            return None
        if not eq:
            value = args[i]
            i += 1
            if not value or value.startswith("-"):
                return None
        name, kind, _ = options[spelling]
        if name in seen:
            return None
        seen.add(name)
        if kind is float:
            if not _NUMBER.match(value):
                return None
            out[name] = float(value)
        else:
            out[name] = kind(value)
    if any(r not in seen for r in required):
        return None
    return out
