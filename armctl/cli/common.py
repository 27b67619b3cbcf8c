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
        import numpy as np  # lazy: start-up: loaded only when this command runs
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


# Tables printed to a file or a pipe are not cut at rich's default 80 columns.
PIPE_WIDTH = 200


def console(stderr: bool = False):
    """A rich console for human output. Markup is OFF: labels, paths and messages are data
    and print as they are ('[rep 1/2]', 'armctl[basler]'); style with ``style=`` or
    :func:`styled`. No highlighting, no re-wrapping of long text lines (soft wrap: the
    terminal wraps them), and wide tables when not writing to a terminal."""
    import os  # lazy: start-up: loaded only when this command runs

    from rich.console import Console  # lazy: start-up: loaded only when this command runs

    stream = sys.stderr if stderr else sys.stdout
    tty = hasattr(stream, "isatty") and stream.isatty()
    width = None if tty or os.environ.get("COLUMNS") else PIPE_WIDTH
    return Console(stderr=stderr, highlight=False, soft_wrap=True, width=width, markup=False)


def styled(*parts: str | tuple[str, str]):
    """A rich Text from plain strings and (text, style) pairs; no markup is parsed."""
    from rich.text import Text  # lazy: start-up: loaded only when this command runs

    return Text.assemble(*parts)


def emit(obj: Any, as_json: bool, human: Callable[[Any], None] | None = None) -> None:
    """Print ``obj`` as one JSON line (``--json``) or through ``human(console)``. Every
    object has ``"ok"``: a result that does not say otherwise succeeded."""
    if isinstance(obj, dict) and "ok" not in obj:
        obj = {"ok": True, **obj}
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


def finish_run(
    res: dict[str, Any], as_json: bool, human: Callable[[dict[str, Any], Any], None]
) -> None:
    """How ``run`` and ``replay`` end: the log-failure line, the report (``--json`` on stdout,
    else ``human(res, console)``, on stderr when the run failed), then the run's exit code."""
    report_log_failure(res)
    code = int(res.get("exit_code", 0))
    if as_json:
        emit(res, True)
    else:
        human(res, console(stderr=code != 0))
    if code != 0:
        import typer  # lazy: start-up: loaded only when this command runs

        raise typer.Exit(code)


def print_warnings(con: Any, warnings: Any) -> None:
    """Each warning as one 'warning: ...' line; the text is data, never rich markup."""
    for w in warnings or []:
        con.print(styled(("warning:", "yellow"), f" {w}"))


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
