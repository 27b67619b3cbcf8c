"""MATLAB .mat (v5) files through ``scipy.io.savemat``: one struct per table plus ``meta``.

Columns are column vectors (``oned_as="column"``), text columns char matrices (one row per
row, padded with spaces: ``cellstr(S.protocol_step.label)`` in MATLAB), or cell arrays when a
value is longer than 256 characters; names long (up to 63 characters,
:mod:`armctl.export.names`). MATLAB's v5 format holds at most
2 GiB in one variable, and scipy cannot write v7.3: a table bigger than that is refused
before anything is written, pointing to Parquet or CSV.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from armctl.errors import InputError
from armctl.export.names import identifier, unique
from armctl.outputs import open_output

MAX_VARIABLE_BYTES = 2**31 - 1  # one v5 variable (a table's struct)


def table_bytes(cols: dict[str, np.ndarray]) -> int:
    n = 0
    for c in cols.values():
        if c.dtype == object:
            n += sum(2 * len(s) + 64 for s in c.tolist() if s is not None) + 64 * len(c)
        else:
            n += c.nbytes
    return n


def check_size(name: str, nbytes: int, source: str) -> None:
    if nbytes > MAX_VARIABLE_BYTES:
        raise InputError(
            f"table {name} would be {nbytes / 2**30:.1f} GiB, over the 2 GiB a .mat (v5) "
            "variable holds: export it with --format parquet or --format csv (or cut it with "
            "--start/--end or --topics)",
            file=source,
            field="--format",
        )


def _mat_value(v: Any) -> Any:
    """A metadata value as savemat takes it: dicts as structs (keys made identifiers),
    lists of numbers as vectors, other lists as cell arrays, None as an empty matrix."""
    if isinstance(v, dict):
        taken: set[str] = set()
        return {unique(identifier(k, "k"), taken): _mat_value(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        if v and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
            return np.asarray(v, dtype=float)
        cell = np.empty(len(v), dtype=object)
        cell[:] = [_mat_value(x) for x in v]
        return cell
    if v is None:
        return np.zeros((0, 0))
    return v


MAX_CHAR_WIDTH = 256  # longer text (JSON of long lists, image bytes) stays a cell array


def _column(c: np.ndarray) -> np.ndarray:
    """A column as savemat writes it fast: text as a char matrix, one row per row padded
    with spaces (a cell array of char costs scipy tens of microseconds per cell), unless
    some value is longer than MAX_CHAR_WIDTH; a missing text is empty."""
    if c.dtype != object:
        return c
    values = ["" if s is None else s for s in c.tolist()]
    width = max(map(len, values), default=0)
    if width <= MAX_CHAR_WIDTH:
        return np.char.ljust(np.array(values, dtype=f"U{max(width, 1)}"), max(width, 1))
    cell = np.empty(len(values), dtype=object)
    cell[:] = values
    return cell


def write(
    path: Path, tables: dict[str, dict[str, np.ndarray]], meta: dict[str, Any], *, force: bool
) -> None:
    import scipy.io  # lazy: scipy (~0.3 s), only for .mat files

    for name, cols in tables.items():
        check_size(name, table_bytes(cols), str(meta.get("source")))
    mdict: dict[str, Any] = {
        name: {k: _column(c) for k, c in cols.items()} for name, cols in tables.items()
    }
    mdict["meta"] = _mat_value(meta)
    with open_output(path, force=force, flag="-o") as f:
        scipy.io.savemat(f, mdict, do_compression=False, oned_as="column", long_field_names=True)
