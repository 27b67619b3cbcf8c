"""Run metadata as values: the writer stores a metadata record's lists and dicts as JSON text
and its numbers and booleans with ``str()``; :func:`meta_value` turns them back;
:func:`int_or_none` and :func:`utc_text` are the two other conversions ``info`` and ``runs``
show."""

from __future__ import annotations

import json
import math
import time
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


def int_or_none(text: str | None) -> int | None:
    """A metadata integer, None when absent or not an integer."""
    try:
        return int(text) if text not in (None, "") else None
    except ValueError:
        return None


def utc_text(ns: int | None) -> str | None:
    """A log time (ns since the epoch) as ISO 8601 UTC to the millisecond."""
    if ns is None:
        return None
    sec, frac = divmod(int(ns), 10**9)
    return time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(sec)) + f".{frac // 10**6:03d}Z"
