"""armctl.predict.skeleton: a batch rendered from the skeleton is, message for message, what
orjson writes for the plain dict; the /tf messages are their reference encoding."""

from __future__ import annotations

import copy

import numpy as np
import orjson
import pytest

from armctl.log import foxglove as fx
from armctl.log.writer import encode_message
from armctl.model import load_arm
from armctl.predict import Predictor
from armctl.predict.messages import RESOLUTION
from armctl.predict.skeleton import Skeleton

SPECIAL = [0.0, -0.0, np.nan, np.inf, -np.inf, 1e-7, -2.5e-12, 123456789.0, 1e300, 0.1, 1 / 3]


def _message(stamp: dict, values: dict, sample: object) -> dict:
    """A nested message: a shared stamp (twice), numbers in lists and dicts, a tag string."""
    return {
        "a": [{"t": stamp, "v": {"x": values["x"], "y": values["y"]}}, {"t": stamp}],
        "meta": [{"key": "sample", "value": sample}, {"key": "kind", "value": "n@"}],
        "w": values["w"],
        "empty": [],
    }


def _filled(row_i: np.ndarray, row_f: np.ndarray) -> dict:
    stamp = {"sec": int(row_i[0]), "nsec": int(row_i[1])}
    vals = dict(zip("xyw", row_f.tolist(), strict=True))
    return _message(stamp, vals, str(int(row_i[2])))


def test_a_rendered_batch_is_orjson_of_each_plain_dict() -> None:
    mark = Skeleton.mark
    msg = _message(
        {"sec": mark("sec"), "nsec": mark("nsec")},
        {c: mark(c) for c in "xyw"},
        Skeleton.text("sample"),
    )
    sk = Skeleton(copy.deepcopy(msg), ["sec", "nsec", "sample"], ["x", "y", "w"])
    rng = np.random.default_rng(5)
    m = 300
    ints = np.stack(
        [rng.integers(0, 2**40, m), rng.integers(0, 10**9, m), np.arange(m) * 7], axis=1
    )
    floats = rng.normal(0, 1, (m, 3)) * 10.0 ** rng.integers(-9, 9, (m, 3))
    floats[: len(SPECIAL), 0] = SPECIAL
    floats[5:20, 1] = np.round(floats[5:20, 1], 6)
    got = sk.render(ints, floats)
    assert len(got) == m
    for i in range(m):
        assert got[i] == encode_message(_filled(ints[i], floats[i])), i
    assert orjson.loads(got[2])["w"] is not None and orjson.loads(got[2])["a"][0]["v"]["x"] is None
    # one message, and none
    assert sk.render(ints[3:4], floats[3:4]) == [got[3]]
    assert sk.render(ints[:0], floats[:0]) == []


def test_a_skeleton_refuses_a_missing_slot() -> None:
    with pytest.raises(ValueError, match="missing"):
        Skeleton({"a": Skeleton.mark("x")}, ["x", "y"])


def test_tf_messages_are_the_frames_in_metres_as_orjson_writes_them() -> None:
    arm = load_arm(None)
    rng = np.random.default_rng(3)
    n = 40
    lo, hi = arm.pressure_range_kpa()
    cmd = rng.uniform(lo, hi, (n, arm.n_chambers))
    s = np.arange(n)
    wall = 1_700_000_000_987_654_321 + s * 10_000_000
    got = Predictor(arm).messages(s, 1000 + s, wall, cmd, cmd, s % 4 == 0)["/tf"]
    assert got.rows.tolist() == list(range(0, n, 4))
    frames = arm.forward_pressures(cmd[got.rows]).frames
    for r, f, data in zip(got.rows.tolist(), frames, got.messages, strict=True):
        ref = fx.frame_transforms(int(wall[r]), fx.chain_transforms(f))  # full precision
        obj = orjson.loads(data)
        assert data == encode_message(obj)  # orjson's own text for the dict
        assert len(obj["transforms"]) == len(ref["transforms"]) == arm.n_segments
        for a, b in zip(obj["transforms"], ref["transforms"], strict=True):
            assert list(a) == list(b) and a["timestamp"] == b["timestamp"]
            assert (a["parent_frame_id"], a["child_frame_id"]) == (
                b["parent_frame_id"], b["child_frame_id"],
            )  # fmt: skip
            ta = [a["translation"][c] for c in "xyz"]
            half = RESOLUTION["tf_m"] / 2 + 1e-8  # rounded to its step: within half of it
            np.testing.assert_allclose(ta, [b["translation"][c] for c in "xyz"], atol=half)
            qa = np.array([a["rotation"][c] for c in "xyzw"])
            qb = np.array([b["rotation"][c] for c in "xyzw"])
            half = RESOLUTION["tf_quaternion"] / 2 + 1e-12
            assert min(np.abs(qa - qb).max(), np.abs(qa + qb).max()) < half


