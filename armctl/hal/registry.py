"""Named pressure backends, imported lazily (python-can style).

    from armctl.hal.registry import create_backend, available_backends
    backend = create_backend("fake", options={"seed": "3", "fault_overpressure": "2@1.5"})
    backend.open(); reading = backend.exchange(cmd_kpa); backend.vent(); backend.close()

``BACKENDS`` maps a name to ``"module:Class"``; the module is imported only when that backend
is created, so ``armctl --help`` does not pay for pyserial or numpy. Other packages add
backends through the entry point group ``armctl.backends`` (:mod:`armctl.plugins`,
docs/hardware.md). Each backend class
declares ``OPTIONS``: ``{key: (parser, help)}``; ``--backend-opt KEY=VALUE`` strings are
parsed here and every mistake is an :class:`InputError` naming the option.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from armctl.errors import InputError
from armctl.keyvalue import parse_key_values
from armctl.plugins import Registry

if TYPE_CHECKING:
    from armctl.hal.base import PressureBackend
    from armctl.hal.rig import RigConfig

BACKENDS: dict[str, str] = {
    "fake": "armctl.hal.fake:FakeBackend",
    "itv0030": "armctl.hal.itv0030:Itv0030Backend",
}

OPT_FIELD = "--backend-opt"
REGISTRY = Registry("armctl.backends", BACKENDS, what="backend", field="--backend")

OptionSpec = tuple[Callable[[str], Any], str]


def available_backends() -> list[str]:
    """Built-in and installed (entry point) backend names."""
    return REGISTRY.names()


def backend_class(name: str) -> type:
    return REGISTRY.load(name)


def parse_backend_opts(items: Iterable[str] | None) -> dict[str, str]:
    """``["seed=3", "noise_kpa=0.5"]`` -> ``{"seed": "3", "noise_kpa": "0.5"}``."""
    return parse_key_values(items, OPT_FIELD)


def parse_options(name: str, cls: type, options: Mapping[str, str]) -> dict[str, Any]:
    specs: dict[str, OptionSpec] = getattr(cls, "OPTIONS", {})
    parsed: dict[str, Any] = {}
    for key, raw in options.items():
        if key not in specs:
            known = ", ".join(sorted(specs)) or "none"
            raise InputError(
                f"unknown option {key!r} for backend {name} (known: {known})", field=OPT_FIELD
            )
        parser, _help = specs[key]
        try:
            parsed[key] = parser(str(raw))
        except InputError:
            raise
        except (ValueError, TypeError) as e:
            raise InputError(f"{key}={raw!r}: {e}", field=OPT_FIELD) from None
    return parsed


def resolve_rig(rig: RigConfig | str | Path | None, n_channels: int) -> RigConfig:
    # lazy: the rig file (pydantic, yaml), only when a backend is made
    from armctl.hal.rig import RigConfig, check_channels, load_rig

    if isinstance(rig, RigConfig):
        return check_channels(rig, n_channels)
    return load_rig(rig, n_channels=n_channels)


def create_backend(
    name: str = "fake",
    *,
    rig: RigConfig | str | Path | None = None,
    port: str | None = None,
    options: Mapping[str, str] | None = None,
    n_channels: int = 6,
) -> PressureBackend:
    """Build (not open) the backend ``name``. InputError for an unknown name or bad option."""
    cls = backend_class(name)
    parsed = parse_options(name, cls, dict(options or {}))
    the_rig = resolve_rig(rig, n_channels)
    return cls(rig=the_rig, port=port, **parsed)


def options_help(name: str) -> dict[str, str]:
    """``{key: help}`` for a backend's options (for ``--help`` texts and docs)."""
    cls = backend_class(name)
    return {k: h for k, (_p, h) in getattr(cls, "OPTIONS", {}).items()}


# -- option parsers shared by backends ---------------------------------------------------
def opt_int(lo: int | None = None, hi: int | None = None) -> Callable[[str], int]:
    def parse(s: str) -> int:
        try:
            v = int(s)
        except ValueError:
            raise ValueError("expected an integer") from None
        if lo is not None and v < lo:
            raise ValueError(f"must be >= {lo}")
        if hi is not None and v > hi:
            raise ValueError(f"must be <= {hi}")
        return v

    return parse


def opt_float(lo: float | None = None, hi: float | None = None, lo_open: bool = False):
    def parse(s: str) -> float:
        try:
            v = float(s)
        except ValueError:
            raise ValueError("expected a number") from None
        if not math.isfinite(v):
            raise ValueError("must be finite")
        if lo is not None and (v < lo or (lo_open and v == lo)):
            raise ValueError(f"must be {'>' if lo_open else '>='} {lo}")
        if hi is not None and v > hi:
            raise ValueError(f"must be <= {hi}")
        return v

    return parse


def opt_bool(s: str) -> bool:
    v = s.strip().lower()
    if v in ("1", "true", "yes", "on", ""):
        return True
    if v in ("0", "false", "no", "off"):
        return False
    raise ValueError("expected true/false")
