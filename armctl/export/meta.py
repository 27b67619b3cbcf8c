"""What goes with every export of a log: its metadata records, where it came from, what was
exported. One JSON-able dict: Parquet key-value metadata (key ``armctl``, and a few flat keys),
the ``meta`` struct of a .mat file, ``meta.json`` beside CSV tables."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from armctl.digest import sha256_file
from armctl.log.meta_values import meta_value
from armctl.version import __version__

MAX_ATTACHED_TEXT = 1 << 20  # YAML attachments up to this size go in the metadata as text


class Hashes:
    """The sha256 of some files, hashed in order on a thread started at once: hashlib releases
    the GIL, so the hashing runs beside the command's imports and checks. The thread is a
    daemon: a command refused meanwhile exits without waiting for it."""

    def __init__(self, paths: Iterable[Path]) -> None:
        self._paths = [Path(p) for p in paths]
        self._done: dict[Path, str | None] = {}
        self._cond = threading.Condition()
        threading.Thread(target=self._run, name="sha256", daemon=True).start()

    def _run(self) -> None:
        for p in self._paths:
            try:
                h: str | None = sha256_file(p)
            except OSError:  # hashed again by get(), which raises it where it is handled
                h = None
            with self._cond:
                self._done[p] = h
                self._cond.notify_all()

    def get(self, path: Path) -> str:
        """The file's sha256 (hashed here if it is not one of the paths)."""
        path = Path(path)
        if path not in self._paths:
            return sha256_file(path)
        with self._cond:
            self._cond.wait_for(lambda: path in self._done)
        got = self._done[path]
        return got if got is not None else sha256_file(path)


def export_meta(
    log: Any, tables: dict[str, dict[str, Any]], t0_ns: int, sha256: str | None = None
) -> dict[str, Any]:
    """The metadata of one exported log; ``tables``: name -> {topic, schema, rows, columns};
    ``sha256``: the log file's, when already computed (else read here)."""
    records = {
        name: {k: meta_value(v) for k, v in rec.items()} for name, rec in log.metadata().items()
    }
    run = records.get("run", {})
    status = records.get("run_status", {})
    attached = {
        a.name: a.text()
        for a in log.attachments()
        if a.media_type == "application/yaml" and len(a.data) <= MAX_ATTACHED_TEXT
    }
    path = Path(log.path)
    return {
        "source": path.name,
        "source_sha256": sha256 if sha256 is not None else sha256_file(path),
        "source_size_bytes": path.stat().st_size,
        "log_format": log.format,
        "truncated": bool(log.truncated),
        "warnings": list(log.warnings),
        "protocol": run.get("protocol"),
        "arm": run.get("arm"),
        "rig": run.get("rig"),
        "backend": run.get("backend"),
        "command_line": run.get("command_line"),
        "armctl_version": run.get("armctl_version"),
        "python": run.get("python"),
        "exit_code": status.get("exit_code"),
        "reason": status.get("reason"),
        "run_start_ns": t0_ns,
        "time": "log_time_ns: the message's log time (ns, Unix epoch); t_s: seconds from "
        "run_start_ns",
        "exported_by": f"armctl {__version__}",
        "exported_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "tables": tables,
        "metadata": records,
        "attachments": attached,
    }
