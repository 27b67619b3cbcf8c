"""``replay --predict-only`` writes the bytes the per-message dict builders would write."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from armctl.analysis.logdata import load_run
from armctl.log import foxglove as fx
from armctl.log.reader import open_log
from armctl.log.writer import encode_message
from armctl.model import load_arm
from armctl.replay.predict_only import BatchPredictor, predict_only

sys.path.insert(0, str(Path(__file__).parent))
from _analysis_helpers import synthetic_log  # noqa: E402


def _reference(src: Path, arm, visual_every: int) -> list[tuple[str, int, bytes]]:
    """The prediction messages built one by one from dicts (the pre-template path)."""
    data, log = load_run(src, want_state=False, want_markers=False)
    pred = BatchPredictor(arm, visual_every)
    cb = pred.batch(data.command.values, data.command.sample, visual=False)
    mb = pred.batch(data.measured.values, data.measured.sample, visual=True)
    ci_of = {int(s): i for i, s in enumerate(data.command.sample)}
    mi_of = {int(s): i for i, s in enumerate(data.measured.sample)}
    out = []
    for _, wall, o in log.iter_messages(["/pressure/measured"]):
        s = int(o["sample"])
        ci, mi = ci_of[s], mi_of[s]
        t = int(data.command.t_mono_ns[ci])
        out.append(("/prediction/state", wall, pred.state(cb, ci, s, t, "commanded")))
        out.append(("/prediction/state", wall, pred.state(mb, mi, s, t, "measured")))
        out.append(("/prediction/commanded/tip", wall, pred.pose(cb, ci, wall)))
        if mb["ok"][mi]:
            out.append(("/prediction/tip", wall, pred.pose(mb, mi, wall)))
            bb = mb["backbone"][mi]
            if bb is not None:
                out.append(("/tf", wall, pred.tf(mb, mi, wall)))
                scene = fx.scene_update_line_strip(
                    wall, [], metadata={"source": "measured", "sample": str(s)}
                )
                scene["entities"][0]["lines"][0]["points"] = bb
                out.append(("/prediction/backbone", wall, scene))
    return [(tp, wall, encode_message(o)) for tp, wall, o in out]


def test_predict_only_bytes_equal_the_dict_builders(tmp_path: Path) -> None:
    src = tmp_path / "run.mcap"
    synthetic_log(src, n_samples=700, predictions=True, seed=5)
    arm = load_arm(None)
    out = tmp_path / "p.mcap"
    rep = predict_only(src, out, arm, source_sha256="x", batch=256, visual_rate_hz=50.0)
    assert rep["samples"] == 700
    topics = {
        "/prediction/state",
        "/prediction/tip",
        "/prediction/commanded/tip",
        "/tf",
        "/prediction/backbone",
    }
    got = [(m.topic, m.log_time_ns, m.data) for m in open_log(out).iter_raw(topics)]
    want = _reference(src, arm, visual_every=2)
    assert len(got) == len(want)
    # same log-time order; within one time the writer's order is the reference's order
    assert got == want
    assert rep["predictions_clipped"] > 0 or np.all(
        load_run(src)[0].measured.values <= arm.pressure_range_kpa()[1]
    )
