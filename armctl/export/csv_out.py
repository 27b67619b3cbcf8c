"""CSV tables: a header line of column names, one line per row, ``meta.json`` beside them.

Numbers are written in Python's shortest round-trip form (the same double reads back), a
missing number (NaN) as an empty field, booleans as ``true``/``false``, text quoted as RFC
4180 says when it holds a comma, a quote or a line break. Columns are formatted whole with
C-level ``map`` calls, not cell by cell.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import orjson

from armctl.outputs import open_output


def _quoted(s: str | None) -> str:
    if s is None:
        return ""
    if any(c in s for c in ',"\n\r'):
        return '"' + s.replace('"', '""') + '"'
    return s


def _strings(col: np.ndarray) -> list[str]:
    if col.dtype == object:
        return list(map(_quoted, col.tolist()))
    if col.dtype == bool:
        return ["true" if v else "false" for v in col.tolist()]
    if col.dtype.kind == "f":
        out = list(map(repr, col.astype(np.float64).tolist()))
        for i in np.flatnonzero(np.isnan(col)).tolist():
            out[i] = ""
        return out
    return list(map(str, col.tolist()))


def table_text(cols: dict[str, np.ndarray]) -> str:
    header = ",".join(cols)
    if not cols or not len(next(iter(cols.values()))):
        return header + "\n"
    rows = map(",".join, zip(*(_strings(c) for c in cols.values()), strict=True))
    return header + "\n" + "\n".join(rows) + "\n"


def write(path: Path, cols: dict[str, np.ndarray], *, force: bool) -> None:
    with open_output(path, force=force, flag="-o") as f:
        f.write(table_text(cols).encode("utf-8"))


def write_meta(path: Path, meta: dict[str, Any], *, force: bool) -> None:
    with open_output(path, force=force, flag="-o") as f:
        f.write(orjson.dumps(meta, option=orjson.OPT_INDENT_2) + b"\n")
