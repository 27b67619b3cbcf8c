"""A fixed malloc mmap threshold for runs, so big temporaries never fragment the heap.

glibc raises its mmap threshold each time a large mmapped block is freed (up to 32 MiB), so
after the first camera frames (1600 x 1200 images, their PNG buffers, previews: several MB
each, in the camera and encoder threads) such temporaries come from the threads' heaps
instead, whose free space fragments and is not returned: RSS rose ~10-20 KB/s through a run
at 1 kHz with fake cameras and never levelled off within minutes. With the threshold fixed
at 1 MiB every block that large is its own mapping, returned to the system when freed, and a
run's RSS stays flat (benchmarks/bench_memory.py). Smaller allocations are unchanged. Other
C libraries (musl, macOS) have no dynamic threshold: nothing to do there.
"""

from __future__ import annotations

import ctypes
import platform
import sys

MMAP_THRESHOLD_BYTES = 1 << 20
_M_MMAP_THRESHOLD = -3  # glibc's mallopt parameter number (malloc.h)
_done = False


def fix_mmap_threshold(nbytes: int = MMAP_THRESHOLD_BYTES) -> bool:
    """Set glibc's mmap threshold once per process (True if set now or before)."""
    global _done
    if _done:
        return True
    if not sys.platform.startswith("linux") or platform.libc_ver()[0] != "glibc":
        return False
    try:
        libc = ctypes.CDLL(None)
        _done = bool(libc.mallopt(_M_MMAP_THRESHOLD, int(nbytes)))
    except (OSError, AttributeError):  # no mallopt in this C library
        return False
    return _done
