"""Reading a protocol file: YAML with positions, the schema, and the syntax of pressure maps.

``load_protocol(path)`` returns a :class:`ProtocolFile` or raises an InputError naming the
file, line, column and field. Checks that need the arm (chamber names that exist, pressure
ranges, limits) happen in :func:`armctl.protocol.compiler.compile_protocol`.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from armctl.errors import InputError
from armctl.protocol import chambers as ch
from armctl.protocol.cameras import check_options_syntax
from armctl.protocol.models import (
    Protocol,
    RampStep,
    RepeatStep,
    SetStep,
    Step,
    SweepStep,
    VentStep,
)
from armctl.protocol.protocol_file import ProtocolFile, where
from armctl.yamlio import (
    Loc,
    _clean_loc,
    parse_yaml,
    read_yaml_file,
    validation_error,
)


def _validate(data: Any, marks: dict[Loc, tuple[int, int]], file: str) -> Protocol:
    try:
        return Protocol.model_validate(data)
    except ValidationError as e:
        err = validation_error(e, marks, data, file)
        first = e.errors(include_url=False)[0]
        loc = _clean_loc(tuple(first["loc"]), data)
        if first["type"] != "extra_forbidden" and first["type"] != "missing":
            err.line, err.column = where(loc, marks, data)
        err.message = err.message.removeprefix("Value error, ")
        err.args = (err.message,)
        raise err from None


def iter_steps(steps: list[Step], loc: Loc) -> Iterator[tuple[Step, Loc]]:
    """Every step (depth first, repeat bodies included once) with its field path."""
    for i, st in enumerate(steps):
        sloc = (*loc, i)
        yield st, sloc
        if isinstance(st, RepeatStep):
            yield from iter_steps(st.steps, (*sloc, "steps"))


def check_syntax(pf: ProtocolFile) -> None:
    """Parse every pressure map and chamber list once, so their errors surface at load time."""
    try:
        ch.parse_pressure_map(pf.model.limits.max_pressure_kpa, ("limits", "max_pressure_kpa"))
        for st, loc in iter_steps(pf.model.steps, ("steps",)):
            if isinstance(st, SetStep):
                ch.parse_pressure_map(st.kpa, (*loc, "kpa"))
            elif isinstance(st, RampStep):
                ch.parse_pressure_map(st.target_kpa, (*loc, "target_kpa"))
            elif isinstance(st, VentStep) and st.chambers is not None:
                ch.parse_chamber_list(st.chambers, (*loc, "chambers"))
            elif isinstance(st, SweepStep) and st.chambers is not None:
                for j, g in enumerate(st.chambers):
                    ch.parse_chamber_list(g, (*loc, "chambers", j))
            if isinstance(st, SweepStep) and isinstance(st.levels_kpa, dict):
                for key in st.levels_kpa:
                    ch.parse_group_key(key, (*loc, "levels_kpa", key))
    except ch.SpecError as e:
        raise pf.error(e.message, e.loc) from None
    check_options_syntax(pf)


def load_protocol(path: str | Path) -> ProtocolFile:
    """Read, parse and validate a protocol file. Every failure is an InputError."""
    return loads_protocol(read_yaml_file(path, "protocol file"), Path(path))


def loads_protocol(text: str, path: str | Path = "<protocol>") -> ProtocolFile:
    """Parse and validate protocol text; ``path`` names it in errors and anchors relative
    ``arm``/``rig``/``cameras.config`` paths (its directory)."""
    p = Path(path)
    file = str(path)
    data, marks = parse_yaml(text, file=file)
    if data is None:
        raise InputError("the protocol file is empty", file=file, line=1)
    if not isinstance(data, dict):
        raise InputError(
            "expected a mapping (name:, steps:, ...) at the top level", file=file, line=1, column=1
        )
    model = _validate(data, marks, file)
    pf = ProtocolFile(model=model, path=p, text=text, marks=marks, data=data)
    check_syntax(pf)
    return pf
