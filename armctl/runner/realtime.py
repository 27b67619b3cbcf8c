"""Real-time scheduling for the run's threads (Linux SCHED_FIFO; needs CAP_SYS_NICE or root).

The control loop takes :func:`realtime_priority`, the log thread the same a little below it,
and :func:`raise_helper_threads` lifts every other thread just above normal so none of them
is preempted while holding the interpreter lock (priority inversion).
"""

from __future__ import annotations

import contextlib
import os
import threading
from collections.abc import Iterator
from typing import Any

LOG_THREAD_NAME = "armctl-run-log"  # left to the log thread's own priority


@contextlib.contextmanager
def realtime_priority(enabled: bool, priority: int = 50) -> Iterator[str | None]:
    """SCHED_FIFO for the calling thread while inside (Linux; needs CAP_SYS_NICE or root).
    Yields None on success or when not asked, else a note saying why it was not applied."""
    if not enabled:
        yield None
        return
    setter = getattr(os, "sched_setscheduler", None)
    if setter is None or not hasattr(os, "SCHED_FIFO"):
        yield "realtime priority is not available on this platform"
        return
    try:
        old_policy, old_param = os.sched_getscheduler(0), os.sched_getparam(0)
        prio = min(priority, os.sched_get_priority_max(os.SCHED_FIFO))
        setter(0, os.SCHED_FIFO, os.sched_param(prio))
    except OSError as e:
        yield f"realtime priority refused by the OS ({e.strerror or e})"
        return
    try:
        yield None
    finally:
        with contextlib.suppress(OSError):
            setter(0, old_policy, old_param)


def raise_helper_threads(priority: int = 10) -> list[tuple[int, int, Any]]:
    """SCHED_FIFO ``priority`` for every other thread of this process (log flusher, camera
    and tracker threads): a helper preempted while holding the interpreter lock would stall
    the real-time loop (priority inversion). Returns what :func:`restore_threads` needs."""
    changed: list[tuple[int, int, Any]] = []
    me = threading.get_ident()
    for t in threading.enumerate():
        tid = getattr(t, "native_id", None)
        if tid is None or t.ident == me or t.name == LOG_THREAD_NAME:
            continue
        try:
            old = (os.sched_getscheduler(tid), os.sched_getparam(tid))
            os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
        except (OSError, AttributeError):
            continue
        changed.append((tid, *old))
    return changed


def restore_threads(changed: list[tuple[int, int, Any]]) -> None:
    for tid, policy, param in changed:
        with contextlib.suppress(OSError):  # the thread may be gone
            os.sched_setscheduler(tid, policy, param)
