"""Stereo calibration on rendered board views whose truth is known (reduced resolution).
The calibration, one check and the board PNGs run as `armctl` processes; the other checks
and the refusals through the CLI's main() in pytest's process (armctl_here: no Python and
OpenCV start-up each)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from _run_helpers import armctl, armctl_here
from _vision_helpers import BOARD_IN_ARM, write_views

from armctl.cameras.fake import rig_camera
from armctl.vision.board import BoardSpec, board_yaml
from armctl.vision.camera import relative_pose
from armctl.vision.stereo_file import load_stereo

W, H = 800, 600


@pytest.fixture(scope="module")
def bench(tmp_path_factory) -> dict:
    tmp = tmp_path_factory.mktemp("stereo")
    cams = [rig_camera(i, 2, W, H) for i in range(2)]
    spec = BoardSpec()
    (tmp / "board.yaml").write_text(board_yaml(spec))
    d0, d1 = write_views(tmp / "views", cams, spec, 9, seed=1)
    h0, h1 = write_views(tmp / "held", cams, spec, 3, seed=7, registration=False)
    r = armctl(
        "stereo", "calibrate", "--board", "board.yaml", str(d0), str(d1), "-o", "stereo.yaml",
        "--arm-view", "zreg", f"--board-in-arm={BOARD_IN_ARM}", "--plot", "res.png", "--json",
        cwd=tmp,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    return {"tmp": tmp, "cams": cams, "res": json.loads(r.stdout), "held": (h0, h1)}


def test_calibration_recovers_focal_lengths_baseline_and_distortion(bench) -> None:
    sf = load_stereo(bench["tmp"] / "stereo.yaml")
    cams = bench["cams"]
    for cal, truth in zip(sf.cameras, cams, strict=True):
        K = np.array(cal.K).reshape(3, 3)
        assert abs(K[0, 0] / truth.K[0, 0] - 1) < 0.005
        assert abs(K[1, 1] / truth.K[1, 1] - 1) < 0.005
        # distortion: the recovered model moves pixels where the true one does (< 0.5 px
        # over the inner 70 % of the image, where the true one moves them by up to ~3 px),
        # and k1 has the true sign and size
        est = truth.__class__(W, H, K, np.array(cal.D))
        xs, ys = np.meshgrid(np.linspace(0.15 * W, 0.85 * W, 9), np.linspace(0.15 * H, 0.85 * H, 7))
        rays = np.c_[(xs.ravel() - K[0, 2]) / K[0, 0], (ys.ravel() - K[1, 2]) / K[1, 1]]
        pts = np.c_[rays * 500, np.full(len(rays), 500.0)]
        ideal = pts[:, :2] / 500 * [K[0, 0], K[1, 1]] + [K[0, 2], K[1, 2]]
        d_est = est.project(pts) - ideal
        tr = truth.__class__(W, H, K, truth.dist)
        d_true = tr.project(pts) - ideal
        assert np.abs(d_est - d_true).max() < 0.5
        assert abs(cal.D[0] - truth.dist[0]) < 0.02
    _, T = relative_pose(*cams)
    assert abs(sf.baseline_mm / np.linalg.norm(T) - 1) < 0.005
    assert abs(sf.baseline_mm - 48.0) < 0.24
    assert sf.rms_px is not None and sf.rms_px < 0.1  # target 0.2 px
    assert (bench["tmp"] / "res.png").stat().st_size > 1000
    # registration: the arm frame is where the rig really is (camera 0's centre)
    T_arm = sf.arm_transform()
    c0 = T_arm[:3, 3]
    assert np.linalg.norm(c0 - cams[0].center_mm) < 1.5


def test_check_table_i_beats_the_paper(bench) -> None:
    h0, h1 = bench["held"]
    r = armctl(
        "stereo", "check", "--stereo", "stereo.yaml", str(h0), str(h1), "--json", cwd=bench["tmp"]
    )
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    assert res["ok"] and res["n_pairs"] > 100
    assert res["mean_mm"] < 0.15 and res["max_mm"] < 0.6  # Table I: 0.64, 1.16
    assert res["min_mm"] <= res["mean_mm"] <= res["max_mm"]


def test_bad_inputs_exit_2_with_one_line(bench, tmp_path) -> None:
    import cv2

    tmp = bench["tmp"]
    d0, d1 = tmp / "views" / "cam0", tmp / "views" / "cam1"
    # an existing output without --force
    r = armctl_here(
        "stereo",
        "calibrate",
        "--board",
        "board.yaml",
        str(d0),
        str(d1),
        "-o",
        "stereo.yaml",
        cwd=tmp,
    )
    assert r.returncode == 2 and "already exists" in r.stderr and r.stderr.count("\n") == 1
    # different image sizes
    odd = tmp_path / "odd"
    odd.mkdir()
    for i, f in enumerate(sorted(d1.iterdir())):
        img = cv2.imread(str(f), 0)
        cv2.imwrite(str(odd / f.name), img if i else cv2.resize(img, (640, 480)))
    r = armctl_here(
        "stereo",
        "calibrate",
        "--board",
        str(tmp / "board.yaml"),
        str(d0),
        str(odd),
        "-o",
        "s.yaml",
        cwd=tmp_path,
    )
    assert r.returncode == 2 and "one size" in r.stderr and r.stderr.count("\n") == 1
    # a board file that does not match the images
    (tmp_path / "other.yaml").write_text(
        board_yaml(BoardSpec(columns=5, rows=4, dictionary="DICT_4X4_50"))
    )
    r = armctl_here(
        "stereo",
        "calibrate",
        "--board",
        "other.yaml",
        str(d0),
        str(d1),
        "-o",
        "s.yaml",
        cwd=tmp_path,
    )
    assert r.returncode == 2 and "does the board file match" in r.stderr
    # too few views: the count is named
    few0, few1 = tmp_path / "f0", tmp_path / "f1"
    few0.mkdir()
    few1.mkdir()
    for f in sorted(d0.iterdir())[:2]:
        (few0 / f.name).write_bytes(f.read_bytes())
        (few1 / f.name).write_bytes((d1 / f.name).read_bytes())
    r = armctl_here(
        "stereo",
        "calibrate",
        "--board",
        str(tmp / "board.yaml"),
        str(few0),
        str(few1),
        "-o",
        "s.yaml",
        "--json",
        cwd=tmp_path,
    )
    assert r.returncode == 2 and "2 of 2" in r.stderr and json.loads(r.stdout)["ok"] is False
    assert not (tmp_path / "s.yaml").exists()


def test_board_command_writes_png_and_yaml(tmp_path) -> None:
    r = armctl_here(
        "stereo", "board", "-o", "b.png", "--squares", "6x4", "--dpi", "100", "--json", cwd=tmp_path
    )
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    assert res["board"]["columns"] == 6 and res["board"]["rows"] == 4
    assert (tmp_path / "b.yaml").exists() and (tmp_path / "b.png").stat().st_size > 1000
    r = armctl_here("stereo", "board", "-o", "b.png", cwd=tmp_path)
    assert r.returncode == 2 and "--force" in r.stderr
    r = armctl_here("stereo", "board", "-o", "c.png", "--squares", "7by5", cwd=tmp_path)
    assert r.returncode == 2 and "--squares" in r.stderr
    # a marker too small to print (OpenCV's assertion, a traceback before): one line
    for small in (["--marker-mm", "1e-300"], ["--marker-mm", "0.5", "--square-mm", "1"]):
        r = armctl_here("stereo", "board", "-o", "d.png", *small, cwd=tmp_path)
        assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
        assert "needs at least 14 px" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "d.png").exists()


@pytest.mark.parametrize("dpi", [100, 300])
def test_board_png_prints_true_to_size(tmp_path, dpi) -> None:
    """The PNG's pHYs chunk (read by Pillow, an independent reader) holds the dpi, and at
    that dpi the drawn squares are square_mm wide (measured from the detected corners)."""
    from PIL import Image

    from armctl.vision.board import detect_board, load_board
    from armctl.vision.png_dpi import read_dpi
    from armctl.vision.sources import load_image

    r = armctl("stereo", "board", "-o", "b.png", "--square-mm", "25", "--marker-mm", "18",
               "--dpi", str(dpi), cwd=tmp_path)  # fmt: skip
    assert r.returncode == 0, r.stderr
    png = (tmp_path / "b.png").read_bytes()
    with Image.open(tmp_path / "b.png") as im:
        pil_dpi = im.info["dpi"]
    ours = read_dpi(png)
    assert ours is not None
    for got in (*pil_dpi, *ours):
        assert abs(got - dpi) < 0.01
    spec = load_board(tmp_path / "b.yaml")
    ids, px, _ = detect_board(spec, load_image(tmp_path / "b.png"))
    assert len(ids) == spec.n_corners
    pos = dict(zip(ids.tolist(), px, strict=True))
    cols = spec.columns - 1
    steps = [np.linalg.norm(pos[i + 1] - pos[i]) for i in pos if (i + 1) % cols and i + 1 in pos]
    steps += [np.linalg.norm(pos[i + cols] - pos[i]) for i in pos if i + cols in pos]
    square_px = 25.0 * pil_dpi[0] / 25.4
    assert abs(float(np.median(steps)) - square_px) < 1.0
    # the whole board spans columns x square_mm at that dpi, within a pixel
    span = pos[cols - 1][0] - pos[0][0]
    assert abs(span - (cols - 1) * square_px) < 1.0


def test_png_dpi_rewrites_an_existing_phys_chunk() -> None:
    import cv2

    from armctl.vision.png_dpi import read_dpi, with_dpi

    ok, buf = cv2.imencode(".png", np.zeros((4, 6), np.uint8))
    png = buf.tobytes()
    assert read_dpi(png) is None  # OpenCV writes none
    twice = with_dpi(with_dpi(png, 72), 600)
    assert twice.count(b"pHYs") == 1
    dpi = read_dpi(twice)
    assert dpi is not None and abs(dpi[0] - 600) < 0.02
    back = cv2.imdecode(np.frombuffer(twice, np.uint8), cv2.IMREAD_UNCHANGED)
    assert back.shape == (4, 6) and not back.any()
    with pytest.raises(ValueError):
        with_dpi(b"GIF89a", 300)


def test_check_on_the_calibration_views_warns_not_held_out(bench, tmp_path) -> None:
    tmp = bench["tmp"]
    d0, d1 = tmp / "views" / "cam0", tmp / "views" / "cam1"
    r = armctl_here(
        "stereo", "check", "--stereo", "stereo.yaml", str(d0), str(d1), "--json", cwd=tmp
    )
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    n_own = len(list(d0.iterdir()))
    assert len(res["not_held_out"]) == res["n_views"] == n_own
    assert len(res["warnings"]) == 1 and "not held out" in res["warnings"][0]
    assert "warning:" in r.stderr and "not held out" in r.stderr
    # the same views as TIFF files: the pixels are hashed, not the files
    import cv2

    t0, t1 = tmp_path / "t0", tmp_path / "t1"
    t0.mkdir()
    t1.mkdir()
    for src, dst in ((d0, t0), (d1, t1)):
        for f in sorted(src.iterdir())[:3]:
            cv2.imwrite(str(dst / (f.stem + ".tif")), cv2.imread(str(f), cv2.IMREAD_UNCHANGED))
    h0, h1 = bench["held"]
    for f in sorted(h0.iterdir()):  # one held-out view among them
        cv2.imwrite(str(t0 / "zz_held.tif"), cv2.imread(str(f), cv2.IMREAD_UNCHANGED))
        cv2.imwrite(str(t1 / "zz_held.tif"), cv2.imread(str(h1 / f.name), cv2.IMREAD_UNCHANGED))
        break
    r = armctl_here("stereo", "check", "--stereo", str(tmp / "stereo.yaml"), str(t0), str(t1),
               "--json", cwd=tmp_path)  # fmt: skip
    res = json.loads(r.stdout)
    assert r.returncode == 0 and sorted(res["not_held_out"]) == sorted(
        f.stem for f in sorted(d0.iterdir())[:3]
    )
    assert "3 of 4" in res["warnings"][0]
    # held-out views: no warning
    r = armctl_here("stereo", "check", "--stereo", "stereo.yaml", str(h0), str(h1), cwd=tmp)
    assert r.returncode == 0 and "warning" not in r.stderr


def test_check_with_an_older_stereo_file_says_it_cannot_tell(bench, tmp_path) -> None:
    import yaml

    data = yaml.safe_load((bench["tmp"] / "stereo.yaml").read_text())
    for v in data["views"]:
        del v["sha256"]
    (tmp_path / "old.yaml").write_text(yaml.safe_dump(data))
    h0, h1 = bench["held"]
    r = armctl_here("stereo", "check", "--stereo", "old.yaml", str(h0), str(h1), "--json",
               cwd=tmp_path)  # fmt: skip
    res = json.loads(r.stdout)
    assert r.returncode == 0 and res["not_held_out"] == []
    assert "cannot tell" in res["warnings"][0]


def _documented_keys(command: str) -> set[str]:
    import re

    doc = (Path(__file__).resolve().parents[1] / "docs" / "json.md").read_text()
    row = next(ln for ln in doc.splitlines() if ln.startswith(f"| `{command}` |"))
    keys = re.sub(r"\{[^}]*\}|\[\]|\([^)]*\)", "", row.split("|")[2].strip().strip("`"))
    return {k.strip() for k in keys.split(",") if k.strip()}


def test_json_shapes_are_documented(bench) -> None:
    assert set(bench["res"]) == _documented_keys("stereo calibrate")
    h0, h1 = bench["held"]
    r = armctl_here(
        "stereo", "check", "--stereo", "stereo.yaml", str(h0), str(h1), "--json", cwd=bench["tmp"]
    )
    assert set(json.loads(r.stdout)) == _documented_keys("stereo check")
    r = armctl_here("stereo", "board", "-o", "doc.png", "--dpi", "60", "--json", cwd=bench["tmp"])
    assert set(json.loads(r.stdout)) == _documented_keys("stereo board")
