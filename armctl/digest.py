"""Digests of files: the sha256 a log's derived files (exports, re-predicted logs, marker and
tracking results) record of their source."""

from __future__ import annotations

import hashlib
import mmap
from pathlib import Path

from armctl.log.records import mapped

BLOCK = 8 << 20  # bytes read and hashed at a time, where a file cannot be mapped


def sha256_file(path: str | Path, block: int = BLOCK) -> str:
    """The file's sha256 (hex). The file is memory-mapped and hashed in one call, with the GIL
    released throughout: a thread hashing beside busy Python code then never waits for the GIL
    (read 1 MiB at a time, an hour's log took 79 hand-overs of up to the 5 ms switch interval:
    0.87 s instead of 0.09 s beside a busy loop). A file that cannot be mapped (empty, a pipe)
    is read into one reused buffer, ``block`` bytes at a time."""
    h = hashlib.sha256()
    with open(path, "rb", buffering=0) as fh, mapped(fh) as f:
        if isinstance(f, mmap.mmap):
            h.update(f)
        else:
            buf = bytearray(block)
            view = memoryview(buf)
            while n := fh.readinto(buf):
                h.update(view[:n])
    return h.hexdigest()
