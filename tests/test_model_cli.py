"""`armctl predict / reach / workspace / arm show`: typer's runner and real subprocesses."""

from __future__ import annotations

import json

import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from armctl.cli.model_cmds import register
from armctl.errors import InputError, OutOfRangeError
from armctl.model import load_arm
from tests._model_helpers import TWO_SEG_YAML, armctl, one_line_error


def _app() -> typer.Typer:
    app = typer.Typer()

    @app.callback()
    def _root() -> None:
        """test root"""

    register(app)
    return app


APP = _app()
RUN = CliRunner()


def _json(args):
    res = RUN.invoke(APP, args)
    assert res.exit_code == 0, (res.output, res.exception)
    return json.loads(res.output)


def test_predict_json_shape_and_values():
    obj = _json(["predict", "--pressures", "40,0,0,0,50,0", "--json"])
    arm = load_arm()
    fwd = arm.forward_pressures([40, 0, 0, 0, 50, 0])
    # predict_dict's single-configuration path against the batch path: equal to rounding
    assert obj["tip_mm"] == pytest.approx(fwd.tip_mm.tolist(), rel=1e-9, abs=1e-12)
    assert len(obj["segments"]) == 2
    keys = {"kappa_per_mm", "phi_rad", "theta_rad", "length_mm", "chamber_lengths_mm", "end_mm"}
    for i, s in enumerate(obj["segments"]):
        assert keys <= set(s)
        assert s["theta_rad"] == pytest.approx(float(fwd.theta_rad[i]))
        assert s["end_mm"] == pytest.approx(fwd.frames[i, :3, 3].tolist(), rel=1e-9, abs=1e-12)
    assert [
        set(s) >= {"chamber_offset_mm", "dead_length_mm", "chamber_angles_deg"}
        for s in obj["arm"]["segments"]
    ] == [True, True]
    assert obj["arm"]["segments"][0]["chamber_angles_deg"] == [90.0, 210.0, 330.0]


def test_predict_lengths_equals_predict_pressures():
    p = "10,20,30,40,50,60"
    by_p = _json(["predict", "--pressures", p, "--json"])
    lens = ",".join(repr(v) for v in by_p["chamber_lengths_mm"])
    by_l = _json(["predict", "--lengths", lens, "--json"])
    np.testing.assert_allclose(by_l["tip_mm"], by_p["tip_mm"], atol=1e-12)


def test_predict_human_output_has_the_tip():
    res = RUN.invoke(APP, ["predict", "--pressures", "0,0,0,0,0,0"])
    assert res.exit_code == 0 and "tip_mm" in res.output and "181.100" in res.output


@pytest.mark.parametrize(
    "args,exc,text",
    [
        (["--pressures", "1,2"], InputError, "expected 6 values"),
        (["--pressures", "1,2,x,4,5,6"], InputError, "not a number"),
        (["--pressures", "-5,0,0,0,0,0"], InputError, "negative"),
        (["--pressures", "0,0,0,0,0,81"], OutOfRangeError, "s2c3"),
        (["--lengths", "80,80,0,90,90,90"], InputError, "positive"),
        # overflowed the kinematics (math domain error) before MAX_LENGTH_MM
        (["--lengths", "1e300,80,80,90,90,90"], InputError, "up to 1e+06 mm"),
        ([], InputError, "exactly one"),
        (["--pressures", "0,0,0,0,0,0", "--lengths", "1,1,1,1,1,1"], InputError, "exactly one"),
    ],
)
def test_predict_bad_input_raises_input_errors(args, exc, text):
    res = RUN.invoke(APP, ["predict", *args])
    assert isinstance(res.exception, exc), res.exception
    assert text in str(res.exception)


def test_predict_with_arm_file(tmp_path):
    p = tmp_path / "arm.yaml"
    p.write_text(TWO_SEG_YAML)
    obj = _json(["predict", "--pressures", "60,0,0,0,0,0", "--arm", str(p), "--json"])
    assert obj["arm"]["source"] == str(p)
    assert obj["segments"][0]["chamber_lengths_mm"][0] == pytest.approx(110.0)
    bad = tmp_path / "bad.yaml"
    bad.write_text(TWO_SEG_YAML.replace("dead_length_mm: 5.0", "dead_length_mm: five"))
    res = RUN.invoke(APP, ["predict", "--pressures", "0,0,0,0,0,0", "--arm", str(bad)])
    assert isinstance(res.exception, InputError) and res.exception.line == 5


@pytest.mark.parametrize("order", ["after", "before"])
def test_reach_takes_negative_coordinates_as_values(order):
    args = ["-12.5", "3", "150"]
    args = [*args, "--json"] if order == "after" else ["--json", *args]
    obj = _json(["reach", *args])
    assert obj["target_mm"] == [-12.5, 3.0, 150.0]
    assert obj["reachable"] is True and obj["residual_mm"] <= 1e-3
    np.testing.assert_allclose(obj["tip_mm"], [-12.5, 3.0, 150.0], atol=1e-3)
    np.testing.assert_allclose(
        load_arm().tips_from_pressures(obj["pressures_kpa"]), obj["tip_mm"], atol=1e-9
    )


