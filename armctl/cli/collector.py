"""Python's cyclic garbage collector during a fast-path command (``armctl.cli.main``).

A command's imports (numpy, pyarrow, mcap, armctl's own modules) make some 10^5 objects, none
of them garbage, and trigger 60-70 collections, each scanning the objects made so far: 15-25
ms of an hour's Parquet export, a twentieth of it, on the thread every other step waits for.
:func:`pause` (``main``, before a fast path's first import) stops collecting; the command
calls :func:`settled` once its imports are done: the objects alive then are frozen
(``gc.freeze``: no later collection scans them) and collecting resumes, for the command's
own objects (a folder of logs is read one log at a time). ``export``, ``runs``,
``replay --predict-only`` and ``analyze`` settle; ``predict`` ends within milliseconds,
paused. :func:`resume` undoes both, for a caller that goes on (tests calling ``main``
in-process; a line left to typer).
"""

from __future__ import annotations

import gc

_paused = False  # collecting stopped by pause()
_froze = False  # objects frozen by settled()


def pause() -> None:
    """No collection until :func:`settled` (or :func:`resume`)."""
    global _paused
    if gc.isenabled():
        gc.disable()
        _paused = True


def settled() -> None:
    """The start-up's objects frozen, collecting resumed (if :func:`pause` stopped it)."""
    global _paused, _froze
    if _paused:
        gc.freeze()
        gc.enable()
        _paused, _froze = False, True


def resume() -> None:
    """Collecting as it was before :func:`pause`, nothing frozen."""
    global _paused, _froze
    if _froze:
        gc.unfreeze()
        _froze = False
    if _paused:
        gc.enable()
        _paused = False
