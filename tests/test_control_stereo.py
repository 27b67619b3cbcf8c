"""Closed loop on markers measured from camera frames: ``goto --tracker stereo`` and protocol
goto steps on the fake rig (fake cameras render the simulated true arm; a stereo file
calibrated from rendered board views at 800x600), a hidden tip, and the bad-input cases."""

from __future__ import annotations

import json

import numpy as np
import pytest
from _run_helpers import armctl, assert_safe_end, validate_all
from _vision_helpers import BOARD_IN_ARM, write_views

from armctl.control import goto
from armctl.errors import InputError
from armctl.log.topics import marker_names, markers_layout

W, H = 800, 600
CAMS = {"width": str(W), "height": str(H)}
TS = 1.0  # real time: the cameras and the stereo tracker run at wall-clock speed


@pytest.fixture(scope="module")
def stereo(tmp_path_factory):
    from armctl.cameras.fake import rig_camera
    from armctl.vision.board import BoardSpec, board_yaml

    tmp = tmp_path_factory.mktemp("stereo")
    spec = BoardSpec()
    (tmp / "board.yaml").write_text(board_yaml(spec))
    d0, d1 = write_views(tmp / "views", [rig_camera(i, 2, W, H) for i in range(2)], spec, 8, 2)
    r = armctl("stereo", "calibrate", "--board", "board.yaml", str(d0), str(d1), "-o",
               "stereo.yaml", "--arm-view", "zreg", f"--board-in-arm={BOARD_IN_ARM}", cwd=tmp)
    assert r.returncode == 0, r.stderr
    return tmp / "stereo.yaml"


def _true_arm():
    from armctl.sim.truearm import load_true_arm

    return load_true_arm()


def _stereo_goto(stereo, target, out, **kw):
    # 50 Hz: the loop's 2 kPa a sample is the rig's default slew limit (100 kPa/s); at 100 Hz
    # it would be held to 1 kPa a sample, the regulators' dead band (docs/control.md)
    return goto(target, out=out, tracker="stereo", stereo=stereo, cameras="fake",
                camera_opts=CAMS, time_scale=TS, rate_hz=50.0, install_signals=False, **kw)


def test_goto_with_the_stereo_tracker_converges(stereo, tmp_path):
    ta = _true_arm()
    target = ta.positions(np.array([40.0, 0, 0, 0, 50, 0]))[-1]  # where the tip marker is
    out = tmp_path / "g.mcap"
    res = _stereo_goto(stereo, target, out, tolerance_mm=0.5)
    d = res.to_dict()
    assert res.exit_code == 0, d["reason"]
    assert d["converged"] and d["final_error_mm"] <= 0.5 < d["open_loop_error_mm"]
    log, topics = assert_safe_end(out, 0)
    validate_all(out, stride_after=40)
    errs = [o for _, o in topics["/control/error"]]
    assert errs[-1]["decision"] == "converged" and errs[-1]["error_norm_mm"] <= 0.5
    assert [e["error_norm_mm"] for e in errs] == pytest.approx(d["errors_mm"])
    # the loop's markers are the stereo tracker's, measured from the frames
    markers = log.table("/markers/measured")
    assert len(markers) >= sum(e["markers_averaged"] for e in errs)
    assert markers_layout(log).strings["source"] == "stereo"
    assert log.metadata()["stereo_tracker"]["pairs_written"] == str(len(markers))
    assert log.metadata()["run"]["tracker"] == "tracker-stereo"
    # the tip really is there: the simulated true arm at the final measured pressures
    true_tip = ta.positions(np.asarray(d["measured_kpa"]))[-1]
    assert np.linalg.norm(true_tip - target) < 1.0
    assert np.linalg.norm(np.subtract(d["tip_mm"], true_tip)) < 0.6  # stereo vs truth


