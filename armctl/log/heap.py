"""Heap settings for the bulk log commands (``replay --predict-only``, ``analyze``,
``calibrate``).

They allocate and free buffers of 1-20 MB many times a second (rendered message text,
compressed chunks, numpy temporaries). glibc returns such buffers to the kernel when they are
freed (``mmap`` above its threshold, heap trimming), so every new one is faulted in again
page by page: about a tenth of predict-only's CPU time went to the kernel that way.
:func:`keep_freed_memory` makes glibc keep them for reuse (the process holds its peak
heap until it exits). A no-op where glibc's ``mallopt`` is missing (macOS, musl, Windows).
"""

from __future__ import annotations

_M_TRIM_THRESHOLD = -1
_M_TOP_PAD = -2
_M_MMAP_THRESHOLD = -3
_MMAP_MAX_THRESHOLD = 32 << 20  # glibc's upper bound for M_MMAP_THRESHOLD on 64-bit
_done = False


def keep_freed_memory() -> bool:
    """Keep freed memory in the process (see the module docstring). Returns whether glibc
    took the settings. Once per process; for command-line tools, not for a library user's
    process."""
    global _done
    if _done:
        return True
    try:
        import ctypes  # lazy: libc's mallopt, only when the heap is tuned

        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    ok = all(
        mallopt(param, value) == 1
        for param, value in (
            (_M_MMAP_THRESHOLD, _MMAP_MAX_THRESHOLD),
            (_M_TRIM_THRESHOLD, 1 << 30),
            (_M_TOP_PAD, 64 << 20),
        )
    )
    _done = ok
    return ok
