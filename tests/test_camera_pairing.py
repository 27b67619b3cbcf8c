"""Trigger pairing without threads: events in, pairs out."""

from __future__ import annotations

from armctl.cameras.pairing import Trigger, TriggerPairing

MS = 1_000_000


def _trig(tid: int, t_ms: float) -> Trigger:
    return Trigger(tid, int(t_ms * MS), 10 * tid, f"cap {tid}", {})


def _frame(cam: str, tid: int, idx: int, t_ms: float) -> tuple:
    return ("frame", cam, tid, idx, 100 + idx, int(t_ms * MS))


def test_software_pairs_complete_in_any_event_order() -> None:
    p = TriggerPairing(["left", "right"], "software", late_ns=5 * MS)
    assert p.feed(_frame("left", 0, 7, 1.0)) == []  # a frame before its capture event
    assert p.feed(("capture", _trig(0, 0.0))) == []
    (pair,) = p.feed(_frame("right", 0, 3, 2.0))
    msg = pair.message
    assert msg["complete"] and msg["trigger_id"] == 0 and msg["sample"] == 0
    assert [f["frame_index"] for f in msg["frames"]] == [7, 3]
    assert [f["dt_ns"] for f in msg["frames"]] == [1 * MS, 2 * MS]
    assert pair.late == [] and pair.missed == []


def test_software_missed_and_late_frames_are_flagged() -> None:
    p = TriggerPairing(["left", "right"], "software", late_ns=5 * MS)
    p.feed(("capture", _trig(1, 0.0)))
    p.feed(("missed", "left", 1, "no frame"))
    (pair,) = p.feed(_frame("right", 1, 4, 9.0))
    assert not pair.message["complete"]
    assert [f["status"] for f in pair.message["frames"]] == ["missed", "late"]
    assert pair.missed == ["left"] and pair.late[0][0] == "right"


def test_free_run_takes_the_nearest_frame_once_one_after_the_mark_arrived() -> None:
    p = TriggerPairing(["cam"], "free_run", late_ns=20 * MS)
    p.feed(_frame("cam", -1, 0, 0.0))
    assert p.feed(("capture", _trig(0, 24.0))) == []  # only a frame before: not final
    assert p.feed(_frame("cam", -1, 1, 20.0)) == []
    (pair,) = p.feed(_frame("cam", -1, 2, 40.0))  # after the mark: the nearest (20 ms) wins
    assert pair.message["frames"][0]["frame_index"] == 1
    assert pair.message["frames"][0]["dt_ns"] == -4 * MS and pair.message["complete"]


def test_finish_emits_open_marks_as_they_stand() -> None:
    p = TriggerPairing(["a", "b"], "software", late_ns=5 * MS)
    p.feed(("capture", _trig(0, 0.0)))
    p.feed(_frame("a", 0, 1, 1.0))
    (pair,) = p.finish()
    assert [f["status"] for f in pair.message["frames"]] == ["ok", "missed"]
    assert p.finish() == []
