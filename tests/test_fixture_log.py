"""A log written by armctl 0.1.0 before issue 11 (tests/fixtures/small_sweep.mcap: json
module encoding, one chunk for all topics) still replays, analyses and re-predicts."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
from _float_helpers import OTHER_KERNELS, assert_close
from _run_helpers import armctl

from armctl.analysis.logdata import load_run
from armctl.log import topics as lt
from armctl.log.reader import open_log
from armctl.predict.messages import RESOLUTION

FIX = Path(__file__).parent / "fixtures"
LOG = FIX / "small_sweep.mcap"


def test_the_old_log_analyses_as_it_did() -> None:
    r = armctl("analyze", str(LOG), "--json")
    assert r.returncode == 0, r.stderr
    got = json.loads(r.stdout)
    want = json.loads((FIX / "small_sweep.analyze.json").read_text())  # 0.1.0's own output
    # the report has grown since (groups; the tip fields renamed for stereo markers): every
    # number 0.1.0 reported is unchanged, to rounding (computed through numpy, whose kernels
    # differ from CPU to CPU: 0.1.0 wrote 2.0752820380467853, another x86-64 computes
    # 2.075282038046785)
    renamed = {"predicted_tip_mm": "predicted_mm", "measured_tip_mm": "measured_mm"}
    assert len(got["trials"]) == len(want["trials"]) == want["n_trials"] == 4
    for g, w in zip(got["trials"], want["trials"], strict=True):
        assert_close({k: g[renamed.get(k, k)] for k in w}, w)
    assert_close(got["overall"], want["overall"])


@pytest.fixture(scope="module")
def analysed_here() -> dict:
    r = armctl("analyze", str(LOG), "--json")
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


@pytest.mark.parametrize("kernels", sorted(OTHER_KERNELS))
def test_the_old_log_analyses_the_same_with_other_cpus_kernels(analysed_here, kernels) -> None:
    """numpy's (and OpenBLAS's) kernels of other x86-64 CPUs give the same report to
    rounding; exactly, they need not: the fourth trial's error_mm, 2.0752820380467853 when
    0.1.0 wrote the fixture, came out as 2.075282038046785 on another machine."""
    env = {**os.environ, **OTHER_KERNELS[kernels]}
    other = armctl("analyze", str(LOG), "--json", env=env)
    assert other.returncode == 0, other.stderr
    a, b = dict(analysed_here), json.loads(other.stdout)
    for rep in (a, b):
        rep.pop("elapsed_s")
    assert a["n_trials"] == 4 and a["overall"]["mean_mm"] > 0
    assert_close(b, a)


def test_the_old_log_replays(tmp_path: Path) -> None:
    out = tmp_path / "replay.mcap"
    r = armctl("replay", str(LOG), "--out", str(out), "--json")
    assert r.returncode == 0, r.stderr
    old, _ = load_run(LOG)
    new, _ = load_run(out)
    # every replayed sample commands the recorded pressures (a loaded machine may miss one)
    assert len(new.command) > len(old.command) // 2
    assert np.array_equal(new.command.values, old.command.values[new.command.sample])
    assert [s["label"] for s in new.steps] == [s["label"] for s in old.steps]


def test_the_old_log_re_predicts_to_its_own_predictions(tmp_path: Path) -> None:
    log = open_log(LOG)
    att = next(a for a in log.attachments() if a.name.startswith("arm/"))
    arm = tmp_path / "arm.yaml"
    arm.write_bytes(att.data)
    out = tmp_path / "pred.mcap"
    r = armctl(
        "replay", str(LOG), "--predict-only", "--arm", str(arm), "--out", str(out), "--json",
        "--visual-rate", "50",  # the fixture's /tf rate (runs write 10 Hz since)
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    topics = ["/prediction/state", "/prediction/tip", "/prediction/commanded/tip", "/tf"]
    old = {t: [o for _, _, o in log.iter_messages([t])] for t in topics}
    new = {t: [o for _, _, o in open_log(out).iter_messages([t])] for t in topics}
    assert len(new["/tf"]) == len(old["/tf"]) > 40
    # format 1 (JSON) and format 2 (CDR) give the same columns through Log.table; the tips and
    # the commanded states are written on the visual samples only since issue 20
    clipped = lt.STATE_FLAGS["clipped"]
    assert np.count_nonzero(log.table("/prediction/state")["flags"] == clipped) == 4
    for t in ("/prediction/state", "/prediction/tip", "/prediction/commanded/tip"):
        a, b = log.table(t), open_log(out).table(t)
        if t.endswith("state"):
            assert np.count_nonzero(b["source"] == lt.SOURCE["measured"]) == len(a) // 2
            kept = set(zip(b["sample"].tolist(), b["source"].tolist(), strict=True))
            a = a[[k in kept for k in zip(a["sample"].tolist(), a["source"].tolist(), strict=True)]]
        else:
            assert set(b["log_time_ns"].tolist()) == set(new_visual := [
                int(o["transforms"][0]["timestamp"]["sec"]) * 10**9
                + int(o["transforms"][0]["timestamp"]["nsec"]) for o in new["/tf"]
            ])  # fmt: skip
            a = a[np.isin(a["log_time_ns"], new_visual)]
        assert a.dtype == b.dtype and len(a) == len(b) > 40, t
        step = RESOLUTION["mm" if t.endswith("state") else "m"] / 2
        for name in a.dtype.names:
            if a[name].dtype.kind == "f":
                # written at 0.1 um since (RESOLUTION): within half a step of the old doubles
                np.testing.assert_allclose(b[name], a[name], rtol=0, atol=step, err_msg=name)
            elif name == "flags":
                # the old log noted -0.6 kPa readings as clips; a vented chamber's noise is
                # not one since (VENTED_NOISE_KPA): four states, nothing else differs
                assert (a[name][a[name] != 0] == clipped).all() and not b[name].any()
            else:
                assert np.array_equal(a[name], b[name]), (t, name)
    for a, b in zip(old["/tf"], new["/tf"], strict=True):
        ta, tb = a["transforms"][-1]["translation"], b["transforms"][-1]["translation"]
        np.testing.assert_allclose(
            [tb[k] for k in "xyz"], [ta[k] for k in "xyz"], rtol=0, atol=RESOLUTION["tf_m"] / 2
        )
