"""The runner: executes a compiled protocol on a pressure backend, logging every sample.

    from armctl.runner import execute_protocol
    result = execute_protocol("protocols/demo.yaml", out="runs/demo.mcap", time_scale=0.1)
    result.exit_code, result.reason, result.samples, result.missed

    from armctl.runner import run_schedule          # a Schedule you built yourself (replay)
    result = run_schedule(schedule, backend, arm=arm, log=LogWriter(path), run_dir=folder)

    from armctl.runner import RunSession            # the log, observers and backend around it
    with RunSession(out, given=True, force=False, backend=backend) as session:
        result = session.run(schedule, arm=arm)

Names are imported lazily so ``import armctl.runner`` stays cheap.
"""

from __future__ import annotations

from typing import Any

__all__ = ["RunResult", "RunSession", "execute_protocol", "run_schedule", "RunOptions"]

_WHERE = {
    "RunResult": "armctl.runner.result",
    "RunSession": "armctl.runner.session",
    "run_schedule": "armctl.runner.engine",
    "execute_protocol": "armctl.runner.execute",
    "RunOptions": "armctl.runner.execute",
}


def __getattr__(name: str) -> Any:
    if name in _WHERE:
        import importlib  # lazy: lazy attributes (PEP 562): import armctl.runner loads no engine

        return getattr(importlib.import_module(_WHERE[name]), name)
    raise AttributeError(f"module 'armctl.runner' has no attribute {name!r}")
