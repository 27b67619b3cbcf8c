"""Trigger pairing: each capture mark matched with one frame of every camera. Events in,
pairs out; no threads (the camera observer's pairing thread feeds it).

Software trigger: each camera fires once per mark; a pair is done when every camera has
sent its frame (or its miss) for that trigger id, whatever the order the events arrive in.
Free run: the frame nearest in time to the mark, per camera, final once a frame at or after
the mark has arrived (an earlier one may still be beaten); at the end every open mark takes
the nearest frame seen. A frame further than ``late_ns`` from its mark is ``late``.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import Any


@dataclass(slots=True)
class Trigger:
    trigger_id: int
    t_mark_ns: int
    sample: int
    label: str
    tags: dict[str, Any]


@dataclass
class Pair:
    message: dict[str, Any]  # an armctl.CameraTrigger message
    late: list[tuple[str, str]] = field(default_factory=list)  # (camera, warning)
    missed: list[str] = field(default_factory=list)  # cameras without a frame


class TriggerPairing:
    def __init__(self, names: list[str], mode: str, late_ns: int) -> None:
        self.names = list(names)
        self.mode = mode
        self.software = mode == "software"
        self.late_ns = int(late_ns)
        self.open: dict[int, dict[str, Any]] = {}  # trigger_id -> {"trig", "frames"}
        self.recent: dict[str, deque] = {n: deque(maxlen=16) for n in self.names}
        self.early: dict[int, dict[str, Any]] = {}  # software: frames before their mark

    def feed(self, ev: tuple) -> list[Pair]:
        """One event: ``("capture", Trigger)``, ``("frame", camera, trigger_id, frame_index,
        block_id, t_frame_ns)`` or ``("missed", camera, trigger_id, why)``; the pairs it
        completes."""
        kind = ev[0]
        if kind == "capture":
            trig: Trigger = ev[1]
            entry: dict[str, Any] = {"trig": trig, "frames": {}}
            self.open[trig.trigger_id] = entry
            if self.software:
                entry["frames"].update(self.early.pop(trig.trigger_id, {}))
            else:
                for n in self.names:
                    self._nearest(entry, n, final=False)
        elif kind == "frame":
            _, n, tid, idx, block, t_frame = ev
            info = {"frame_index": idx, "block_id": block, "t_frame_mono_ns": t_frame}
            if self.software:
                if tid in self.open:
                    self.open[tid]["frames"][n] = info
                else:
                    self.early.setdefault(tid, {})[n] = info
            else:
                self.recent[n].append(info)
                for entry in self.open.values():
                    if n not in entry["frames"] or not entry["frames"][n].get("final"):
                        self._nearest(entry, n, final=t_frame >= entry["trig"].t_mark_ns)
        elif kind == "missed":
            _, n, tid, _why = ev
            if tid in self.open:
                self.open[tid]["frames"][n] = None
            else:
                self.early.setdefault(tid, {})[n] = None
        done = [t for t, e in self.open.items() if self._done(e)]
        return [self._pair(self.open.pop(t)) for t in done]

    def finish(self) -> list[Pair]:
        """The end of the run: every open mark as it stands (free run: nearest frame)."""
        out = []
        for entry in self.open.values():
            if not self.software:
                for n in self.names:
                    self._nearest(entry, n, final=True)
            out.append(self._pair(entry))
        self.open.clear()
        return out

    def _nearest(self, entry: dict[str, Any], n: str, final: bool) -> None:
        t_mark = entry["trig"].t_mark_ns
        best = min(self.recent[n], key=lambda f: abs(f["t_frame_mono_ns"] - t_mark), default=None)
        if best is not None:
            entry["frames"][n] = {**best, "final": final}

    def _done(self, entry: dict[str, Any]) -> bool:
        fr = entry["frames"]
        if self.software:
            return all(n in fr for n in self.names)
        return all(n in fr and fr[n] is not None and fr[n].get("final") for n in self.names)

    def _pair(self, entry: dict[str, Any]) -> Pair:
        trig: Trigger = entry["trig"]
        pair = Pair({})
        frames = []
        complete = True
        for n in self.names:
            info = entry["frames"].get(n)
            if info is None:
                complete = False
                pair.missed.append(n)
                frames.append(
                    {
                        "camera": n,
                        "frame_index": None,
                        "block_id": None,
                        "t_frame_mono_ns": None,
                        "dt_ns": None,
                        "status": "missed",
                    }
                )
                continue
            dt = info["t_frame_mono_ns"] - trig.t_mark_ns
            status = "late" if abs(dt) > self.late_ns else "ok"
            if status == "late":
                complete = False
                pair.late.append(
                    (
                        n,
                        f"camera {n}: frame {info['frame_index']} is {dt / 1e6:.1f} ms from "
                        f"capture '{trig.label}' (limit {self.late_ns / 1e6:.1f} ms)",
                    )
                )
            frames.append(
                {
                    "camera": n,
                    "frame_index": info["frame_index"],
                    "block_id": info["block_id"],
                    "t_frame_mono_ns": info["t_frame_mono_ns"],
                    "dt_ns": dt,
                    "status": status,
                }
            )
        pair.message = {
            "trigger_id": trig.trigger_id,
            "sample": trig.sample,
            "label": trig.label,
            "t_mark_mono_ns": trig.t_mark_ns,
            "mode": self.mode,
            "complete": complete,
            "frames": frames,
        }
        return pair
