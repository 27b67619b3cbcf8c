"""Parquet tables through pyarrow (the Arrow reference implementation), written for old
readers as well as new ones, MATLAB's among them (:data:`WRITER_OPTIONS`).

Each file carries the export's metadata as key-value metadata: ``armctl`` (the whole
:mod:`armctl.export.meta` dict as JSON) and flat keys (``protocol``, ``arm``, ``rig``,
``source_sha256``, ``table``, ``topic``) for readers that show key-value pairs as they are.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import orjson

from armctl.errors import InputError
from armctl.outputs import open_output

INSTALL = "pip install 'armctl[export]'"
FLAT_KEYS = ("protocol", "arm", "rig", "source", "source_sha256")

# What every table is written with, chosen for old readers as well as new ones: MATLAB's
# ``parquetread`` (R2019a+) runs on the Arrow C++ library of its release, and pyarrow's newer
# defaults are unreadable there. Checked by reading an hour log's whole export back with
# pyarrow releases since 2019 (docs/analysis.md, "Which readers read the files"): Arrow C++
# 1.0 (July 2020) and later read every table, 0.13 (April 2019) the tables without text
# (pressures, predicted states).
# - Parquet format version 1.0: flags bit-packed (2.x writes them RLE-encoded, which Arrow
#   C++ 6.0 cannot read), unsigned 32-bit integers as INT64;
# - every column PLAIN: no DELTA_BINARY_PACKED (Arrow C++ reads it since 6.0; it made the
#   pressure tables 4x smaller), no dictionaries (before 3.0, a dictionary-encoded column
#   beside others made the whole file unreadable; zstd shrinks repeated labels as well);
# - zstd, but for a column under SMALL_COLUMN_BYTES, stored uncompressed: zstd saves at most
#   a few kB there, and a page it cannot shrink (a short run's few labels) is stored as it is
#   under the codec's name, which Arrow C++ before 3.0 fails to decompress (the 8 s demo's
#   export: 5 of 13 tables read by Arrow 1.0 and 2.0 with zstd everywhere, 13 of 13 so).
WRITER_OPTIONS: dict[str, Any] = {"version": "1.0", "use_dictionary": False}
SMALL_COLUMN_BYTES = 64 << 10


def compression(arrays: dict[str, Any]) -> dict[str, str]:
    """Each column's codec (see :data:`WRITER_OPTIONS`)."""
    return {k: "none" if a.nbytes < SMALL_COLUMN_BYTES else "zstd" for k, a in arrays.items()}


def require() -> None:
    """InputError (exit 2, one line) when pyarrow is not installed."""
    try:
        import pyarrow  # noqa: F401
        import pyarrow.parquet  # noqa: F401
    except ImportError:
        raise InputError(f"Parquet export needs pyarrow: {INSTALL}", field="--format") from None


def _array(col: np.ndarray) -> Any:
    """One column as an Arrow array. Numbers are wrapped as they are (their buffer, no copy:
    a chamber's column of ``Log.columns`` is contiguous), flags packed into Arrow's bitmap;
    not through ``pa.array``'s NumPy converter, which imports ``numpy.ma`` (~16 ms of an
    export's start-up, holding the GIL) and copies. Text (object) through ``pa.array``."""
    import pyarrow as pa  # lazy: pyarrow (~0.3 s), an optional dependency (the export extra)

    if col.dtype == object:
        return pa.array(col.tolist(), type=pa.string())
    if col.ndim != 1 or col.dtype.kind not in "biuf" or not col.dtype.isnative:
        return pa.array(col)  # not a column of armctl's tables: the converter
    col = np.ascontiguousarray(col)
    data = np.packbits(col, bitorder="little") if col.dtype.kind == "b" else col
    kind = pa.from_numpy_dtype(col.dtype)
    return pa.Array.from_buffers(kind, len(col), [None, pa.py_buffer(data)])


def key_values(meta: dict[str, Any], table: str) -> dict[str, str]:
    """The key-value metadata of one table's file (built when the table is handed to the
    writer: later tables do not change what an earlier file says)."""
    info = meta["tables"][table]
    kv = {"armctl": orjson.dumps(meta).decode(), "table": table, "topic": info["topic"]}
    kv.update({k: str(meta[k]) for k in FLAT_KEYS if meta.get(k) is not None})
    return kv


def write(path: Path, cols: dict[str, np.ndarray], kv: dict[str, str], *, force: bool) -> None:
    import pyarrow as pa  # lazy: pyarrow (~0.3 s), an optional dependency (the export extra)
    import pyarrow.parquet as pq

    arrays = {k: _array(v) for k, v in cols.items()}
    # numbers and flags are never null (a missing number is NaN): no definition levels to
    # write for them, ~10 % of a pressure table's write; text may be
    schema = pa.schema(
        [pa.field(k, a.type, nullable=cols[k].dtype == object) for k, a in arrays.items()],
        metadata=kv,
    )
    t = pa.table(arrays, schema=schema)
    # built in Arrow's own memory, then written in one call: pyarrow writing into a Python
    # file calls its write() ~700 times for an hour's pressure table, each call waiting for
    # the GIL, held by the thread reading the next table (up to the 5 ms switch interval):
    # 3.4 s instead of 0.1 s beside a busy thread. An hour's table is 5-6 MB.
    sink = pa.BufferOutputStream()
    pq.write_table(t, sink, compression=compression(arrays), **WRITER_OPTIONS)
    with open_output(path, force=force, flag="-o") as f:
        f.write(sink.getvalue())
