"""Parquet tables through pyarrow (the Arrow reference implementation), zstd-compressed.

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


def require() -> None:
    """InputError (exit 2, one line) when pyarrow is not installed."""
    try:
        import pyarrow  # noqa: F401
        import pyarrow.parquet  # noqa: F401
    except ImportError:
        raise InputError(f"Parquet export needs pyarrow: {INSTALL}", field="--format") from None


def _array(col: np.ndarray) -> Any:
    import pyarrow as pa  # lazy: pyarrow (~0.3 s), an optional dependency (the export extra)

    if col.dtype == object:
        return pa.array(col.tolist(), type=pa.string())
    return pa.array(col)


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

    t = pa.table({k: _array(v) for k, v in cols.items()}).replace_schema_metadata(kv)
    with open_output(path, force=force, flag="-o") as f:
        # dictionary encoding only for text (labels repeat; measured floats do not: twice as
        # fast and smaller without it)
        text = [k for k, v in cols.items() if v.dtype == object]
        pq.write_table(t, f, compression="zstd", use_dictionary=text)
