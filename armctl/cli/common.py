"""Helpers every command shares: JSON/rich output, number-list parsing, error rendering.

Commands import heavy modules (numpy, the model, mcap) inside their bodies so that start-up
stays fast; this module imports only the standard library, typer and rich lazily.
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Callable
from typing import Any

from armctl.errors import InputError

JSON_HELP = "Print one JSON object on stdout instead of tables (stable shape, see README)."
FORCE_HELP = "Replace existing output files (atomically); without it an existing file is exit 2."


def _default(o: Any) -> Any:
    try:
        import numpy as np
    except ImportError:  # pragma: no cover
        np = None
    if np is not None:
        if isinstance(o, np.ndarray):
            return o.tolist()
        if isinstance(o, np.generic):
            return o.item()
    if hasattr(o, "model_dump"):
        return o.model_dump(mode="json")
    if isinstance(o, (set, tuple)):
        return list(o)
    return str(o)


def _finite(o: Any) -> Any:
    """Replace NaN/inf by None so the output is strict JSON."""
    if isinstance(o, float) and not math.isfinite(o):
        return None
    if isinstance(o, dict):
        return {k: _finite(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_finite(v) for v in o]
    return o


def dumps(obj: Any) -> str:
    return json.dumps(_finite(json.loads(json.dumps(obj, default=_default))), allow_nan=False)


def console(stderr: bool = False):
    from rich.console import Console

    return Console(stderr=stderr, highlight=False)


def emit(obj: Any, as_json: bool, human: Callable[[Any], None] | None = None) -> None:
    """Print ``obj`` as one JSON line (``--json``) or through ``human(console)``."""
    if as_json:
        sys.stdout.write(dumps(obj) + "\n")
        sys.stdout.flush()
    elif human is not None:
        human(console())
    else:
        console().print_json(dumps(obj))


def report_log_failure(res: dict[str, Any]) -> None:
    """The first stderr line of a run whose log could not be written (disk full, ...)."""
    msg = (res.get("extra") or {}).get("log_failure")
    if msg:
        sys.stderr.write(f"armctl: error: {msg}; the run was stopped and vented\n")
        sys.stderr.flush()


def parse_floats(text: str, name: str, count: int | None = None) -> list[float]:
    """Parse '40,0,0,0,50,0' (commas and/or spaces). Raises InputError naming ``name``."""
    parts = [p for p in text.replace(",", " ").split() if p]
    if not parts:
        raise InputError("expected a comma-separated list of numbers", field=name)
    out: list[float] = []
    for i, p in enumerate(parts):
        try:
            v = float(p)
        except ValueError:
            raise InputError(f"value {i + 1} ({p!r}) is not a number", field=name) from None
        if not math.isfinite(v):
            raise InputError(f"value {i + 1} ({p!r}) is not finite", field=name)
        out.append(v)
    if count is not None and len(out) != count:
        raise InputError(f"expected {count} values, got {len(out)}", field=name)
    return out
