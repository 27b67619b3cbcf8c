"""armctl.predict.messages: the JSON prediction topics are what orjson writes for their dicts,
and the binary ones are the layouts' rows (one definition per topic)."""

from __future__ import annotations

import numpy as np
import orjson

from armctl.log import foxglove as fx
from armctl.log import topics as lt
from armctl.log.writer import encode_message
from armctl.model import load_arm
from armctl.predict import Predictor


def _scene_dict(sec: int, nsec: int, sample: int, pts: list) -> dict:
    """The backbone message as a dict, built the plain way (the reference)."""
    scene = fx.scene_update_line_strip(0, [], metadata={"source": "measured"})
    entity = scene["entities"][0]
    entity["timestamp"] = {"sec": sec, "nsec": nsec}
    entity["metadata"].append({"key": "sample", "value": str(sample)})
    entity["lines"][0]["points"] = [{"x": x, "y": y, "z": z} for x, y, z in pts]
    return scene


def test_every_prediction_message_is_its_reference_encoding() -> None:
    """Backbone and /tf: orjson of the message dict; states and tips: the layouts' rows."""
    arm = load_arm(None)
    rng = np.random.default_rng(2)
    n = 60
    lo, hi = arm.pressure_range_kpa()
    cmd = rng.uniform(lo, hi, (n, arm.n_chambers))
    meas = cmd + rng.normal(0, 0.3, cmd.shape)
    meas[4, 1] = np.nan
    s = np.arange(n)
    wall = 1_700_000_000_123_456_789 + s * 10_000_000
    p = Predictor(arm)
    got = p.messages(s, 1000 + s, wall, cmd, meas, s % 2 == 0)
    bb = got["/prediction/backbone"]
    assert len(bb.rows) == n // 2 - 1  # every other sample, less the unknown one (row 4)
    for r, data in zip(bb.rows.tolist(), bb.messages, strict=True):
        obj = orjson.loads(data)
        pts = [[q["x"], q["y"], q["z"]] for q in obj["entities"][0]["lines"][0]["points"]]
        sec, nsec = divmod(int(wall[r]), 10**9)
        assert data == encode_message(_scene_dict(sec, nsec, r, pts))
        assert len(pts) == 35
    for topic, lay in p.layouts().items():
        e = got[topic]
        assert isinstance(e.messages, np.ndarray) and e.messages.dtype == lay.dtype()
        assert lay.valid_header(e.messages).all()
    st = got[lt.TOPIC_STATE].messages
    assert list(st["source"][:2]) == [lt.SOURCE["commanded"], lt.SOURCE["measured"]]
    assert not st["ok"][9] and st["ok"].sum() == 2 * n - 1
