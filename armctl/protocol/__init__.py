"""Protocols: YAML files describing pressure experiments, compiled to a timed Schedule.

    from armctl.protocol import load_protocol, compile_protocol, summarize
    proto = load_protocol("protocols/demo.yaml")          # InputError with file:line:col: field
    compiled = compile_protocol(proto, time_scale=0.01)   # checks the whole schedule
    compiled.schedule                                     # armctl.protocol.schedule.Schedule
    summarize(compiled)                                   # the dry-run JSON object

Attributes are imported lazily so ``import armctl.protocol.schedule`` stays light.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from armctl.protocol.compiler import Compiled, StepInfo, compile_protocol
    from armctl.protocol.loader import ProtocolFile, load_protocol, loads_protocol
    from armctl.protocol.summary import summarize

__all__ = [
    "Compiled",
    "ProtocolFile",
    "StepInfo",
    "compile_protocol",
    "load_protocol",
    "loads_protocol",
    "summarize",
]

_WHERE = {
    "Compiled": "armctl.protocol.compiler",
    "StepInfo": "armctl.protocol.compiler",
    "compile_protocol": "armctl.protocol.compiler",
    "ProtocolFile": "armctl.protocol.loader",
    "load_protocol": "armctl.protocol.loader",
    "loads_protocol": "armctl.protocol.loader",
    "summarize": "armctl.protocol.summary",
}


def __getattr__(name: str) -> Any:
    mod = _WHERE.get(name)
    if mod is None:
        raise AttributeError(f"module 'armctl.protocol' has no attribute {name!r}")
    import importlib  # lazy: lazy attributes (PEP 562): import armctl.protocol loads no pydantic

    return getattr(importlib.import_module(mod), name)
