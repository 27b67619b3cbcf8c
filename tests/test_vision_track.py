"""Markers from frames: end to end on the fake rig (run -> track -> analyze), robustness."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from _pty_helpers import on_a_terminal
from _run_helpers import armctl, armctl_here
from _vision_helpers import BOARD_IN_ARM, write_views

from armctl.cameras.fake import rig_camera
from armctl.errors import InputError
from armctl.log.topics import marker_names, markers, markers_layout
from armctl.vision.blobs import detect_blobs
from armctl.vision.board import BoardSpec, board_yaml
from armctl.vision.render import Style, render_markers
from armctl.vision.track import MarkerTracker
from armctl.vision.triangulate import Stereo

W, H = 800, 600
ROOT = Path(__file__).resolve().parents[1]




@pytest.fixture(scope="module")
def run(tmp_path_factory) -> dict:
    from armctl.runner.execute import execute_protocol

    tmp = tmp_path_factory.mktemp("track")
    cams = [rig_camera(i, 2, W, H) for i in range(2)]
    spec = BoardSpec()
    (tmp / "board.yaml").write_text(board_yaml(spec))
    d0, d1 = write_views(tmp / "views", cams, spec, 8, seed=2)
    r = armctl(
        "stereo", "calibrate", "--board", "board.yaml", str(d0), str(d1), "-o", "stereo.yaml",
        "--arm-view", "zreg", f"--board-in-arm={BOARD_IN_ARM}", cwd=tmp,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    proto = tmp / "s.yaml"
    text = (ROOT / "protocols" / "s-motion.yaml").read_text()
    proto.write_text(text.replace("repetitions: 5", "repetitions: 1"))
    res = execute_protocol(
        proto,
        out=tmp / "run.mcap",
        time_scale=0.1,  # faster, and the arm still moves inside the analysis windows
        tracker="fake",
        cameras="fake",
        camera_opts={"width": str(W), "height": str(H), "image_format": "png"},
        install_signals=False,
    )
    assert res.exit_code == 0, res.reason
    return {"tmp": tmp, "cams": cams}


def test_run_track_analyze_matches_the_fake_tracker(run) -> None:
    from armctl.analysis.analyze import analyze_log
    from armctl.log.reader import open_log

    tmp = run["tmp"]
    r = armctl("track", "run.mcap", "--stereo", "stereo.yaml", "-o", "t.mcap", "--json", cwd=tmp)
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    doc = (ROOT / "docs" / "json.md").read_text()
    row = next(ln for ln in doc.splitlines() if ln.startswith("| `track` |"))
    assert set(res) == {k.strip() for k in row.split("|")[2].strip(" `").split(",")}
    assert res["pairs"] == 5 and res["tracked"] == 5 and res["missing_files"] == 0
    assert res["seen"] == {"base": 5, "s1_end": 5, "tip": 5}
    log = open_log(tmp / "t.mcap")
    lay = markers_layout(log)
    assert lay is not None and lay.strings["source"] == "stereo"
    assert marker_names(lay) == ["base", "s1_end", "tip"]
    msgs = log.table("/markers/measured")
    assert len(msgs) == 5
    # against the truth: the simulated true arm at the measured pressures the fake cameras
    # drew for each capture (the latest known then; the run's "fake_scene" metadata says which)
    from armctl.sim.truearm import load_true_arm

    true_arm = load_true_arm()
    kpa = {o["sample"]: o["kpa"] for _, o in log.messages("/pressure/measured")}
    drawn = json.loads(log.metadata()["fake_scene"]["drawn_sample_by_trigger"])
    trig = {o["sample"]: o["trigger_id"] for _, o in log.messages("/camera/trigger")}
    truth_sample = {s: drawn[str(t)] for s, t in trig.items()}
    assert ((msgs["residual_px"] >= 0) & (msgs["residual_px"] < 0.5)).all()  # all seen
    for m in msgs:
        got = m["position_mm"].reshape(-1, 3)
        truth_kpa = np.array(kpa[int(truth_sample[int(m["sample"])])])
        truth = np.vstack([np.zeros(3), true_arm.positions(truth_kpa)])
        assert np.linalg.norm(got - truth, axis=1).max() < 1.0
    # Fig. 6 from the stereo markers = Fig. 6 from the true markers of the same instants
    # (a copy of the log whose /markers/measured is the noiseless truth), within the stereo
    # error; the fake tracker's table (noise 0.4 mm per axis, averaged over each still
    # window while the cameras see the capture's instant) agrees more loosely
    from armctl.analysis.logdata import load_run
    from armctl.analysis.markers import replace_markers

    data, src = load_run(tmp / "run.mcap", want_state=False, want_markers=False)
    off = int(np.median(data.command.log_time_ns - data.command.t_mono_ns))
    truth_msgs = []
    truth_lay = markers(["base", "s1_end", "tip"], "truth")
    for m in msgs:
        kpa_m = np.array(kpa[truth_sample[int(m["sample"])]])
        pos = np.vstack([np.zeros(3), true_arm.positions(kpa_m)])
        rec = truth_lay.pack(sample=m["sample"], t_mono_ns=m["t_mono_ns"], position_mm=pos.ravel())
        truth_msgs.append((int(m["t_mono_ns"]) + off, rec))
    replace_markers(
        src, data, tmp / "truth.mcap", truth_msgs, truth_lay, tracker_meta={"tracker": "truth"},
        attachments=[], record=("truth", {}), what="test",
    )  # fmt: skip
    truth_t = {lv["level_kpa"]: lv for lv in analyze_log(tmp / "truth.mcap")["groups"]}
    fake = {lv["level_kpa"]: lv for lv in analyze_log(tmp / "run.mcap")["groups"]}
    stereo = {lv["level_kpa"]: lv for lv in analyze_log(tmp / "t.mcap")["groups"]}
    assert set(fake) == set(stereo) == set(truth_t) == {40.0, 50.0, 60.0, 70.0, 80.0}
    for k in fake:
        assert abs(truth_t[k]["mean_mm"] - stereo[k]["mean_mm"]) < 0.5, k
        assert abs(fake[k]["mean_mm"] - stereo[k]["mean_mm"]) < 4.0, k
    assert stereo[80.0]["mean_mm"] > 5 * stereo[50.0]["mean_mm"]  # the paper's 80 kPa jump
    # an existing output is refused (the CLI in this process)
    r = armctl_here("track", "run.mcap", "--stereo", "stereo.yaml", "-o", "t.mcap", cwd=tmp)
    assert r.returncode == 2 and "--force" in r.stderr


def test_missing_frames_are_named_skipped_counted(run, tmp_path) -> None:
    import shutil

    tmp = run["tmp"]
    shutil.copy(tmp / "run.mcap", tmp_path / "run.mcap")
    shutil.copytree(tmp / "run", tmp_path / "run")
    gone = sorted((tmp_path / "run" / "cameras" / "right").iterdir())[1]
    gone.unlink()
    r = armctl("track", "run.mcap", "--stereo", str(tmp / "stereo.yaml"), "--json", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    assert res["missing_files"] == 1 and gone.name in res["missing"][0]
    assert res["incomplete_pairs"] == 1 and res["tracked"] == 4
    assert (tmp_path / "run-tracked.mcap").exists()


def test_track_reports_progress_per_pair_and_q_is_accepted(run, tmp_path) -> None:
    from armctl.vision.track import track_log

    tmp = run["tmp"]
    calls: list[tuple[int, int]] = []
    res = track_log(tmp / "run.mcap", tmp / "stereo.yaml", tmp_path / "p.mcap",
                    progress=lambda done, total: calls.append((done, total)))  # fmt: skip
    n = res["pairs"]
    assert n > 0 and calls == [(k, n) for k in range(1, n + 1)]
    # on a terminal: the count of frame pairs on stderr; -q/--quiet: nothing there
    args = ("track", str(tmp / "run.mcap"), "--stereo", str(tmp / "stereo.yaml"), "--json")
    code, out, term = on_a_terminal(*args, "-o", "bar.mcap", cwd=tmp_path)
    assert code == 0 and json.loads(out)["tracked"] == res["tracked"]
    assert f"{n}/{n}" in term and "frame pairs" in term
    for flag in ("-q", "--quiet"):
        code, out, term = on_a_terminal(*args, "-o", f"q{flag}.mcap", flag, cwd=tmp_path)
        assert code == 0 and json.loads(out)["tracked"] == res["tracked"]
        assert "frame pairs" not in term and (tmp_path / f"q{flag}.mcap").exists()


def test_stereo_file_for_other_cameras_is_refused(run, tmp_path) -> None:
    tmp = run["tmp"]
    text = (tmp / "stereo.yaml").read_text().replace("serial: ''", "serial: X-1", 1)
    text = text.replace("serial: ''", "serial: X-2", 1)
    (tmp_path / "other.yaml").write_text(text)
    r = armctl_here(
        "track", str(tmp / "run.mcap"), "--stereo", "other.yaml", "-o", "o.mcap", cwd=tmp_path
    )
    assert r.returncode == 2 and "made for cameras X-1, X-2" in r.stderr
    assert r.stderr.count("\n") == 1 and not (tmp_path / "o.mcap").exists()


def _scene():
    cams = [rig_camera(i, 2, W, H) for i in range(2)]
    pts = np.array([[0.0, 0.0, 0.0], [0.0, -18.0, 87.0], [0.0, -18.0, 192.0]])
    return cams, pts, Stereo.from_models(*cams)


def test_rendered_markers_are_measured_within_target() -> None:
    cams, pts, st = _scene()
    errs = []
    for k in range(6):
        p = pts + [3.0 * k, -2.0 * k, 0]
        p[0] = 0
        imgs = [
            render_markers(c, p, index=k, rng=np.random.default_rng([k, i]))
            for i, c in enumerate(cams)
        ]
        r = MarkerTracker(st).process(*imgs)
        errs.append(np.linalg.norm(r.position_mm - p, axis=1))
    e = np.concatenate(errs)
    assert np.isfinite(e).all() and e.mean() < 0.3 and e.max() < 0.6


def test_occluded_marker_and_marker_missing_in_one_camera() -> None:
    cams, pts, st = _scene()
    imgs = [render_markers(c, pts, rng=np.random.default_rng(i)) for i, c in enumerate(cams)]
    tr = MarkerTracker(st)
    full = tr.process(*imgs)
    assert np.isfinite(full.position_mm).all()
    # the tip missing in camera 1 only: not seen, never invented; the others still named
    one = render_markers(cams[1], pts[:2], rng=np.random.default_rng(5))
    r = tr.process(imgs[0], one)
    assert np.isnan(r.position_mm[2]).all() and np.isfinite(r.position_mm[:2]).all()
    assert np.linalg.norm(r.position_mm[1] - pts[1]) < 0.5
    # s1_end occluded in both cameras (continuity names the tip)
    both = [render_markers(c, pts[[0, 2]], rng=np.random.default_rng(9)) for c in cams]
    r = tr.process(*both)
    assert np.isnan(r.position_mm[1]).all()
    assert np.linalg.norm(r.position_mm[2] - pts[2]) < 0.5


def test_blurred_frame_still_measured_and_blank_frame_not_seen() -> None:
    cams, pts, st = _scene()
    blur = Style(blur_px=2.5, noise=3.0)
    imgs = [
        render_markers(c, pts, style=blur, rng=np.random.default_rng(i)) for i, c in enumerate(cams)
    ]
    r = MarkerTracker(st).process(*imgs)
    assert np.linalg.norm(r.position_mm - pts, axis=1).max() < 1.0
    blank = [render_markers(c, np.zeros((0, 3)), rng=np.random.default_rng(3)) for c in cams]
    assert len(detect_blobs(blank[0]).px) == 0
    r = MarkerTracker(st).process(*blank)
    assert np.isnan(r.position_mm).all() and np.isnan(r.residual_px).all()


def test_foxglove_topics_are_valid_and_the_layout_shows_them(run) -> None:
    import jsonschema

    from armctl.log.reader import open_log
    from armctl.log.schemas import SCHEMAS

    tmp = run["tmp"]
    out = tmp / "t.mcap"
    if not out.exists():
        r = armctl("track", "run.mcap", "--stereo", "stereo.yaml", "-o", "t.mcap", cwd=tmp)
        assert r.returncode == 0
    log = open_log(out)
    topics = log.topics()
    for tp in ("/markers/scene", "/camera/left/annotations", "/camera/right/annotations"):
        msgs = log.messages(tp)
        assert len(msgs) == 5, tp
        for _, o in msgs:
            jsonschema.validate(o, SCHEMAS[topics[tp].schema_name])
    ann = log.messages("/camera/left/annotations")[0][1]
    assert [t["text"] for t in ann["texts"]] == ["base", "s1_end", "tip"]
    # annotations are drawn over the previews (1/8 of the frame by default)
    assert all(0 <= c["position"]["x"] < W / 8 for c in ann["circles"])
    layout = json.loads((ROOT / "docs" / "foxglove" / "armctl-layout.json").read_text())

    def panels(node):  # noqa: ANN001
        return [node] if isinstance(node, str) else panels(node["first"]) + panels(node["second"])

    assert set(panels(layout["layout"])) == set(layout["configById"])
    used = set()
    for cfg in layout["configById"].values():
        used |= {t for t, v in cfg.get("topics", {}).items() if v["visible"]}
        im = cfg.get("imageMode", {})
        used |= {im["imageTopic"], *im["annotations"]} if "imageTopic" in im else set()
        used |= {p["value"].split(".")[0].split("{")[0] for p in cfg.get("paths", [])}  # {filter}
    assert used <= set(topics), used - set(topics)


def test_live_stereo_tracker_during_a_run(run, tmp_path) -> None:
    from armctl.errors import InputError
    from armctl.log.reader import open_log
    from armctl.runner.execute import execute_protocol

    tmp = run["tmp"]
    opts = {"width": str(W), "height": str(H), "image_format": "png"}
    res = execute_protocol(
        tmp / "s.yaml",
        out=tmp_path / "live.mcap",
        time_scale=0.02,
        tracker="stereo",
        stereo=tmp / "stereo.yaml",
        cameras="fake",
        camera_opts=opts,
        install_signals=False,
    )
    assert res.exit_code == 0, res.reason
    log = open_log(tmp_path / "live.mcap")
    assert markers_layout(log).strings["source"] == "stereo"
    msgs = log.table("/markers/measured")
    assert len(msgs) == 5 and np.isfinite(msgs["position_mm"]).all()  # every marker seen
    cal = log.messages("/camera/right/calibration")
    assert len(cal) == 1 and abs(cal[0][1]["P"][3] / cal[0][1]["K"][0] + 48) < 1.0  # -B
    assert log.metadata()["stereo_tracker"]["pairs_written"] == "5"
    with pytest.raises(InputError, match="needs --stereo"):
        execute_protocol(tmp / "s.yaml", out=tmp_path / "x.mcap", tracker="stereo", cameras="fake")
    with pytest.raises(InputError, match="1600x1200"):
        execute_protocol(
            tmp / "s.yaml", out=tmp_path / "y.mcap", tracker="stereo",
            stereo=tmp / "stereo.yaml", cameras="fake",
        )  # fmt: skip
    assert not (tmp_path / "x.mcap").exists() and not (tmp_path / "y.mcap").exists()


def test_coloured_markers_are_found_by_colour() -> None:
    from armctl.vision.blobs import MarkerFile

    cams, pts, st = _scene()
    red = Style(marker_rgb=(210, 40, 30))
    imgs = [
        render_markers(c, pts, style=red, color=True, rng=np.random.default_rng(i))
        for i, c in enumerate(cams)
    ]
    assert imgs[0].ndim == 3
    r = MarkerTracker(st, MarkerFile(color=(210, 40, 30))).process(*imgs)
    assert np.linalg.norm(r.position_mm - pts, axis=1).max() < 0.5
    # looking for another colour finds nothing: not seen, never invented
    r = MarkerTracker(st, MarkerFile(color=(30, 200, 40))).process(*imgs)
    assert np.isnan(r.position_mm).all()


def test_calibrate_from_a_run_log_without_board_views_names_the_count(run) -> None:
    tmp = run["tmp"]
    r = armctl_here(
        "stereo", "calibrate", "--board", "board.yaml", "run.mcap", "-o", "s2.yaml", cwd=tmp
    )
    assert r.returncode == 2 and "0 of 5" in r.stderr and r.stderr.count("\n") == 1
    assert not (tmp / "s2.yaml").exists()


def test_fake_cameras_film_the_board_and_a_run_log_calibrates(run, tmp_path) -> None:
    from armctl.runner.execute import execute_protocol
    from armctl.vision.stereo_file import load_stereo

    tmp = run["tmp"]
    opts = {"width": str(W), "height": str(H), "image_format": "png"}
    opts |= {"board": str(tmp / "board.yaml"), "board_views": "4"}
    # a loaded 2-core machine may render and encode a frame pair seconds after its trigger:
    # wait for every triggered frame (the default 0.5 s end-of-run grace and 2 s trigger
    # timeout lost views, "3 of 3"); the run still ends as soon as the last pair is in
    opts |= {"stop_grace_s": "20", "trigger_timeout_s": "20"}
    res = execute_protocol(
        tmp / "s.yaml",
        out=tmp_path / "boards.mcap",
        time_scale=0.02,
        tracker="none",
        cameras="fake",
        camera_opts=opts,
        install_signals=False,
    )
    assert res.exit_code == 0, res.reason
    r = armctl(
        "stereo", "calibrate", "--board", str(tmp / "board.yaml"), "boards.mcap",
        "-o", "s.yaml", "--arm-view", "4", f"--board-in-arm={BOARD_IN_ARM}", "--json",
        cwd=tmp_path,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert len(out["views"]) == 5 and out["rms_px"] < 0.1
    sf = load_stereo(tmp_path / "s.yaml")
    assert [c.name for c in sf.cameras] == ["left", "right"]
    assert [c.serial for c in sf.cameras] == ["FAKE-0000", "FAKE-0001"]  # from the log
    assert abs(sf.baseline_mm - 48.0) < 0.5
    c0 = sf.arm_transform()[:3, 3]  # camera 0's centre in the arm frame
    assert np.linalg.norm(c0 - run["cams"][0].center_mm) < 2.0
    # a board file that does not exist is refused before the run starts
    bad = {**opts, "board": str(tmp_path / "nope.yaml")}
    with pytest.raises(InputError, match="nope.yaml"):
        execute_protocol(tmp / "s.yaml", out=tmp_path / "b2.mcap", cameras="fake", camera_opts=bad)
    assert not (tmp_path / "b2.mcap").exists()