def test_reach_unreachable_is_an_answer_not_an_error():
    obj = _json(["reach", "0", "0", "500", "--json"])
    assert obj["reachable"] is False and obj["residual_mm"] > 100
    res = RUN.invoke(APP, ["reach", "0", "0", "500"])
    assert res.exit_code == 0 and "NOT reachable" in res.output


def test_reach_min_pressure_objective_json():
    target = load_arm().tips_from_pressures(np.array([40.0, 0, 0, 0, 50.0, 0]))
    args = ["reach", *(repr(float(v)) for v in target), "--json"]
    default = _json(args)
    least = _json([*args, "--objective", "min-pressure"])
    assert default["objective"] == "any" and least["objective"] == "min-pressure"
    assert least["reachable"] is True and least["residual_mm"] <= 1e-3
    assert least["total_pressure_kpa"] == pytest.approx(sum(least["pressures_kpa"]), rel=1e-9)
    assert least["total_pressure_kpa"] < default["total_pressure_kpa"]
    np.testing.assert_allclose(least["pressures_kpa"], [40, 0, 0, 0, 50, 0], atol=0.05)
    res = RUN.invoke(APP, ["reach", "0", "0", "150", "--objective", "min-pressure"])
    assert res.exit_code == 0 and "objective min-pressure: total pressure" in res.output
    res = RUN.invoke(APP, ["reach", "0", "0", "150", "--objective", "cheapest"])
    assert isinstance(res.exception, InputError) and res.exception.field == "--objective"


def test_reach_bad_input():
    assert RUN.invoke(APP, ["reach", "1", "2"]).exit_code == 2
    assert RUN.invoke(APP, ["reach", "1", "2", "z"]).exit_code == 2
    res = RUN.invoke(APP, ["reach", "1", "2", "3", "--tol", "-1"])
    assert isinstance(res.exception, InputError) and res.exception.field == "--tol"


def test_workspace_and_plot(tmp_path):
    png = tmp_path / "ws.png"
    obj = _json(["workspace", "--samples", "3000", "--plot", str(png), "--json"])
    assert obj["count"] == 3000 and obj["plot"] == str(png) and png.stat().st_size > 0
    assert set(obj) >= {"extent_mm", "outer_reach_radius_mm", "hollow", "size_mm"}
    res = RUN.invoke(APP, ["workspace", "--samples", "10", "--plot", str(tmp_path / "x.gif")])
    assert isinstance(res.exception, InputError)
    res = RUN.invoke(APP, ["workspace", "--samples", "0"])
    assert isinstance(res.exception, InputError)


def test_arm_show():
    obj = _json(["arm", "show", "--json"])
    assert obj["n_segments"] == 2 and obj["source"] == "built-in"
    assert obj["config"]["segments"][0]["calibration"]["actuated"]["length_mm"][-1] == 117.2
    res = RUN.invoke(APP, ["arm", "show"])
    assert res.exit_code == 0 and "117.2" in res.output and "174" in res.output


# -- real processes through `python -m armctl` (cli/main.py renders errors) -----------------


def test_subprocess_predict_json():
    r = armctl("predict", "--pressures", "40,0,0,0,50,0", "--json")
    assert r.returncode == 0, r.stderr
    obj = json.loads(r.stdout)
    want = load_arm().forward_pressures([40, 0, 0, 0, 50, 0]).tip_mm.tolist()
    assert obj["tip_mm"] == pytest.approx(want, rel=1e-9, abs=1e-12)


def test_subprocess_reach_negative_value_as_written():
    r = armctl("reach", "-12.5", "3", "150", "--json")
    assert r.returncode == 0, r.stderr
    obj = json.loads(r.stdout)
    assert obj["reachable"] is True and obj["residual_mm"] <= 1e-3


@pytest.mark.parametrize(
    "args,text",
    [
        (["predict", "--pressures", "1,2"], "expected 6"),
        (["predict", "--pressures", "0,0,90,0,0,0"], "s1c3 pressure 90 kPa"),
        (["reach", "1", "2", "abc"], "Z"),
        (["predict", "--pressures", "0,0,0,0,0,0", "--arm", "/nonexistent/arm.yaml"], "not found"),
    ],
)
def test_subprocess_bad_input_is_one_line_exit_2(args, text):
    r = armctl(*args)
    assert r.returncode == 2, (r.stdout, r.stderr)
    line = one_line_error(r.stderr)
    assert text in line


def test_subprocess_malformed_arm_names_file_line_field(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(TWO_SEG_YAML.replace("chamber_offset_mm: 9.0", "chamber_offset_mm: -9"))
    r = armctl("arm", "show", "--arm", str(bad), "--json")
    assert r.returncode == 2
    line = one_line_error(r.stderr)
    assert f"{bad}:13:" in line and "segments[1].chamber_offset_mm" in line
    assert json.loads(r.stdout)["exit_code"] == 2
