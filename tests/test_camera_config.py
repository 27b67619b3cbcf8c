"""Camera configuration: defaults, YAML validation with positions, --camera-opt overrides."""

from __future__ import annotations

import pytest

from armctl.cameras import make_observer
from armctl.cameras.config import load_camera_config
from armctl.errors import InputError


def test_default_is_the_papers_pair():
    cfg = load_camera_config(None)
    cams = cfg.resolved()
    assert [c.name for c in cams] == ["left", "right"]
    assert all((c.width, c.height) == (1600, 1200) for c in cams)
    assert cfg.trigger == "software"


def test_file_with_defaults_and_per_camera_fields(tmp_path):
    p = tmp_path / "cams.yaml"
    p.write_text(
        "cameras:\n"
        "  - {name: left, serial: '0815-0000', exposure_us: 5000}\n"
        "  - {name: right, serial: '0815-0001'}\n"
        "defaults: {exposure_us: 2000, gain_db: 3, width: 800, height: 600}\n"
        "trigger: free_run\nfps: 15\nimage_format: png\n"
    )
    cfg = load_camera_config(p)
    left, right = cfg.resolved()
    assert (left.exposure_us, right.exposure_us) == (5000, 2000)
    assert right.gain_db == 3 and right.width == 800
    assert cfg.trigger == "free_run" and cfg.fps == 15 and cfg.image_format == "png"


@pytest.mark.parametrize(
    ("text", "line", "field"),
    [
        ("cameras:\n  - name: left\n    exposur_us: 5\n", 3, "cameras[0].exposur_us"),
        ("cameras:\n  - name: left\n    gain_db: -4\n", 3, "cameras[0].gain_db"),
        ("cameras:\n  - name: left\ntrigger: sometimes\n", 3, "trigger"),
        ("cameras:\n  - name: a\n  - name: a\n", 2, "cameras"),
        ("cameras:\n  - name: left\n    calibration: {K: [1, 2]}\n", 3, "cameras[0].calibration.K"),
    ],
)
def test_bad_file_names_line_and_field(tmp_path, text, line, field):
    p = tmp_path / "cams.yaml"
    p.write_text(text)
    with pytest.raises(InputError) as ei:
        load_camera_config(p)
    e = ei.value
    assert e.file == str(p) and e.line == line and e.field == field, str(e)


def test_missing_file_is_input_error(tmp_path):
    with pytest.raises(InputError, match="file not found"):
        load_camera_config(tmp_path / "nope.yaml")


def test_options_override_all_and_one_camera():
    cfg = load_camera_config(
        None,
        {
            "trigger": "free_run",
            "fps": "60",
            "exposure_us": "3000",
            "right.exposure_us": "900",
            "right.fail_after_frames": "4",
            "preview": "off",
            "image_format": "png",
        },
    )
    left, right = cfg.resolved()
    assert cfg.trigger == "free_run" and cfg.fps == 60.0 and cfg.preview is None
    assert (left.exposure_us, right.exposure_us) == (3000, 900)
    assert right.fake.fail_after_frames == 4 and left.fake.fail_after_frames is None


@pytest.mark.parametrize(
    ("opts", "field"),
    [
        ({"colour": "red"}, "--camera-opt colour"),
        ({"middle.exposure_us": "5"}, "--camera-opt middle.exposure_us"),
        ({"fps": "-3"}, "fps"),
        ({"trigger": "often"}, "trigger"),
    ],
)
def test_bad_options(opts, field):
    with pytest.raises(InputError) as ei:
        load_camera_config(None, opts)
    assert ei.value.field == field, str(ei.value)


def test_make_observer_kinds():
    assert make_observer("none", None, {}) is None
    with pytest.raises(InputError, match="unknown camera backend"):
        make_observer("webcam", None, {})
    with pytest.raises(InputError):
        make_observer("none", None, {"fps": "3"})
    obs = make_observer("fake", None, {"width": "64", "height": "48"})
    assert obs.name == "cameras" and len(obs._devices) == 2


def test_serial_option_stays_a_string():
    cfg = load_camera_config(None, {"left.serial": "0815", "right.serial": "22"})
    assert [c.serial for c in cfg.resolved()] == ["0815", "22"]
