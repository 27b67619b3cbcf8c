"""Helpers for the protocol tests: paths, ERROR-LINE markers, and an independent oracle.

The oracle (:func:`reference`) reads a protocol's YAML with plain PyYAML and walks it by the
rules in docs/protocols.md, written out again here in the most direct way (no code shared
with armctl.protocol), to get the longest duration, the envelope per chamber and the number
of captures that ``summarize`` must report.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
PROTOCOLS = ROOT / "protocols"
BAD = ROOT / "tests" / "bad_protocols"
NAMES = ["s1c1", "s1c2", "s1c3", "s2c1", "s2c2", "s2c3"]

_MARK = re.compile(r"ERROR-LINE:?\s*(.*)$")


def shipped() -> list[Path]:
    return sorted(PROTOCOLS.glob("*.yaml"))


def bad_files() -> list[Path]:
    return sorted(BAD.glob("*.yaml"))


def error_marker(path: Path) -> tuple[int, str]:
    """(line, expected message fragment) of the single ``# ERROR-LINE: text`` comment."""
    hits = []
    for i, line in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
        m = _MARK.search(line)
        if m:
            hits.append((i, m.group(1).strip()))
    assert len(hits) == 1, f"{path.name}: expected one ERROR-LINE marker, found {len(hits)}"
    return hits[0]


def expand(schedule) -> np.ndarray:
    """Every sample's command, (n_samples, n_channels), from Segment.command."""
    rows = []
    for seg in schedule.segments:
        for k in range(seg.n_samples):
            rows.append(seg.command(k))
    return np.array(rows)


# -- the oracle -------------------------------------------------------------------------------
def _chans(ref) -> list[int]:
    if ref == "all":
        return list(range(6))
    if isinstance(ref, int):
        return [ref - 1]
    m = re.fullmatch(r"s(\d)c(\d)", ref)
    if m:
        return [(int(m.group(1)) - 1) * 3 + int(m.group(2)) - 1]
    m = re.fullmatch(r"s(\d)", ref)
    assert m, ref
    s = int(m.group(1)) - 1
    return [3 * s, 3 * s + 1, 3 * s + 2]


def _apply(p: list[float], spec) -> list[float]:
    q = list(p)
    if isinstance(spec, (int, float)):
        return [float(spec)] * 6
    if isinstance(spec, list):
        return [float(x) for x in spec]
    for k, v in spec.items():
        for c in _chans(k):
            q[c] = float(v)
    return q


class _Walk:
    def __init__(self, rate: float) -> None:
        self.rate = rate
        self.p = [0.0] * 6
        self.hi = [0.0] * 6
        self.samples = 0
        self.captures = 0

    def seconds(self, d: float) -> None:
        self.samples += int(np.floor(d * self.rate + 0.5))

    def to(self, q: list[float]) -> None:
        self.p = q
        self.hi = [max(a, b) for a, b in zip(self.hi, q, strict=True)]

    def steps(self, steps: list[dict]) -> None:
        for st in steps:
            k = st["kind"]
            if k == "set":
                self.to(_apply(self.p, st["kpa"]))
                self.samples += 1
            elif k == "ramp":
                q = _apply(self.p, st["target_kpa"])
                if "duration_s" in st:
                    self.seconds(st["duration_s"])
                else:
                    delta = max(abs(a - b) for a, b in zip(q, self.p, strict=True))
                    self.samples += int(np.ceil(delta / st["rate_kpa_s"] * self.rate - 1e-9))
                self.to(q)
            elif k == "hold":
                self.seconds(st["duration_s"] if "duration_s" in st else st["settle"]["timeout_s"])
            elif k == "capture":
                self.captures += 1
                if "duration_s" in st:
                    self.seconds(st["duration_s"])
                else:
                    self.samples += 1
            elif k == "vent":
                q = list(self.p)
                for c in [c for r in st.get("chambers", ["all"]) for c in _chans(r)]:
                    q[c] = 0.0
                self.to(q)
                if "duration_s" in st:
                    self.seconds(st["duration_s"])
                else:
                    self.samples += 1
            elif k == "repeat":
                for _ in range(st["count"]):
                    self.steps(st["steps"])
            elif k == "sweep":
                self.sweep(st)
            else:
                raise AssertionError(k)

    def _point(self, st: dict, g: list[int], level: float, last: bool) -> None:
        q = list(self.p)
        for c in g:
            q[c] = float(level)
        self.to(q)
        if st.get("rise_s", 0):
            self.seconds(st["rise_s"])
        else:
            self.samples += 1
        if "settle" in st:
            self.seconds(st["settle"]["timeout_s"])
        if st.get("capture", True):
            self.captures += 1
            self.samples += 1
        if st.get("hold_s", 0):
            self.seconds(st["hold_s"])
        if not last:
            return
        q = list(self.p)
        for c in g:
            q[c] = 0.0
        self.to(q)
        if st.get("vent_s", 0):
            self.seconds(st["vent_s"])
        else:
            self.samples += 1
        if st.get("rest_s", 0):
            self.seconds(st["rest_s"])

    def sweep(self, st: dict) -> None:
        """Samples, envelope and captures do not depend on the order of the points, so the
        walk goes group by group (a staircase or a loop: levels in a row, one vent)."""
        levels = st["levels_kpa"]
        if isinstance(levels, dict):  # {chamber or "a+b": [levels]}
            groups = [
                ([c for r in str(k).split("+") for c in _chans(_ref(r))], v)
                for k, v in levels.items()
            ]
        elif "segments" in st:
            per = st.get("segment_chambers", [1])
            groups = [([(s - 1) * 3 + c - 1 for c in per], levels) for s in st["segments"]]
        else:
            groups = [
                ([c for r in (g if isinstance(g, list) else [g]) for c in _chans(r)], levels)
                for g in st["chambers"]
            ]
        mode = st.get("return", "vent")
        for g, lv in groups:
            for _r in range(st.get("repetitions", 1)):
                if mode == "vent":
                    for level in lv:
                        self._point(st, g, level, last=True)
                    continue
                seq = list(lv) + (list(lv[-2::-1]) if mode == "down" else [])
                for i, level in enumerate(seq):
                    self._point(st, g, level, last=i == len(seq) - 1)


def _ref(text: str):
    """A chamber reference written as a mapping key: 4 -> 4, "s1c1" -> "s1c1"."""
    t = text.strip().lower()
    return int(t) if t.isdigit() else t


def reference(path: Path) -> dict:
    """Longest duration (s), per-chamber maximum (kPa) and capture count of a protocol."""
    doc = yaml.safe_load(path.read_text(encoding="utf-8"))
    w = _Walk(float(doc.get("rate_hz", 100)))
    w.steps(doc["steps"])
    return {
        "n_samples": w.samples,
        "duration_s": w.samples / w.rate,
        "max_kpa": dict(zip(NAMES, w.hi, strict=True)),
        "captures": w.captures,
    }
