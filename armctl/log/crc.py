"""CRC-32 (the zlib/MCAP polynomial) of chunk records, written and read.

ISA-L's (python-isal: SIMD folding, about 4x zlib's speed on this project's 2-core machine,
8 against 2 GB/s) where it is installed, else zlib's; both give the same numbers and release
the GIL on large buffers (the chunk threads compute them). On a one-hour predict-only run
the CRCs of about 1 GB of records cost 0.5 s of CPU with zlib.
"""

from __future__ import annotations

try:
    from isal.isal_zlib import crc32
except ImportError:  # a platform without its wheel: zlib's, slower
    from zlib import crc32

__all__ = ["crc32", "fast"]


def fast() -> bool:
    """Whether ISA-L computes the CRCs."""
    return crc32.__module__.startswith("isal")
