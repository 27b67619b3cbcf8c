"""`armctl run --cameras ...` and `armctl cameras` as a user runs them (subprocesses; the
refusals through the CLI in this process)."""

from __future__ import annotations

import json

from _run_helpers import ROOT, armctl_here

from tests._camera_helpers import check_frames_at_captures, read_mcap, run_armctl, write_protocol

EMU = {"PYLON_CAMEMU": "2"}


def _run(tmp_path, *extra, env=None, rate_hz=100, n_captures=3, here=False):
    """``armctl run`` of a capture protocol as a process (``here``: through the CLI in this
    process, for refusals)."""
    proto = write_protocol(tmp_path, n_captures=n_captures, hold_s=0.4, rate_hz=rate_hz)
    out = tmp_path / "run.mcap"
    args = ["run", str(proto), "--out", str(out), "--time-scale", "0.75", "--tracker", "none",
            "--json", *extra]  # fmt: skip
    if here:
        assert env is None
        return armctl_here(*args, cwd=ROOT), out
    return run_armctl(args, env=env), out


def _result(p) -> dict:
    lines = [ln for ln in p.stdout.splitlines() if ln.strip()]
    assert len(lines) == 1, p.stdout + p.stderr
    return json.loads(lines[0])


def test_run_with_fake_cameras(tmp_path):
    # 20 Hz: "a frame within one sample period of its capture" is then 50 ms, which a grab
    # thread woken late on a loaded 2-core machine still meets (10 ms at 100 Hz did not)
    p, out = _run(tmp_path, "--cameras", "fake", rate_hz=20)
    assert p.returncode == 0, p.stderr
    res = _result(p)
    period = int(1e9 / res["rate_hz"])
    got = check_frames_at_captures(out, ("left", "right"), period_ns=period)
    assert got["captures"] == res["captures"] == 3
    files = sorted((out.parent / "run" / "cameras").rglob("*.tiff"))
    assert len(files) == 6


def test_run_with_basler_emulation(tmp_path):
    p, out = _run(
        tmp_path, "--cameras", "basler", "--camera-opt", "image_format=png", env=EMU, rate_hz=50
    )
    assert p.returncode == 0, p.stderr
    res = _result(p)
    got = check_frames_at_captures(out, ("left", "right"), period_ns=int(1e9 / res["rate_hz"]))
    assert got["captures"] == 3
    serials = {o["serial"] for t, _, o in got["msgs"] if t.endswith("/frame")}
    assert serials == {"0815-0000", "0815-0001"}
    assert all(o["file"].endswith(".png") for t, _, o in got["msgs"] if t.endswith("/frame"))


def test_camera_loss_mid_run_exits_1_with_zero_command(tmp_path):
    p, out = _run(tmp_path, "--cameras", "fake", "--camera-opt", "right.fail_after_frames=1")
    assert p.returncode == 1, p.stderr
    res = _result(p)
    assert "camera right" in res["reason"]
    msgs, meta = read_mcap(out)
    assert [o for t, _, o in msgs if t == "/pressure/command"][-1]["kpa"] == [0.0] * 6
    assert meta["run_status"]["exit_code"] == "1"


def test_bad_camera_input_exits_2_and_nothing_moves(tmp_path):
    cfg = tmp_path / "cams.yaml"
    cfg.write_text("cameras:\n  - name: left\n    exposure_us: -5\n")
    # refused before anything opens: the CLI in this process (the runs above are processes)
    p, out = _run(tmp_path, "--cameras", "fake", "--camera-config", str(cfg), here=True)
    assert p.returncode == 2
    err = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert len(err) == 1 and f"{cfg}:3" in err[0] and "exposure_us" in err[0], p.stderr
    assert not out.exists()
    p, out = _run(tmp_path, "--cameras", "fake", "--camera-opt", "shutter=3", here=True)
    assert p.returncode == 2 and "--camera-opt shutter" in p.stderr
    assert not out.exists()


def test_cameras_command(tmp_path):
    p = run_armctl(["cameras", "--backend", "basler", "--json"], env=EMU)
    assert p.returncode == 0, p.stderr
    obj = json.loads(p.stdout)
    assert obj["ok"] and obj["count"] == 2
    assert [c["serial"] for c in obj["cameras"]] == ["0815-0000", "0815-0001"]
    assert obj["backends"]["basler"] == {"available": True, "error": None, "count": 2}
    p = run_armctl(["cameras", "--json"], env=EMU)
    obj = json.loads(p.stdout)
    assert {c["backend"] for c in obj["cameras"]} == {"fake", "basler"} and obj["count"] == 4
    p = run_armctl(["cameras", "--backend", "webcam", "--json"])
    assert p.returncode == 2 and json.loads(p.stdout)["ok"] is False
