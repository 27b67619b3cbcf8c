"""The protocol's `cameras:` block: `armctl run` records with it, the camera flags override it,
and a bad block is refused before anything moves (exit 2, the protocol's line, no log)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from armctl.cameras.frame_messages import FrameInfo, read_frames
from armctl.errors import InputError
from armctl.log.reader import open_log
from armctl.protocol import compile_protocol, loads_protocol
from armctl.protocol.cameras import resolve_cameras
from tests._camera_helpers import run_armctl

STEPS = """\
rate_hz: 100
limits:
  max_pressure_kpa: 100
  max_slew_kpa_s: 400
steps:
  - kind: ramp
    target_kpa: {s1c1: 20}
    duration_s: 0.4
  - kind: capture
    label: first
  - kind: hold
    duration_s: 10    # 0.5 s at --time-scale 0.05: time for both frames
  - kind: capture
    label: second
  - kind: hold
    duration_s: 10
  - kind: vent
"""

TWO_CAMS = "cameras:\n  - name: top\n  - name: side\ndefaults: {width: 64, height: 48}\n"


def _protocol(folder: Path, cameras: str, name: str = "p.yaml") -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    p = folder / name
    p.write_text(f"name: protocol-cameras\n{cameras}{STEPS}", encoding="utf-8")
    return p


def _run(protocol: Path, out: Path, *extra: str):
    p = run_armctl(
        ["run", str(protocol), "--time-scale", "0.05", "--out", str(out), "--json", *extra]
    )
    return p


def _result(p) -> dict:
    lines = [ln for ln in p.stdout.splitlines() if ln.strip()]
    assert len(lines) == 1, p.stdout + p.stderr
    return json.loads(lines[0])


def _camera_frames(out: Path) -> dict[str, list[FrameInfo]]:
    log = open_log(out)
    topics = [t for t in log.topics() if t.startswith("/camera/") and t.endswith("/frame")]
    return {t.split("/")[2]: read_frames(log, t.split("/")[2]) for t in topics}


def _line_of(path: Path, needle: str) -> int:
    for i, line in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
        if needle in line:
            return i
    raise AssertionError(f"{needle!r} not in {path}")


# -- runs ------------------------------------------------------------------------------------
def test_protocol_cameras_record_frames_at_the_captures(tmp_path):
    proto = _protocol(tmp_path, "cameras: {backend: fake}\n")
    out = tmp_path / "run.mcap"
    p = _run(proto, out)
    assert p.returncode == 0, p.stderr
    res = _result(p)
    assert res["captures"] == 2
    frames = _camera_frames(out)
    assert set(frames) == {"left", "right"}  # the built-in pair
    for name, fs in frames.items():
        assert [f.label for f in fs] == ["first", "second"], name
        assert all(f.file and (out.parent / f.file).is_file() for f in fs)
    run = open_log(out).metadata()["run"]
    assert run["cameras"] == "fake"
    setup = json.loads(run["camera_setup"])
    assert setup["backend"] == "fake" and setup["source"]["backend"] == "protocol"
    assert setup["config"] == "" and setup["options"] == {}


def test_config_relative_to_the_protocol_and_options_with_cli_override(tmp_path):
    folder = tmp_path / "exp"
    (folder / "rig").mkdir(parents=True)
    (folder / "rig" / "cams.yaml").write_text(TWO_CAMS, encoding="utf-8")
    proto = _protocol(
        folder,
        "cameras:\n  backend: fake\n  config: rig/cams.yaml\n"
        "  options: {top.width: 96, image_format: png, preview: off}\n",
    )
    out = tmp_path / "run.mcap"
    # run from the repository root (run_armctl's cwd): the config resolves against the protocol
    p = _run(proto, out, "--camera-opt", "top.width=32")
    assert p.returncode == 0, p.stderr
    frames = _camera_frames(out)
    assert set(frames) == {"top", "side"}
    assert {f.width for f in frames["top"]} == {32}  # the command line wins
    assert {f.width for f in frames["side"]} == {64}  # from the config's defaults
    assert all(f.file and f.file.endswith(".png") for fs in frames.values() for f in fs)
    log = open_log(out)
    assert not [t for t in log.topics() if t.endswith("/preview")]  # preview: off
    setup = json.loads(log.metadata()["run"]["camera_setup"])
    assert Path(setup["config"]) == (folder / "rig" / "cams.yaml").resolve()
    assert setup["options"] == {"image_format": "png", "preview": "false", "top.width": "32"}
    assert setup["source"]["options.top.width"] == "command line"
    assert setup["source"]["options.image_format"] == "protocol"
    att = log.attachment("cameras/cams.yaml")
    assert att is not None and att.data.decode() == TWO_CAMS


def test_cameras_none_on_the_command_line_turns_them_off(tmp_path):
    proto = _protocol(tmp_path, "cameras: {backend: fake}\n")
    out = tmp_path / "run.mcap"
    p = _run(proto, out, "--cameras", "none")
    assert p.returncode == 0, p.stderr
    log = open_log(out)
    assert not [t for t in log.topics() if t.startswith("/camera")]
    assert log.metadata()["run"]["cameras"] == "none"
    assert "cameras" not in log.metadata()


# -- refused before anything moves -----------------------------------------------------------
BAD = {
    "unknown-backend": ("cameras:\n  backend: webcam\n", "backend: webcam", "cameras.backend"),
    "missing-backend": ("cameras:\n  config: cams.yaml\n", "config: cams.yaml", "backend"),
    "missing-config-file": (
        "cameras:\n  backend: fake\n  config: nope/cams.yaml\n",
        "config: nope/cams.yaml",
        "cameras.config: camera config file 'nope/cams.yaml' not found",
    ),
    "unknown-key": (
        "cameras:\n  backend: fake\n  exposure_us: 5000\n",
        "exposure_us: 5000",
        "unknown key 'exposure_us'",
    ),
    "unknown-option": (
        "cameras:\n  backend: fake\n  options:\n    trigger: software\n    shutter: 3\n",
        "shutter: 3",
        "cameras.options.shutter: unknown camera option",
    ),
    "option-for-no-camera": (
        "cameras:\n  backend: fake\n  options:\n    middle.exposure_us: 3\n",
        "middle.exposure_us",
        "no camera named 'middle'",
    ),
    "bad-option-value": (
        "cameras:\n  backend: fake\n  options:\n    image_format: png\n    left.exposure_us: -5\n",
        "left.exposure_us: -5",
        "cameras.options.left.exposure_us: .*greater than 0",
    ),
    "nested-option": (
        "cameras:\n  backend: fake\n  options:\n    left:\n      exposure_us: 5\n",
        "    left:",
        "cameras.options.left: a camera option takes one value",
    ),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_camera_block_exits_2_naming_the_line_and_writes_no_log(tmp_path, case):
    block, needle, pattern = BAD[case]
    proto = _protocol(tmp_path, block)
    out = tmp_path / "run.mcap"
    p = _run(proto, out)
    assert p.returncode == 2, p.stdout + p.stderr
    err = json.loads(p.stdout)
    assert err["ok"] is False and err["exit_code"] == 2
    line = _line_of(proto, needle)
    assert re.search(rf"{re.escape(str(proto))}:{line}:\d+: .*{pattern}", err["error"]), err
    assert not out.exists()
    assert not out.with_suffix("").exists()
    assert sorted(x.name for x in tmp_path.iterdir()) == ["p.yaml"]


def test_error_inside_the_camera_config_names_that_file(tmp_path):
    (tmp_path / "cams.yaml").write_text("cameras:\n  - name: left\n    gain_db: -1\n")
    proto = _protocol(tmp_path, "cameras: {backend: fake, config: cams.yaml}\n")
    out = tmp_path / "run.mcap"
    p = _run(proto, out, "--dry-run")
    assert p.returncode == 2
    assert f"{tmp_path / 'cams.yaml'}:3:" in json.loads(p.stdout)["error"]
    assert not out.exists()


def test_dry_run_reports_the_effective_cameras(tmp_path):
    proto = _protocol(tmp_path, "cameras: {backend: fake, options: {fps: 10}}\n")
    p = run_armctl(["run", str(proto), "--dry-run", "--json", "--camera-opt", "trigger=free_run"])
    assert p.returncode == 0, p.stderr
    cams = json.loads(p.stdout)["cameras"]
    assert cams["backend"] == "fake"
    assert cams["options"] == {"fps": "10", "trigger": "free_run"}
    assert cams["source"] == {
        "backend": "protocol",
        "config": "default",
        "options.fps": "protocol",
        "options.trigger": "command line",
    }


# -- precedence in the library ---------------------------------------------------------------
def _pf(tmp_path: Path, cameras: str):
    text = f"name: t\n{cameras}steps:\n  - kind: capture\n"
    return loads_protocol(text, tmp_path / "t.yaml")


def test_precedence_field_by_field(tmp_path):
    (tmp_path / "a.yaml").write_text(TWO_CAMS)
    (tmp_path / "b.yaml").write_text("cameras:\n  - name: top\n")
    pf = _pf(
        tmp_path,
        "cameras:\n  backend: basler\n  config: a.yaml\n"
        "  options: {top.exposure_us: 100, side.gain_db: 3, late_ms: null}\n",
    )
    s = resolve_cameras(pf, check=False)
    assert (s.backend, s.config) == ("basler", tmp_path / "a.yaml")
    assert s.options == {"top.exposure_us": "100", "side.gain_db": "3", "late_ms": "null"}
    s = resolve_cameras(pf, "FAKE", None, {"top.exposure_us": "7"})
    assert s.backend == "fake" and s.config == tmp_path / "a.yaml"
    assert s.options == {"side.gain_db": "3", "late_ms": "null", "top.exposure_us": "7"}
    assert s.source["backend"] == "command line" and s.source["config"] == "protocol"
    assert resolve_cameras(pf, "none").backend == "none"
    # the command line's config replaces the protocol's; the protocol's options still apply
    # and are blamed at their line when they do not fit it
    with pytest.raises(InputError) as e:
        resolve_cameras(pf, "fake", tmp_path / "b.yaml")
    assert e.value.file == str(tmp_path / "t.yaml") and e.value.line == 5
    assert e.value.field == "cameras.options.side.gain_db"


def test_command_line_errors_are_named_as_such(tmp_path):
    pf = _pf(tmp_path, "cameras: {backend: fake}\n")
    with pytest.raises(InputError, match="--cameras is none"):
        resolve_cameras(pf, "none", None, {"fps": "3"})
    with pytest.raises(InputError) as e:
        resolve_cameras(pf, None, None, {"fps": "-3"})
    assert e.value.file is None and "after --camera-opt" in e.value.message
    with pytest.raises(InputError) as e:
        resolve_cameras(pf, "webcam")
    assert e.value.field == "--cameras"
    with pytest.raises(InputError, match="need --cameras"):
        resolve_cameras(_pf(tmp_path, ""), None, None, {"fps": "3"})
    assert resolve_cameras(_pf(tmp_path, "")).backend == "none"


def test_doc_example_compiles_and_the_block_needs_no_camera(tmp_path):
    pf = _pf(tmp_path, "cameras: {backend: basler, config: missing.yaml}\n")
    compile_protocol(pf)  # the protocol itself compiles; the camera setup is checked by run
    with pytest.raises(InputError, match="not found"):
        resolve_cameras(pf)
    assert resolve_cameras(pf, "none").backend == "none"  # overridden: not checked
