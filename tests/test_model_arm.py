"""Arm files (built-in and user), validation errors with line and field, the Arm API."""

from __future__ import annotations

import re

import numpy as np
import pytest
import yaml

from armctl.errors import InputError
from armctl.model import Arm, ArmConfig, load_arm
from armctl.model.arm import BUILTIN_PATH
from tests._model_helpers import TWO_SEG_YAML, ode_tip


def test_builtin_arm_is_the_papers_two_segment_arm():
    arm = load_arm()
    assert isinstance(arm, Arm) and isinstance(arm.config, ArmConfig)
    assert arm.n_segments == 2 and arm.n_chambers == 6
    assert arm.source == "built-in"
    assert arm.source_text == BUILTIN_PATH.read_text()
    assert "ASSUMPTIONS" in arm.source_text and "superposition" in arm.source_text
    s1, s2 = arm.config.segments
    assert s1.rest_lengths_mm == [76.1] * 3 and s2.rest_lengths_mm == [89.0] * 3
    assert s1.dead_length_mm == 8.0 and s2.dead_length_mm == 8.0
    assert s1.chamber_angles_deg == [90.0, 210.0, 330.0]
    lo, hi = arm.pressure_range_kpa()
    assert lo.tolist() == [0.0] * 6 and hi.tolist() == [80.0] * 6
    assert arm.chamber_names == ["s1c1", "s1c2", "s1c3", "s2c1", "s2c2", "s2c3"]


def test_model_dump_is_yaml_that_loads_back(tmp_path):
    arm = load_arm()
    p = tmp_path / "dumped.yaml"
    p.write_text(yaml.safe_dump(arm.config.model_dump()))  # plain dump is YAML-able
    again = load_arm(p)
    assert again.config == arm.config
    assert again.source == str(p)
    x = np.array([10.0, 20, 30, 40, 50, 60])
    np.testing.assert_array_equal(
        again.forward_pressures(x).tip_mm, arm.forward_pressures(x).tip_mm
    )


def test_forward_object_fields_and_consistency():
    arm = load_arm()
    p = np.array([[40.0, 0, 0, 0, 50, 0], [0, 0, 0, 0, 0, 0], [80, 80, 0, 10, 20, 70]])
    f = arm.forward_pressures(p)
    assert f.tip_mm.shape == (3, 3) and f.frames.shape == (3, 2, 4, 4)
    for name in ("kappa_per_mm", "phi_rad", "theta_rad", "length_mm"):
        assert getattr(f, name).shape == (3, 2)
    assert f.chamber_lengths_mm.shape == (3, 6)
    np.testing.assert_allclose(f.theta_rad, f.kappa_per_mm * f.length_mm, rtol=1e-14)
    np.testing.assert_allclose(arm.tips_from_pressures(p), f.tip_mm, atol=1e-10)
    # at rest: straight up, tip at the sum of rest and dead lengths
    np.testing.assert_allclose(f.tip_mm[1], [0, 0, 76.1 + 89.0 + 16.0], atol=1e-12)
    # against the ODE oracle through the whole pressure -> tip chain
    for i in range(3):
        segs = [(f.kappa_per_mm[i, k], f.phi_rad[i, k], f.length_mm[i, k], 8.0) for k in range(2)]
        np.testing.assert_allclose(f.tip_mm[i], ode_tip(segs)[0], atol=1e-8)
    bb = arm.backbone_mm(f.chamber_lengths_mm, points_per_segment=16)
    assert bb.shape == (3, 1 + 2 * 17, 3)
    np.testing.assert_allclose(bb[:, -1], f.tip_mm, atol=1e-10)


def test_pressure_jacobian_matches_finite_differences():
    arm = load_arm()
    rng = np.random.default_rng(3)
    for _ in range(10):
        p = rng.uniform(1.0, 79.0, 6)
        _, jac = arm.jacobian_pressures(p)
        h = 1e-5
        num = np.stack(
            [
                (arm.tips_from_pressures(p + h * e) - arm.tips_from_pressures(p - h * e)) / (2 * h)
                for e in np.eye(6)
            ],
            axis=-1,
        )
        # PCHIP is C1 (not C2) at the knots: FD error is larger there
        np.testing.assert_allclose(jac, num, atol=2e-5 * max(1.0, np.abs(num).max()))


