"""``--where`` and ``--sort`` over the index, as SQL through SQLite, harmlessly.

``--where`` is an SQL expression over the fields of :data:`armctl.catalogue.fields.FIELDS`
(``protocol = 's-motion' and exit_code = 0``, ``duration_s > 60``, ``topics like
'%/markers/measured%'``, ``json_extract(lab, '$.lab.operator') = 'ana'``). It runs on a
read-only connection under an authorizer that allows only reading the ``runs`` table and a
list of plain functions: anything else (writing, attaching, pragmas, recursive queries, other
tables) is refused, and a query that runs too long is stopped. Errors are one line (exit 2);
an unknown field names the fields there are.
"""

from __future__ import annotations

import re
import sqlite3
from pathlib import Path
from typing import Any

from armctl.catalogue.fields import NAMES
from armctl.errors import InputError

FUNCTIONS = frozenset(
    [
        "abs",
        "coalesce",
        "glob",
        "ifnull",
        "iif",
        "instr",
        "length",
        "like",
        "lower",
        "ltrim",
        "max",
        "min",
        "nullif",
        "printf",
        "replace",
        "round",
        "rtrim",
        "substr",
        "substring",
        "trim",
        "typeof",
        "upper",
        "json_extract",
        "json_type",
        "json_valid",
        "json_array_length",
        "date",
        "time",
        "datetime",
        "julianday",
        "strftime",
        "unixepoch",
    ]
)
MAX_STEPS = 2000  # progress-handler calls (every 1000 VM steps): a few seconds at most


def _authorizer(action: int, a1: str | None, a2: str | None, db: Any, src: Any) -> int:
    if action == sqlite3.SQLITE_SELECT:
        return sqlite3.SQLITE_OK
    if action == sqlite3.SQLITE_READ and a1 == "runs":
        return sqlite3.SQLITE_OK
    if action == sqlite3.SQLITE_FUNCTION and (a2 or "").lower() in FUNCTIONS:
        return sqlite3.SQLITE_OK
    return sqlite3.SQLITE_DENY


def fields_list() -> str:
    return ", ".join(NAMES)


def _sort(field: str | None) -> str:
    if field is None:
        return "start_ns IS NULL, start_ns, name"
    desc = field.startswith("-")
    name = field.lstrip("-")
    if name not in NAMES:
        raise InputError(f"unknown field {name!r}; the fields are: {fields_list()}", field="--sort")
    return f"{name} IS NULL, {name}{' DESC' if desc else ''}, name"


def select(
    db: sqlite3.Connection, index: Path | None, where: str | None, sort: str | None
) -> list[dict[str, Any]]:
    """The rows matching ``where`` in ``sort`` order (``-field``: descending)."""
    order = _sort(sort)
    q = db
    if index is not None:  # a separate read-only connection to the index file
        q = sqlite3.connect(f"{index.resolve().as_uri()}?mode=ro", uri=True)
    steps = 0

    def stop() -> int:
        nonlocal steps
        steps += 1
        return 1 if steps > MAX_STEPS else 0

    sql = f"SELECT {', '.join(NAMES)} FROM runs"
    if where is not None and where.strip():
        sql += f" WHERE ({where})"
    sql += f" ORDER BY {order}"
    try:
        q.set_authorizer(_authorizer)
        q.set_progress_handler(stop, 1000)
        rows = q.execute(sql).fetchall()
    except sqlite3.Error as e:
        msg = str(e)
        m = re.match(r"no such column: (.+)", msg)
        if m:
            raise InputError(
                f"unknown field {m.group(1)!r}; the fields are: {fields_list()}", field="--where"
            ) from None
        if steps > MAX_STEPS:
            msg = "the query took too long"
        raise InputError(f"not a usable SQL expression ({msg})", field="--where") from None
    finally:
        q.set_authorizer(None)
        q.set_progress_handler(None, 0)
        if q is not db:
            q.close()
    return [dict(zip(NAMES, r, strict=True)) for r in rows]
