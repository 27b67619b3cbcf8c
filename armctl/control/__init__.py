"""Closed-loop tip positioning: measured markers in the loop (``armctl goto``, protocol
``goto``/``path`` steps, ``--learn``). docs/control.md is the long form.

    from armctl.control import goto
    res = goto([-20, 10, 150], out="runs/goto.mcap")
"""

from __future__ import annotations

from typing import Any

__all__ = ["goto", "GotoOptions", "GotoResult", "TipLoop", "LoopSettings"]

_WHERE = {
    "goto": "armctl.control.run",
    "GotoOptions": "armctl.control.run",
    "GotoResult": "armctl.control.run",
    "TipLoop": "armctl.control.loop",
    "LoopSettings": "armctl.control.loop",
}


def __getattr__(name: str) -> Any:
    if name in _WHERE:
        import importlib

        return getattr(importlib.import_module(_WHERE[name]), name)
    raise AttributeError(f"module 'armctl.control' has no attribute {name!r}")