def test_a_tip_hidden_from_the_cameras_ends_in_the_safe_state(stereo, tmp_path):
    lossy = tmp_path / "lossy.yaml"
    lossy.write_text("tracker:\n  marker_offset_mm: [0, 0, 2.4]\n  lose_tip_after_s: 1.0\n")
    out = tmp_path / "lost.mcap"
    target = _true_arm().positions(np.array([20.0, 60, 0, 0, 70, 30]))[-1]
    res = _stereo_goto(stereo, target, out, true_arm=lossy)
    d = res.to_dict()
    assert res.exit_code == 1 and not d["ok"]
    assert "lost the tip" in d["reason"]
    log, topics = assert_safe_end(out, 1)
    i = marker_names(markers_layout(log)).index("tip")
    tip = log.table("/markers/measured")["position_mm"][:, 3 * i : 3 * i + 3]
    assert np.isfinite(tip[0]).all() and np.isnan(tip[-1]).all()  # seen, then not: never invented
    assert np.isnan(log.table("/markers/measured")["residual_px"][-1, i])


def test_protocol_goto_step_with_the_stereo_tracker(stereo, tmp_path):
    from armctl.runner import execute_protocol

    tip = _true_arm().positions(np.array([0, 40.0, 0, 30, 0, 0]))[-1]
    target = [round(float(v), 1) for v in tip]
    proto = tmp_path / "p.yaml"  # 50 Hz: 2 kPa a sample within the rig's 100 kPa/s
    proto.write_text(f"name: g\nrate_hz: 50\nsteps:\n  - kind: goto\n    tip_mm: {target}\n"
                     "    tolerance_mm: 0.5\n    timeout_s: 40\n  - kind: vent\n")
    out = tmp_path / "p.mcap"
    res = execute_protocol(proto, out=out, tracker="stereo", stereo=stereo, cameras="fake",
                           camera_opts=CAMS, time_scale=TS, install_signals=False)
    assert res.exit_code == 0, res.reason
    log, topics = assert_safe_end(out, 0)
    errs = [o for _, o in topics["/control/error"]]
    assert errs[-1]["decision"] == "converged" and errs[-1]["error_norm_mm"] <= 0.5
    assert markers_layout(log).strings["source"] == "stereo" and len(topics["/markers/measured"])


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        ([], "--tracker stereo needs --stereo"),
        (["--stereo", "{stereo}"], "--stereo needs cameras"),
        (["--camera-opt", "width=800"], "--cameras"),
    ],
)
def test_bad_stereo_input_is_exit_2_one_line(stereo, tmp_path, extra, message):
    out = tmp_path / "new.mcap"
    args = [a.format(stereo=stereo) for a in extra]
    r = armctl("goto", "0", "-30", "150", "--tracker", "stereo", *args, "--out", str(out),
               "--json")
    assert r.returncode == 2, r.stderr
    assert r.stderr.startswith("armctl: error:") and len(r.stderr.strip().splitlines()) == 1
    assert message in r.stderr and json.loads(r.stdout)["ok"] is False
    assert not out.exists()


@pytest.mark.parametrize(
    ("kw", "message"),
    [
        ({"camera_opts": {}}, "1600x1200"),  # the cameras' size is not the stereo file's
        ({"camera_opts": {**CAMS, "trigger": "free_run"}}, "software-triggered"),
        ({"stereo": "none.yaml"}, "none.yaml"),
        ({"tracker": "fake"}, "--tracker stereo"),  # cameras only for the stereo tracker
    ],
)
def test_a_stereo_goto_that_cannot_work_is_refused_before_anything_moves(
    stereo, tmp_path, kw, message
):
    opts = {"tracker": "stereo", "stereo": stereo, "cameras": "fake", "camera_opts": CAMS, **kw}
    with pytest.raises(InputError, match=message):
        goto([0, -30, 150], out=tmp_path / "x.mcap", **opts)
    assert not (tmp_path / "x.mcap").exists() and not (tmp_path / "x").exists()