def _batch(seed: int, n: int, every: int, straight: int = 0) -> tuple:
    """(arm, Predictor.messages' arguments): n random pressures in the calibrated range (the
    first ``straight`` at 0 kPa), commanded = measured, every ``every``-th sample visual."""
    arm = load_arm(None)
    lo, hi = arm.pressure_range_kpa()
    cmd = np.random.default_rng(seed).uniform(lo, hi, (n, arm.n_chambers))
    cmd[:straight] = 0.0
    s = np.arange(n)
    return arm, (s, 1000 + s, 1_700_000_000_987_654_321 + s * 10_000_000, cmd, cmd, s % every == 0)


def test_deferred_text_renders_the_same_messages() -> None:
    """Predictor(defer_text=True): /tf and the backbone come as Deferred (the numbers); their
    render() is the text messages() writes otherwise, and encode() renders them itself."""
    from armctl.predict.messages import Deferred

    n = 50
    arm, args = _batch(8, n, 5)
    now = Predictor(arm).messages(*args)
    later = Predictor(arm, defer_text=True).messages(*args)
    for topic in ("/tf", "/prediction/backbone"):
        job = later[topic].messages
        assert isinstance(job, Deferred) and len(job.ints) == n // 5
        assert job.render() == now[topic].messages
        assert later[topic].rows.tolist() == now[topic].rows.tolist()
    assert Predictor(arm, defer_text=True).encode(*args) == Predictor(arm).encode(*args)


def test_spliced_text_joins_each_message_after_its_prefix() -> None:
    """Skeleton.spliced: the sizes are the rendered messages' lengths; join(prefix) writes each
    message after its prefix row (one copy), join() the messages alone; an empty piece (two
    slots side by side) and an empty batch work too."""
    mark = Skeleton.mark
    sk = Skeleton({"a": [mark("i"), mark("x")], "b": mark("y")}, ["i"], ["x", "y"])
    rng = np.random.default_rng(11)
    m = 57
    ints = rng.integers(-(2**62), 2**62, (m, 1))
    floats = rng.normal(0, 1, (m, 2)) * 10.0 ** rng.integers(-12, 12, (m, 2))
    floats[: len(SPECIAL), 1] = SPECIAL
    msgs = sk.render(ints, floats)
    sp = sk.spliced(ints, floats)
    assert len(sp) == m and sp.sizes.tolist() == [len(x) for x in msgs]
    pre = rng.integers(0, 256, (m, 5)).astype(np.uint8)
    assert sp.join(pre) == b"".join(bytes(p) + x for p, x in zip(pre, msgs, strict=True))
    assert sp.join() == b"".join(msgs)
    with pytest.raises(ValueError, match="prefix row"):
        sp.join(pre[:-1])
    assert sk.spliced(ints[:0], floats[:0]).join(pre[:0]) == b""
    side = Skeleton([mark("i"), mark("x")], ["i"], ["x"])  # the piece between them: ","
    assert side.render(ints[:2], floats[:2, :1]) == [
        encode_message([int(ints[i, 0]), float(floats[i, 0])]) for i in range(2)
    ]


def test_spliced_text_frames_as_its_messages_do() -> None:
    """armctl.log.framing.frame: JSON text still spliced gives the records (headers, sizes,
    offsets) of the same messages as a list of bytes."""
    from armctl.log.framing import frame

    n = 40
    arm, args = _batch(9, n, 3)
    job = Predictor(arm, defer_text=True).messages(*args)["/prediction/backbone"].messages
    times = args[2][: len(job.ints)]
    body, offsets = frame(7, 2**32 - 3, times, job.spliced())  # sequence numbers wrap
    ref_body, ref_offsets = frame(7, 2**32 - 3, times, job.render())
    assert body == ref_body
    assert offsets.tolist() == ref_offsets.tolist() and offsets[-1] == len(body)
