"""Closed-loop tip positioning: measured markers in the loop (``armctl goto``, protocol
``goto``/``path`` steps, ``--learn``). docs/control.md is the long form.

    from armctl.control import goto
    res = goto([-20, 10, 150], out="runs/goto.mcap")
"""

from armctl.control.loop import LoopSettings, TipLoop
from armctl.control.run import GotoOptions, GotoResult, goto

__all__ = ["GotoOptions", "GotoResult", "LoopSettings", "TipLoop", "goto"]
