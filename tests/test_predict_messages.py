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
from armctl.predict.messages import BACKBONE_POINTS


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
        assert len(pts) == 1 + 2 * (BACKBONE_POINTS + 1)  # base, two sections and their ends
    for topic, lay in p.layouts().items():
        e = got[topic]
        assert isinstance(e.messages, np.ndarray) and e.messages.dtype == lay.dtype()
        assert lay.valid_header(e.messages).all()
    # the measured state every sample, the commanded one (first) on the visual samples only
    e = got[lt.TOPIC_STATE]
    st = e.messages
    c, m = lt.SOURCE["commanded"], lt.SOURCE["measured"]
    assert e.rows.tolist() == [r for r in range(n) for _ in range(2 - r % 2)]
    assert st["source"].tolist() == [x for r in range(n) for x in ([c, m] if r % 2 == 0 else [m])]
    assert st["sample"].tolist() == e.rows.tolist()
    assert not st["ok"][7] and st["ok"].sum() == n + n // 2 - 1  # row 4's measured state
    for topic in (lt.TOPIC_TIP, lt.TOPIC_COMMANDED_TIP):  # tips: the visual samples only
        assert got[topic].rows.tolist() == [r for r in range(0, n, 2) if topic != lt.TOPIC_TIP
                                            or r != 4]  # fmt: skip


class _Bytes:
    """The messages' bytes, padding included; ``[mask]`` joins the chosen ones (a
    fancy-indexed structured array would not copy the padding)."""

    def __init__(self, a: np.ndarray) -> None:
        self.rows = np.frombuffer(a.tobytes(), np.uint8).reshape(len(a), a.dtype.itemsize)

    def __getitem__(self, mask: np.ndarray) -> bytes:
        return self.rows[mask].tobytes()


_records = _Bytes


def test_every_sample_writes_the_older_layout() -> None:
    """``every_sample``: the tips and the commanded states on every sample (benchmarks write
    the older layout with it), the same numbers on the visual ones."""
    arm = load_arm(None)
    rng = np.random.default_rng(3)
    s = np.arange(20)
    cmd = rng.uniform(*arm.pressure_range_kpa(), (len(s), arm.n_chambers))
    batch = (s, 1000 + s, 10**18 + s * 10**7, cmd, cmd + rng.normal(0, 0.3, cmd.shape))
    visual = s % 5 == 0
    thin = Predictor(arm).messages(*batch, visual)
    full = Predictor(arm, every_sample=True).messages(*batch, visual)
    n = len(s)
    st = full[lt.TOPIC_STATE]
    assert st.rows.tolist() == np.repeat(s, 2).tolist()
    assert st.messages["source"].tolist() == [lt.SOURCE["commanded"], lt.SOURCE["measured"]] * n
    for topic in (lt.TOPIC_TIP, lt.TOPIC_COMMANDED_TIP):
        assert full[topic].rows.tolist() == s.tolist()
        assert thin[topic].rows.tolist() == s[visual].tolist()
        assert _records(full[topic].messages)[visual] == thin[topic].messages.tobytes()
    keep = np.isin(st.rows, s[visual]) | (st.messages["source"] == lt.SOURCE["measured"])
    assert _records(st.messages)[keep] == thin[lt.TOPIC_STATE].messages.tobytes()
    for topic in ("/tf", "/prediction/backbone"):  # the 3D topics: the visual samples either way
        assert full[topic].rows.tolist() == thin[topic].rows.tolist() == s[visual].tolist()
