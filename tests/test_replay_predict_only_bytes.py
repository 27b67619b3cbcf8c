"""One prediction path: a run's prediction messages and ``replay --predict-only``'s for the
same log and arm are the same bytes, clip notes included."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import orjson
from _run_helpers import armctl

from armctl.analysis.logdata import load_run
from armctl.log import topics
from armctl.log.reader import open_log
from armctl.model import arm_from_text, load_arm
from armctl.predict import PREDICTION_TOPICS, Predictor
from armctl.predict.messages import TOPIC_EVENT
from armctl.replay.predict_only import predict_only

FIXTURES = Path(__file__).parent / "fixtures"


def _predictions(path: Path) -> list[tuple[str, int, bytes]]:
    return [(m.topic, m.log_time_ns, m.data) for m in open_log(path).iter_raw(PREDICTION_TOPICS)]


def test_a_run_and_predict_only_write_the_same_prediction_bytes(tmp_path: Path) -> None:
    run = tmp_path / "run.mcap"
    r = armctl(
        "run", str(FIXTURES / "small_sweep.yaml"), "--time-scale", "0.05", "--out", str(run),
        "-q", "--json",
    )
    assert r.returncode == 0, r.stderr
    log = open_log(run)
    att = next(a for a in log.attachments() if a.name.startswith("arm/"))
    arm = arm_from_text(att.data.decode(), att.name)
    out = tmp_path / "again.mcap"
    # small batches: the run predicts one sample at a time, predict-only many
    rep = predict_only(run, out, arm, source_sha256="x", batch=37)
    want, got = _predictions(run), _predictions(out)
    assert len(want) > 100 and {t for t, _, _ in want} == set(PREDICTION_TOPICS) - {TOPIC_EVENT}
    assert got == want
    # the fake rig's monitors never read below 0 kPa (the arm's range starts there): no clip
    # notes, none counted, in both
    st = open_log(run).table("/prediction/state")
    clipped = (st["flags"] & topics.STATE_FLAGS["clipped"]) != 0
    data, _ = load_run(run)
    lo, _ = arm.pressure_range_kpa()
    assert np.min(lo) == 0.0 and data.measured.values.min() >= 0.0
    assert (data.measured.values == 0.0).any()  # vented chambers read exactly 0
    measured = st["source"] == topics.SOURCE["measured"]
    assert rep["predictions_clipped"] == int(np.count_nonzero(clipped & measured)) == 0


def test_batch_size_does_not_change_the_bytes() -> None:
    arm = load_arm(None)
    rng = np.random.default_rng(3)
    n = 40
    lo, hi = arm.pressure_range_kpa()
    cmd = rng.uniform(lo - 5, hi + 5, (n, arm.n_chambers))
    meas = cmd + rng.normal(0, 0.3, cmd.shape)
    meas[5, 2] = np.nan
    s = np.arange(n)
    args = (s, 1000 + s, 10**18 + s, cmd, meas, s % 2 == 0)
    whole, _ = Predictor(arm).encode(*args)
    one = Predictor(arm)
    rows = []
    for i in range(n):
        items, off = one.encode(*(a[i : i + 1] for a in args))
        assert off == [0, len(items)]
        rows += items
    assert rows == whole
    lay = Predictor(arm).state_layout
    states = lay.unpack(b"".join(d for t, d, _, _ in whole if t == "/prediction/state"))
    # measured every row, commanded (first) on the visual (even) rows
    assert len(states) == n + n // 2 and list(states["source"][:3]) == [2, 1, 1]
    unknown = topics.STATE_FLAGS["pressure_unknown"]
    assert not states["ok"][8] and states["flags"][8] == unknown  # row 5, measured
    assert np.isnan(states["tip_mm"][8]).all() and states["ok"][7]
    assert sum(t == "/prediction/tip" for t, *_ in whole) == n // 2  # the visual rows
    # the reason goes to the event topic when it changes: row 5 says it, row 6 is ok again
    events = [orjson.loads(d) for t, d, _, _ in whole if t == "/prediction/event"]
    said = [(e["sample"], e["details"]["source"], e["details"]["state"]) for e in events]
    assert (5, "measured", "unavailable") in said and (6, "measured", "ok") in said
    assert any(e["message"] == "measured prediction: pressures unknown" for e in events)
