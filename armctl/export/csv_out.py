"""CSV tables: a header line of column names, one line per row, ``meta.json`` beside them.

Numbers are written in their shortest round-trip form (the same double reads back), a
missing number (NaN) as an empty field, booleans as ``true``/``false``, text quoted as RFC
4180 says when it holds a comma, a quote or a line break. With pyarrow installed (the
``export`` extra) its C++ CSV writer formats the rows (about 5x faster); without it, columns
are formatted whole with C-level ``map`` calls. Both read back to the same values (tested).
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
    if _empty(cols):
        return header + "\n"
    rows = map(",".join, zip(*(_strings(c) for c in cols.values()), strict=True))
    return header + "\n" + "\n".join(rows) + "\n"


ARROW_BATCH_ROWS = 65536  # rows formatted at a time (pyarrow's 1024: about 20 % slower)


def _arrow_write(sink: Any, cols: dict[str, np.ndarray]) -> None:
    """The rows (no header) through pyarrow's CSV writer into ``sink`` (a file or an Arrow
    stream), batch by batch (ImportError without pyarrow)."""
    import pyarrow as pa  # lazy: pyarrow (~0.3 s), an optional dependency
    import pyarrow.csv as pacsv

    arrays = {
        k: pa.array(v.tolist(), type=pa.string()) if v.dtype == object
        else pa.array(v, from_pandas=v.dtype.kind == "f")  # NaN -> null: an empty field
        for k, v in cols.items()
    }  # fmt: skip
    opts = pacsv.WriteOptions(
        include_header=False, quoting_style="needed", batch_size=ARROW_BATCH_ROWS
    )
    pacsv.write_csv(pa.table(arrays), sink, opts)


def _header(cols: dict[str, np.ndarray]) -> bytes:
    return (",".join(cols) + "\n").encode("utf-8")


def _empty(cols: dict[str, np.ndarray]) -> bool:
    return not cols or not len(next(iter(cols.values())))


def arrow_bytes(cols: dict[str, np.ndarray]) -> bytes:
    """The same table through pyarrow's CSV writer (ImportError without pyarrow)."""
    import pyarrow as pa  # lazy: pyarrow (~0.3 s), an optional dependency

    if _empty(cols):
        return _header(cols)
    sink = pa.BufferOutputStream()
    _arrow_write(sink, cols)
    return _header(cols) + sink.getvalue().to_pybytes()


def write(path: Path, cols: dict[str, np.ndarray], *, force: bool) -> None:
    """One table's file: through pyarrow straight into the file when it is installed."""
    try:
        import pyarrow.csv  # noqa: F401  # lazy: pyarrow (~0.3 s), an optional dependency
    except ImportError:
        arrow = False
    else:
        arrow = True
    with open_output(path, force=force, flag="-o") as f:
        if not arrow:
            f.write(table_text(cols).encode("utf-8"))
            return
        f.write(_header(cols))
        if not _empty(cols):
            _arrow_write(f, cols)


def write_meta(path: Path, meta: dict[str, Any], *, force: bool) -> None:
    with open_output(path, force=force, flag="-o") as f:
        f.write(orjson.dumps(meta, option=orjson.OPT_INDENT_2) + b"\n")
