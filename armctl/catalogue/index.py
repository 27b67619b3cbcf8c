"""The catalogue's index: one SQLite file beside the logs, ``.armctl-runs.sqlite``.

Each row is one log's fields (:mod:`armctl.catalogue.fields`) keyed by path, size and mtime:
a log whose size or mtime changed is read again, a new one is added, a deleted one dropped,
so the index is never stale when a query runs. A folder that cannot be written gets an
index in memory (read every time). An index of another version, or one that is not a
readable SQLite file, is rebuilt.
"""

from __future__ import annotations

import contextlib
import os
import sqlite3
from pathlib import Path
from typing import Any

from armctl.catalogue.fields import FIELDS, NAMES, read_row

INDEX_NAME = ".armctl-runs.sqlite"
VERSION = 2  # PRAGMA user_version of the index; another value: rebuilt (2: lab records)


def _create(db: sqlite3.Connection) -> None:
    cols = ", ".join(f"{n} {t}" for n, t, _ in FIELDS)
    db.execute("DROP TABLE IF EXISTS runs")
    db.execute(f"CREATE TABLE runs ({cols}, PRIMARY KEY (path))")
    db.execute(f"PRAGMA user_version = {VERSION}")


def _connect(path: Path | None) -> sqlite3.Connection:
    if path is None:
        db = sqlite3.connect(":memory:")
        _create(db)
        return db
    try:
        db = sqlite3.connect(path)
        if db.execute("PRAGMA user_version").fetchone()[0] != VERSION:
            _create(db)
        db.execute("SELECT path, size_bytes, mtime_ns FROM runs LIMIT 1").fetchall()
        return db
    except sqlite3.DatabaseError:  # not SQLite, or damaged: start again
        with contextlib.suppress(NameError, sqlite3.Error):
            db.close()
        with contextlib.suppress(OSError):
            os.unlink(path)
        db = sqlite3.connect(path)
        _create(db)
        return db


def empty() -> sqlite3.Connection:
    """An empty index in memory (to check a query before any file is touched)."""
    return _connect(None)


def index_path(folder: Path) -> Path | None:
    """Where the folder's index lives (None: the folder is not writable, index in memory)."""
    p = folder / INDEX_NAME
    if p.exists():
        return p if os.access(p, os.W_OK) and os.access(folder, os.W_OK) else None
    return p if os.access(folder, os.W_OK | os.X_OK) else None


def refresh(folder: Path, logs: list[Path]) -> tuple[sqlite3.Connection, Path | None, int]:
    """The index of ``folder`` brought up to date for ``logs``: (connection, index file or
    None, how many logs were read)."""
    where = index_path(folder)
    try:
        db = _connect(where)
    except sqlite3.Error:
        where, db = None, _connect(None)
    known = {p: (s, m) for p, s, m in db.execute("SELECT path, size_bytes, mtime_ns FROM runs")}
    now: dict[str, Path] = {str(p): p for p in logs}
    gone = [p for p in known if p not in now]
    read = 0
    rows: list[dict[str, Any]] = []
    for key, p in now.items():
        st = p.stat()
        if known.get(key) == (st.st_size, st.st_mtime_ns):
            continue
        rows.append(read_row(p))
        read += 1
    if gone or rows:
        with db:
            db.executemany("DELETE FROM runs WHERE path = ?", [(g,) for g in gone])
            marks = ", ".join("?" for _ in NAMES)
            db.executemany(
                f"INSERT OR REPLACE INTO runs ({', '.join(NAMES)}) VALUES ({marks})",
                [tuple(r[n] for n in NAMES) for r in rows],
            )
    return db, where, read
