"""The one ``KEY=VALUE`` parser (``--backend-opt``, ``--camera-opt``)."""

from __future__ import annotations

from collections.abc import Iterable

from armctl.errors import InputError


def parse_key_values(items: Iterable[str] | None, field: str) -> dict[str, str]:
    """``["seed=3", " noise_kpa = 0.5"]`` -> ``{"seed": "3", "noise_kpa": "0.5"}`` (keys and
    values stripped; a later key wins). InputError naming ``field`` for an item without
    ``=`` or with an empty key."""
    out: dict[str, str] = {}
    for item in items or ():
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise InputError(f"{item!r} is not KEY=VALUE", field=field)
        out[key] = value.strip()
    return out