def test_predict_dict_shape():
    arm = load_arm()
    d = arm.predict_dict([40, 0, 0, 0, 50, 0])
    assert set(d) >= {"tip_mm", "segments", "arm"}
    assert len(d["tip_mm"]) == 3 and len(d["segments"]) == 2
    for s in d["segments"]:
        assert set(s) >= {
            "kappa_per_mm",
            "phi_rad",
            "theta_rad",
            "length_mm",
            "chamber_lengths_mm",
            "end_mm",
        }
        assert len(s["chamber_lengths_mm"]) == 3 and len(s["end_mm"]) == 3
    for s in d["arm"]["segments"]:
        assert set(s) >= {"chamber_offset_mm", "dead_length_mm", "chamber_angles_deg"}
    assert d["segments"][1]["end_mm"] == d["tip_mm"]
    # elongating s1c1 (on +y) bends segment 1 toward -y
    assert d["segments"][0]["end_mm"][1] < -5


def _write(tmp_path, text, name="arm.yaml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def _err(tmp_path, text) -> InputError:
    with pytest.raises(InputError) as e:
        load_arm(_write(tmp_path, text))
    return e.value


def test_user_arm_file_loads(tmp_path):
    arm = load_arm(_write(tmp_path, TWO_SEG_YAML))
    assert arm.n_segments == 2 and arm.source.endswith("arm.yaml")
    lo, hi = arm.pressure_range_kpa()
    assert hi.tolist() == [60.0] * 6


def test_unknown_key_is_rejected_with_line(tmp_path):
    text = TWO_SEG_YAML.replace(
        "    dead_length_mm: 5.0\n", "    dead_length_mm: 5.0\n    dead_lenght_mm: 5.0\n"
    )
    e = _err(tmp_path, text)
    assert e.line == _line_of(text, "dead_lenght_mm") and e.column == 5
    assert "dead_lenght_mm" in str(e) and e.file.endswith("arm.yaml")
    assert e.field == "segments[0].dead_lenght_mm"


def _line_of(text: str, needle: str) -> int:
    return text[: text.index(needle)].count("\n") + 1


def test_bad_values_name_line_and_field(tmp_path):
    y = TWO_SEG_YAML
    cases = [
        (
            y.replace("chamber_offset_mm: 9.0", "chamber_offset_mm: -9.0"),
            "segments[1].chamber_offset_mm",
            "-9.0",
        ),
        (
            y.replace("[90.0, 99.0, 130.0]", "[90.0, 99.0, 95.0]"),
            "segments[1].calibration.actuated",
            None,
        ),
        (
            y.replace("pressure_kpa: [0, 30, 60]", "pressure_kpa: [5, 30, 60]"),
            "segments[1].calibration.actuated.pressure_kpa",
            "[5, 30, 60]",
        ),
        (
            y.replace("pressure_kpa: [0, 30, 60]", "pressure_kpa: [0, 30]"),
            "segments[1].calibration.actuated",
            None,
        ),
        (
            y.replace("rest_lengths_mm: [90.0, 90.0, 90.0]", "rest_lengths_mm: [90.0]"),
            "segments[1].rest_lengths_mm",
            "[90.0]",
        ),
        (
            y.replace("rest_lengths_mm: [80.0, 80.0, 80.0]", "rest_lengths_mm: [80.0, abc, 80.0]"),
            "segments[0].rest_lengths_mm[1]",
            "abc",
        ),
        (
            y.replace(
                "  - chamber_offset_mm: 10.0\n",
                "  - chamber_angles_deg: [0, 1, 2]\n    chamber_offset_mm: 10.0\n",
            ),
            "segments[0].chamber_angles_deg",
            "[0, 1, 2]",
        ),
        (
            y.replace(
                "        length_mm: [80.0, 80.4, 81.2, 83.0]\n", "        length_mm: [80.0, 80.4]\n"
            ),
            "segments[0].calibration.passive",
            None,
        ),
    ]
    for text, field, needle in cases:
        e = _err(tmp_path, text)
        assert e.field == field, (field, str(e))
        if needle is not None:
            assert e.line == _line_of(text, needle), (field, str(e))
        assert e.line is not None and "\n" not in str(e)


def test_numbers_the_model_cannot_compute_with_are_refused(tmp_path):
    # a sweep of hostile numbers: each of these was a math domain error or a lookup grid of
    # 1e302 cells (ValueError: Maximum allowed size exceeded) instead of one line, exit 2
    y = TWO_SEG_YAML
    cases = [
        (y.replace("chamber_offset_mm: 9.0", "chamber_offset_mm: 1e-300"), "chamber_offset_mm"),
        (y.replace("rest_lengths_mm: [90.0, 90.0, 90.0]", "rest_lengths_mm: [1e300, 90.0, 90.0]"),
         "at most 1e+06 mm"),
        (y.replace("pressure_kpa: [0, 30, 60]", "pressure_kpa: [0, 1e-300, 60]"), "0.01 kPa apart"),
        (y.replace("pressure_kpa: [0, 30, 60]", "pressure_kpa: [0, 30, 1e300]"), "within 1000 kPa"),
        (y.replace("[90.0, 99.0, 130.0]", "[90.0, 99.0, 1e300]"), "at most 1e+06 mm"),
    ]  # fmt: skip
    for text, needle in cases:
        assert text != y
        e = _err(tmp_path, text)
        assert needle in str(e) and e.line is not None and "\n" not in str(e), str(e)


def test_missing_field_and_broken_yaml(tmp_path):
    e = _err(tmp_path, TWO_SEG_YAML.replace("    dead_length_mm: 8.0\n", ""))
    assert "dead_length_mm" in str(e) and e.field.startswith("segments[1]")
    e = _err(tmp_path, "segments: [\n")
    assert "YAML" in str(e) and e.line is not None
    e = _err(tmp_path, "")
    assert "empty" in str(e)
    e = _err(tmp_path, "segments: []\n")
    assert e.field == "segments"
    with pytest.raises(InputError, match="not found"):
        load_arm(tmp_path / "nope.yaml")


def test_passive_lengths_longer_than_actuated_are_unusable(tmp_path):
    # a passive curve rising faster than the actuated one is legal data, but lengths then do
    # not identify the pressures; the forward model still works
    text = TWO_SEG_YAML.replace("[80.0, 80.4, 81.2, 83.0]", "[80.0, 81.0, 83.0, 90.0]")
    arm = load_arm(_write(tmp_path, text))
    assert np.all(np.isfinite(arm.forward_pressures([10, 20, 30, 0, 0, 0]).tip_mm))


def test_single_configuration_path_equals_the_vectorized_kernels():
    # one configuration runs in plain floats (armctl.model.single); batches in numpy
    arm = load_arm()
    rng = np.random.default_rng(9)
    p = rng.uniform(0.0, 80.0, (200, 6))
    p[0] = 0.0
    p[1] = 80.0
    batch = arm.forward_pressures(p)
    jb_tip, jb = arm.jacobian_pressures(p)
    for i in range(p.shape[0]):
        one = arm.forward_pressures(p[i])
        np.testing.assert_allclose(one.frames, batch.frames[i], rtol=0, atol=1e-12)
        np.testing.assert_allclose(
            one.chamber_lengths_mm, batch.chamber_lengths_mm[i], rtol=0, atol=1e-12
        )
        for name in ("kappa_per_mm", "theta_rad", "length_mm"):
            np.testing.assert_allclose(
                getattr(one, name), getattr(batch, name)[i], rtol=1e-12, atol=1e-15
            )
        assert np.all(np.cos(one.phi_rad - batch.phi_rad[i]) > 1 - 1e-12)
        np.testing.assert_allclose(arm.tips_from_pressures(list(p[i])), batch.tip_mm[i], atol=1e-12)
        tip, jac = arm.jacobian_pressures(p[i])
        np.testing.assert_allclose(jac, jb[i], atol=1e-12)
        lengths = batch.chamber_lengths_mm[i]
        np.testing.assert_allclose(
            arm.jacobian_lengths(lengths)[1], arm.jacobian_lengths(lengths[None])[1][0], atol=1e-12
        )
        np.testing.assert_allclose(arm.tips_from_lengths(lengths), batch.tip_mm[i], atol=1e-12)


@pytest.mark.parametrize(
    "bad", [[-1, 0, 0, 0, 0, 0], [0, 0, 0, 0, 0, 80.01], [0, 0, float("nan"), 0, 0, 0]]
)
def test_single_and_batch_paths_raise_the_same_error(bad):
    arm = load_arm()
    with pytest.raises(InputError) as one:
        arm.forward_pressures(bad)
    with pytest.raises(InputError) as many:
        arm.forward_pressures(np.array([bad, bad], dtype=float))
    drop = re.compile(r" \(configuration \([^)]*\)\)")
    assert str(one.value) == drop.sub("", str(many.value))


def test_arm_from_text_like_a_log_attachment():
    from armctl.model import arm_from_text

    arm = arm_from_text(TWO_SEG_YAML, "run.mcap:arm.yaml")
    assert arm.source == "run.mcap:arm.yaml" and arm.source_text == TWO_SEG_YAML
    with pytest.raises(InputError) as e:
        arm_from_text(TWO_SEG_YAML.replace("dead_length_mm: 5.0", "dead_length_mm: -5"), "x")
    assert e.value.file == "x" and e.value.line == 5
    with pytest.raises(InputError):
        arm_from_text("- 1\n- 2\n", "x")


def test_builtin_fast_parse_equals_the_checked_loader(tmp_path):
    # the built-in file is parsed with libyaml; the same text through yamlio gives the same arm
    p = tmp_path / "copy.yaml"
    p.write_text(BUILTIN_PATH.read_text())
    assert load_arm(p).config == load_arm().config


def test_builtin_plain_view_is_the_validated_model():
    """The built-in arm is built from a pydantic-free view (fast start-up); its lazily
    validated config equals the view, and the model matches one built from the config."""
    from armctl.model.plain import ArmView

    arm = load_arm()
    assert isinstance(arm.spec, ArmView)
    cfg = arm.config
    assert isinstance(cfg, ArmConfig)
    dumped = cfg.model_dump()
    view = arm.spec
    assert view.name == dumped["name"] and view.description == dumped["description"]
    for v, d in zip(view.segments, dumped["segments"], strict=True):
        for key in ("name", "chamber_offset_mm", "chamber_angles_deg", "rest_lengths_mm",
                    "dead_length_mm"):
            assert getattr(v, key) == d[key], key
        for kind in ("actuated", "passive"):
            curve = getattr(v.calibration, kind)
            assert vars(curve) == d["calibration"][kind]
    ref = Arm(cfg, arm.source, arm.source_text)
    p = [40, 0, 0, 0, 50, 0]
    assert ref.predict_dict(p) == arm.predict_dict(p)


def test_forward_without_frames_gives_the_same_points_and_arcs() -> None:
    """forward_pressures(..., frames=False): no 4x4 frames, the tip, segment ends and arcs of
    the frames path (to rounding); frames_from_lengths gives any rows' frames."""
    arm = load_arm()
    lo, hi = arm.pressure_range_kpa()
    p = np.random.default_rng(3).uniform(lo, hi, (2, 50, arm.n_chambers))
    full, light = arm.forward_pressures(p), arm.forward_pressures(p, frames=False)
    assert light.frames is None and full.frames is not None
    for name in ("tip_mm", "ends_mm", "kappa_per_mm", "phi_rad", "theta_rad", "length_mm",
                 "chamber_lengths_mm", "marker_points_mm"):  # fmt: skip
        want, got = getattr(full, name), getattr(light, name)
        assert got.shape == want.shape, name
        np.testing.assert_allclose(got, want, rtol=1e-13, atol=1e-12, err_msg=name)
    np.testing.assert_array_equal(arm.frames_from_lengths(light.chamber_lengths_mm), full.frames)
