"""Names of exported tables and columns: valid MATLAB identifiers everywhere.

MATLAB's rule (``[A-Za-z][A-Za-z0-9_]*``, at most 63 characters with long field names) is
the strictest of the formats, so every table and column name follows it: Parquet, CSV,
pandas, polars and DuckDB take the same names unquoted.
"""

from __future__ import annotations

import hashlib
import re

MAX_NAME = 63  # MATLAB's namelengthmax
_BAD = re.compile(r"[^A-Za-z0-9_]+")
_RUN_BAD = re.compile(r"[^A-Za-z0-9._-]+")


def identifier(text: str, prefix: str = "x") -> str:
    """``text`` as a MATLAB identifier: other characters become ``_`` (runs of them one),
    a name not starting with a letter gets ``prefix`` + ``_``, and a name longer than 63
    characters is cut and ends in 6 hex digits of its hash (so two long names stay apart)."""
    name = _BAD.sub("_", str(text)).strip("_")
    if not name or not name[0].isalpha():
        name = f"{prefix}_{name}" if name else prefix
    if len(name) > MAX_NAME:
        tag = hashlib.sha256(str(text).encode()).hexdigest()[:6]
        name = f"{name[: MAX_NAME - 7].rstrip('_')}_{tag}"
    return name


def table_name(topic: str) -> str:
    """``/pressure/measured`` -> ``pressure_measured``."""
    return identifier(topic, "t")


def unique(name: str, taken: set[str]) -> str:
    """``name``, or ``name_2``, ``name_3``, ... if taken; the result is added to ``taken``."""
    out, k = name, 2
    while out in taken:
        suffix = f"_{k}"
        out = name[: MAX_NAME - len(suffix)] + suffix
        k += 1
    taken.add(out)
    return out


def run_name(stem: str) -> str:
    """A log's file name without ``.mcap`` as a folder-name-safe run name (the hive
    partition value ``run=<name>``): letters, digits, ``.``, ``_`` and ``-``; the rest ``_``."""
    name = _RUN_BAD.sub("_", stem).strip("._") or "run"
    return name[:120]


# longest first: kappa_per_mm -> kappa_0_per_mm
UNIT_SUFFIXES = ("_per_mm", "_mm", "_kpa", "_rad", "_ns", "_s", "_px", "_m", "_deg")
XYZ = ("x", "y", "z")


def element(field: str, index: int, length: int, *, chamber: bool = False) -> str:
    """The column of element ``index`` of a ``length``-element field: a 3-vector's
    components are x, y, z and go before the unit (``position_mm`` -> ``position_x_mm``);
    chambers (``chamber=True``) are c1, c2, ... (``chamber_lengths_c1_mm``); other arrays
    number their elements from 0 (``q_0``, ``q_1``, ...)."""
    part = f"c{index + 1}" if chamber else XYZ[index] if length == 3 else str(index)
    for unit in UNIT_SUFFIXES:
        if field.endswith(unit) and len(field) > len(unit):
            return f"{field[: -len(unit)]}_{part}{unit}"
    return f"{field}_{part}"
