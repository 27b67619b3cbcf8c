"""Run metadata as values: the writer stores a metadata record's lists and dicts as JSON text
and its numbers and booleans with ``str()``; :func:`meta_value` turns them back."""

from __future__ import annotations

import json
import math
from typing import Any


def meta_value(text: str) -> Any:
    """A metadata string as the JSON value it holds: the writer stores lists and dicts as
    JSON text and numbers and booleans with str(); those come back as lists, dicts, numbers and
    booleans (a number
    only when it prints back exactly, so '007' or '1e3' stay strings); the rest stays text."""
    if text in ("true", "false", "True", "False"):
        return text.lower() == "true"
    t = text.strip()
    if t[:1] in ("[", "{"):
        try:
            return json.loads(t)
        except ValueError:
            return text
    for kind in (int, float):
        try:
            v = kind(text)
        except ValueError:
            continue
        if str(v) == text and (kind is int or math.isfinite(v)):
            return v
    return text
