"""MATLAB .mat (v5) files through ``scipy.io.savemat``: one struct per table plus ``meta``.

Columns are column vectors (``oned_as="column"``), text columns cell arrays of char, names
long (up to 63 characters, :mod:`armctl.export.names`). MATLAB's v5 format holds at most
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


def _column(c: np.ndarray) -> np.ndarray:
    if c.dtype == object:
        cell = np.empty(len(c), dtype=object)
        cell[:] = ["" if s is None else s for s in c.tolist()]
        return cell
    return c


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
