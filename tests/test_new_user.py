"""What a new user meets (issue 10): each case runs the real CLI in a subprocess and checks the
corrected behaviour (refusals and --json queries through the CLI's main() in pytest's
process, armctl_here: the same output without a Python start-up each). The fake-rig logs
are made once per module (sped up with --time-scale)."""

from __future__ import annotations

import json
import re
import shutil
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from _run_helpers import PROTOCOLS, PY, ROOT, armctl, armctl_here

TINY = """\
name: tiny
rate_hz: 100
limits:
  max_pressure_kpa: 100
steps:
  - kind: ramp
    label: {label}
    target_kpa: {{s1c1: 20}}
    duration_s: 0.2
  - kind: capture
    label: "[red]cap[/red] [rep 1/2]"
  - kind: vent
"""

# no slew limit (the rig's default applies), near the limit, a chamber below the regulator's
# minimum, ends pressurised
WARN = """\
name: warn
rate_hz: 100
limits:
  max_pressure_kpa: 80
steps:
  - kind: ramp
    label: near the limit
    target_kpa: {s1c1: 78, s1c2: 0.5}
    duration_s: 1.0
"""


def _json(r: subprocess.CompletedProcess) -> dict:
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


def _error(r: subprocess.CompletedProcess, code: int = 2) -> str:
    """The one-line error of a refused command."""
    assert r.returncode == code, (r.returncode, r.stdout, r.stderr)
    assert "Traceback" not in r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("armctl: error:"), r.stderr
    return lines[0]


@pytest.fixture(scope="module")
def tmp(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("new_user")


@pytest.fixture(scope="module")
def ident_log(tmp: Path) -> Path:
    proto = PROTOCOLS / "identification.yaml"
    out = tmp / "ident.mcap"
    # 100 Hz and 1/100 of the time: each capture window still holds tracker samples
    r = armctl("run", str(proto), "--time-scale", "0.01", "-q", "--out", str(out), timeout=300)
    assert r.returncode == 0, r.stderr
    return out


@pytest.fixture(scope="module")
def demo_log(tmp: Path) -> Path:
    proto = PROTOCOLS / "demo.yaml"
    out = tmp / "demo.mcap"
    r = armctl("run", str(proto), "--time-scale", "0.1", "-q", "--json", "--out", str(out))
    assert r.returncode == 0, r.stderr
    (tmp / "demo-result.json").write_text(r.stdout)  # the run's --json result
    return out


def _tiny(tmp: Path, label: str = '"[/] weird [rep 1/2]"', name: str = "tiny.yaml") -> Path:
    p = tmp / name
    p.write_text(TINY.format(label=label))
    return p


# -- 1. analyze groups what was commanded --
def test_analyze_keeps_segments_apart(ident_log: Path, tmp: Path) -> None:
    rep = _json(armctl("analyze", str(ident_log), "--json"))
    groups = rep["groups"]
    assert "commanded" in rep["grouping"]
    # identification's paper points: segment 1 and segment 2 at five levels each, never
    # pooled with each other or with the protocol's other sweeps (single chambers, pairs, ...)
    paper = [g for g in groups if g["sweep"] == "identification"]
    assert len(paper) == 10
    assert {tuple(g["chambers"]) for g in paper} == {("s1c1",), ("s2c1",)}
    assert all(1 <= g["n"] <= 5 for g in paper)
    assert {g["sweep"] for g in groups} >= {"identification", "single-chamber", "pairs"}
    # at this speed a capture window may miss the 50 Hz tracker: such trials are skipped
    skipped = [w for w in rep["warnings"] if "skipped" in w]
    # each single-chamber trial is its own group (one per chamber and level), unless skipped
    # (a loaded machine skipped one: 71 groups)
    singles = [g for g in groups if g["sweep"] == "single-chamber"]
    skipped_singles = [w for w in skipped if w.startswith("single-chamber")]
    assert len(singles) == 6 * 12 - len(skipped_singles) and all(g["n"] == 1 for g in singles)
    assert sum(g["n"] for g in groups) == rep["n_trials"] == 200 - len(skipped) >= 178
    for g in paper:  # a group's trials are repetitions of one pose: they agree closely
        assert g["repeatability"]["rms_from_mean_mm"] < 5.0
    human = armctl("analyze", str(ident_log))
    assert human.returncode == 0
    rows80 = [
        ln
        for ln in human.stdout.splitlines()
        if re.search(r"│\s+80\s+│", ln) and ln.lstrip().startswith("identification")
    ]
    assert len(rows80) == 2 and "s1c1" in rows80[0] and "s2c1" in rows80[1]
    assert "grouped by what was commanded" in human.stdout


def test_analyze_segment_marker_compares_like_with_like(ident_log: Path) -> None:
    tip = _json(armctl("analyze", str(ident_log), "--json"))
    s1 = _json(armctl("analyze", str(ident_log), "--marker", "s1_end", "--json"))
    assert s1["predicted"] == "segment 1 end" and tip["predicted"] == "tip"
    # while segment 2 bends, segment 1 stays straight: its predicted end is the straight
    # segment 1 (76.1 mm + 8 mm dead section), wherever the tip goes
    s2_groups = [g for g in s1["groups"] if g["chambers"] == ["s2c1"]]
    assert len(s2_groups) == 5 + 12  # the paper's points and the single-chamber staircase
    for g in s2_groups:
        assert g["mean_predicted_mm"] == pytest.approx([0.0, 0.0, 84.1], abs=1.0)
    tips = [g["mean_predicted_mm"] for g in tip["groups"] if g["chambers"] == ["s2c1"]]
    assert all(np.linalg.norm(np.subtract(t, [0, 0, 84.1])) > 40 for t in tips)
    # the same marker against the same point: no 100 mm "error"
    assert max(g["mean_mm"] for g in s1["groups"]) < 20.0
    err = _error(armctl("analyze", str(ident_log), "--marker", "elbow"))
    assert "--marker" in err and "s<k>_end" in err


def test_analyze_plot_with_paper_values(ident_log: Path, tmp: Path) -> None:
    png = tmp / "fig6.png"
    rep = _json(armctl("analyze", str(ident_log), "--plot", str(png), "--paper", "--json"))
    assert rep["plot"] == str(png) and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert png.stat().st_size > 20_000


# -- 2. workspace reaches its extremes --
def test_workspace_includes_the_corners(tmp: Path) -> None:
    straight = _json(armctl_here("predict", "--pressures", "80,80,80,80,80,80", "--json"))
    for seed in ("0", "1"):
        ws = _json(armctl_here("workspace", "--samples", "3000", "--seed", seed, "--json"))
        assert ws["outer_reach_radius_mm"] == pytest.approx(straight["tip_mm"][2], abs=1e-9)
        ex = ws["extremes"]["outer_reach"]
        assert ex["pressures_kpa"] == [80.0] * 6
        assert ex["tip_mm"] == pytest.approx(straight["tip_mm"], abs=1e-9)
        assert (
            ws["sampling"]["corners"] == 64 and ws["uncertainty_mm"]["outer_reach_radius_mm"] == 0
        )
    human = armctl("workspace", "--samples", "3000")
    assert human.returncode == 0
    row = next(ln for ln in human.stdout.splitlines() if "radial reach" in ln)
    m = re.search(r"│\s*([\d.]+) \(\+-([\d.]+)\)", row)
    assert m, row  # printed with its uncertainty, to that precision
    value, unc = m.groups()
    assert len(value.partition(".")[2]) == len(unc.partition(".")[2])
    assert "80,80,80,80,80,80" in next(
        ln for ln in human.stdout.splitlines() if "outer reach" in ln
    )


# -- 3. user text is never rich markup --
def test_brackets_survive_dry_run_run_and_info(tmp: Path) -> None:
    proto = _tiny(tmp)
    dry = armctl("run", str(proto), "--dry-run")
    assert dry.returncode == 0, dry.stderr
    assert "[/] weird [rep 1/2]" in dry.stdout and "[red]cap[/red] [rep 1/2]" in dry.stdout
    out = tmp / "out[red].mcap"
    run = armctl("run", str(proto), "--time-scale", "0.2", "--out", str(out))
    assert run.returncode == 0, run.stderr
    assert "Traceback" not in run.stderr and f"log: {out}" in run.stdout
    info = armctl("info", str(out))
    assert info.returncode == 0 and str(out) in info.stdout
    assert "protocol tiny" in info.stdout


# -- 4. the dry run checks what the run checks --
@pytest.mark.parametrize(
    "args,field",
    [
        (["--backend", "faek"], "--backend: unknown backend 'faek'"),
        (["--backend", "itv0030"], "--port"),
        (["--backend-opt", "sed=3"], "--backend-opt: unknown option 'sed'"),
        (["--tracker", "fkae"], "--tracker: unknown tracker 'fkae'"),
        (["--backend", "faek", "--time-scale", "0.05"], "--backend: unknown backend 'faek'"),
    ],
)
def test_dry_run_validates_every_option(args: list[str], field: str) -> None:
    err = _error(armctl_here("run", str(PROTOCOLS / "demo.yaml"), "--dry-run", *args))
    assert field in err


def test_replay_dry_run_validates_options(demo_log: Path) -> None:
    assert "unknown backend" in _error(
        armctl_here("replay", str(demo_log), "--dry-run", "--backend", "faek")
    )
    assert "--tracker" in _error(
        armctl_here("replay", str(demo_log), "--dry-run", "--tracker", "x")
    )


# -- 6. default log names never collide --
def test_quick_runs_get_distinct_default_logs(tmp: Path) -> None:
    work = tmp / "names"
    work.mkdir()
    proto = _tiny(work, label="quick")
    cmd = [PY, "-m", "armctl", "run", str(proto), "--time-scale", "0.1", "-q", "--json"]
    procs = [
        subprocess.Popen(cmd, cwd=work, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        for _ in range(3)
    ]
    outs = []
    for p in procs:
        stdout, stderr = p.communicate(timeout=120)
        assert p.returncode == 0, stderr
        outs.append(json.loads(stdout)["out"])
    assert len(set(outs)) == 3
    for o in outs:
        assert re.fullmatch(r"runs/\d{8}T\d{6}\.\d{3}Z-tiny(-\d+)?\.mcap", o), o
        assert (work / o).stat().st_size > 1000


# -- 7. warnings reach the run, its log and its JSON --
def test_run_shows_the_dry_run_warnings(tmp: Path) -> None:
    from armctl.log.reader import open_log

    proto = tmp / "warn.yaml"
    proto.write_text(WARN)
    dry = _json(armctl("run", str(proto), "--dry-run", "--json"))
    assert len(dry["warnings"]) == 4
    assert "default slew limit of 100 kPa/s" in dry["warnings"][0]
    assert dry["limits"]["max_slew_kpa_s"] == 100 and dry["limits"]["max_slew_from"] == "rig"
    out = tmp / "warn.mcap"
    r = armctl("run", str(proto), "--time-scale", "0.2", "--json", "--out", str(out))
    res = _json(r)
    assert res["warnings"] == dry["warnings"]
    assert [ln for ln in r.stderr.splitlines() if ln.startswith("warning: ")] == [
        f"warning: {w}" for w in dry["warnings"]
    ]
    logged = [m for _t, _ns, m in open_log(out).iter_messages(["/log"]) if m["level"] == 3]
    assert [m["message"] for m in logged] == dry["warnings"]


# -- 8. JSON: ok everywhere, metadata as values --
def test_info_metadata_values_are_json_values(demo_log: Path) -> None:
    info = _json(armctl("info", str(demo_log), "--json"))
    run = info["metadata"]["run"]
    assert run["max_pressure_kpa"] == [100.0] * 6
    assert run["rate_hz"] == 100.0 and run["n_channels"] == 6
    assert isinstance(run["backend_description"], dict) and run["protocol"] == "demo"
    assert info["metadata"]["run_status"]["vented"] is True
    replay = _json(armctl("replay", str(demo_log), "--dry-run", "--json"))
    assert replay["ok"] is True


def _documented_keys(command: str) -> set[str]:
    """Top-level keys of ``command``'s row in docs/json.md."""
    doc = (ROOT / "docs" / "json.md").read_text()
    row = next(ln for ln in doc.splitlines() if ln.startswith(f"| `{command}` |"))
    keys = row.split("|")[2].strip().strip("`")
    keys = re.sub(r"\{[^}]*\}|\[\]|\([^)]*\)", "", keys)
    return {k.strip() for k in keys.split(",") if k.strip()}


def test_json_shapes_are_documented(demo_log: Path) -> None:
    cases = {
        "predict": ["predict", "--pressures", "40,0,0,0,50,0"],
        "reach": ["reach", "0", "0", "200"],
        "workspace": ["workspace", "--samples", "200"],
        "arm show": ["arm", "show"],
        "run --dry-run": ["run", str(PROTOCOLS / "demo.yaml"), "--dry-run"],
        "info": ["info", str(demo_log)],
        "replay --dry-run": ["replay", str(demo_log), "--dry-run"],
    }
    run = json.loads((demo_log.parent / "demo-result.json").read_text())
    assert run["ok"] is True and set(run) == _documented_keys("run")
    for name, args in cases.items():
        obj = _json(armctl(*args, "--json"))
        assert obj["ok"] is True, name  # "ok" on every success too
        assert set(obj) == _documented_keys(name), name


# -- 9. the README stands alone --
def test_readme_and_docs_stand_alone() -> None:
    texts = {p: p.read_text() for p in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]}
    for p, text in texts.items():
        assert "shared/reference" not in text and "facts.md" not in text, p
    readme = texts[ROOT / "README.md"]
    assert "3D-motion Soft Robotic Arm" in readme and "(docs/rig.md)" in readme
    assert "info runs/*-demo.mcap" not in readme
    rig = texts[ROOT / "docs" / "rig.md"]
    for fact in ("counter-clockwise from +x", "centre of curvature", "u_x", "117.2 mm"):
        assert fact in rig


# -- 10-12. plots --
def test_calibrate_and_workspace_plots(ident_log: Path, tmp: Path) -> None:
    fig5 = tmp / "fig5.png"
    _json(
        armctl(
            # --force: at 1/100 of the time a capture may be unsettled, and the held-out check
            # may then refuse (exit 1, nothing written); the plots are what is tested here
            "calibrate",
            str(ident_log),
            "-o",
            str(tmp / "cal.yaml"),
            "--plot",
            str(fig5),
            "--json",
            "--force",
        )
    )
    ws = tmp / "ws.png"
    _json(armctl("workspace", "--samples", "2000", "--plot", str(ws), "--json"))
    for png in (fig5, ws):
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000


def test_fig5_curve_is_the_models_pchip(tmp: Path, monkeypatch) -> None:
    """The drawn curve between two knots is the model's interpolant, not a straight line."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from armctl.analysis.calibration_fit import CurveFit, SegmentFit, plot_fits
    from armctl.model.calibration import Curve

    x = np.array([0.0, 40, 50, 60, 70, 80])
    y = np.array([76.1, 80.0, 83.0, 90.0, 100.0, 117.2])
    fields = CurveFit.__dataclass_fields__
    kw = {k: None for k in fields}
    kw.update(pressure_kpa=x, length_mm=y, data_pressure_kpa=x, data_length_mm=y)
    curve = CurveFit(**{k: v for k, v in kw.items() if k in fields})
    captured = {}
    monkeypatch.setattr(plt, "close", lambda fig: captured.setdefault("fig", fig))
    plot_fits([SegmentFit(1, 76.1, curve, curve)], str(tmp / "f5.png"))
    fig = captured["fig"]
    assert "PCHIP" in fig._suptitle.get_text()
    line = next(ln for ln in fig.axes[0].get_lines() if len(ln.get_xdata()) > 50)
    xs, ys = np.asarray(line.get_xdata()), np.asarray(line.get_ydata())
    np.testing.assert_allclose(ys, Curve(x, y)(xs), atol=1e-9)
    mid = (xs > 0) & (xs < 40)
    straight = np.interp(xs[mid], x, y)
    assert np.abs(ys[mid] - straight).max() > 0.05


# -- smaller --
def test_replay_quiet_and_window_message(demo_log: Path, tmp: Path) -> None:
    r = armctl("replay", str(demo_log), "-q", "--out", str(tmp / "rq.mcap"))
    assert r.returncode == 0, r.stderr
    err = _error(armctl("replay", str(demo_log), "--dry-run", "--start", "100"))
    assert "None" not in err and "the log's end" in err


def test_predict_only_refuses_what_it_cannot_use(demo_log: Path, tmp: Path) -> None:
    arm = ROOT / "armctl" / "data" / "default_arm.yaml"
    base = [
        "replay",
        str(demo_log),
        "--predict-only",
        "--arm",
        str(arm),
        "--out",
        str(tmp / "p.mcap"),
    ]
    assert "--rate" in _error(armctl(*base, "--rate", "2"))
    assert "--backend" in _error(armctl(*base, "--backend", "itv0030"))


def test_arm_show_is_not_cut(tmp: Path) -> None:
    long_dir = tmp / ("a-rather-long-folder-name-for-the-lab-arm-files" * 2)
    long_dir.mkdir()
    arm = long_dir / "my-calibrated-arm-from-the-identification-run.yaml"
    shutil.copy(ROOT / "armctl" / "data" / "default_arm.yaml", arm)
    r = armctl("arm", "show", "--arm", str(arm))
    assert r.returncode == 0 and str(arm) in r.stdout


def test_calibrate_names_the_protocol_it_needs(demo_log: Path, tmp: Path) -> None:
    err = _error(armctl("calibrate", str(demo_log), "-o", str(tmp / "never.yaml")))
    assert "identification.yaml" in err and "protocol demo" in err
    assert not (tmp / "never.yaml").exists()


def test_import_markers_refuses_duplicate_rows(demo_log: Path, tmp: Path) -> None:
    csv = tmp / "dup.csv"
    csv.write_text("time_s,marker,x_mm,y_mm,z_mm\n0.0,tip,0,0,1\n0.0,s1_end,0,0,1\n0.0,tip,0,0,2\n")
    err = _error(armctl("import-markers", str(demo_log), str(csv), "-o", str(tmp / "dup.mcap")))
    assert f"{csv}:4:" in err and "line 2" in err
    assert not (tmp / "dup.mcap").exists()


def test_emulate_stops_quickly_on_sigterm() -> None:
    p = subprocess.Popen(
        [PY, "-m", "armctl", "emulate", "--pty"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert p.stdout.readline().startswith("/dev/")
        t0 = time.monotonic()
        p.send_signal(signal.SIGTERM)
        assert p.wait(timeout=10) == 0
        assert time.monotonic() - t0 < 1.0  # was over 1 s; about 0.01 s now (generous bound)
        assert "stopped" in p.stderr.read()
    finally:
        if p.poll() is None:
            p.kill()


# -- property: user text passes through every command's text output unchanged --
from hypothesis import example, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

PRINTABLE = st.characters(
    codec="utf-8", categories=("L", "M", "N", "P", "S", "Zs"), max_codepoint=0xFFFF
)
# rich markup lookalikes mixed into ordinary text, so brackets come up in most examples
MARKUP = st.sampled_from(["[", "]", "[/]", "[red]", "[/red]", "[bold]", "[rep 1/2]", "\\", ":"])


def _texts(chars, max_size: int):
    pieces = st.lists(st.one_of(MARKUP, st.text(chars, min_size=1, max_size=6)), max_size=6)
    return st.one_of(pieces.map("".join), st.text(chars, max_size=max_size))


LABELS = _texts(PRINTABLE, 30).filter(lambda s: s.strip() == s and 0 < len(s) <= 40)
NAMES = _texts(
    st.characters(
        codec="utf-8",
        categories=("L", "N", "P", "S", "Zs"),
        max_codepoint=0xFFFF,
        exclude_characters="/",
    ),
    24,
).filter(lambda s: s.strip() == s and 0 < len(s) <= 40 and "/" not in s and s not in (".", ".."))


@pytest.fixture(scope="module")
def cli():
    from typer.testing import CliRunner

    from armctl.cli.main import build_app

    app, runner = build_app(), CliRunner()

    def invoke(*args: str) -> str:
        r = runner.invoke(app, list(args))
        assert r.exit_code == 0, (args, r.output, r.exception)
        return r.stdout

    return invoke


@settings(max_examples=15)
@given(label=LABELS, name=NAMES)
@example(label="[/] weird", name="out[red]")
def test_printable_labels_and_paths_come_through_unchanged(
    cli, demo_log: Path, tmp: Path, label: str, name: str
) -> None:
    work = tmp / "props"
    work.mkdir(exist_ok=True)
    # a protocol label (YAML double-quoted, JSON escapes are valid YAML) in the dry run
    proto = work / "label.yaml"
    proto.write_text(TINY.format(label=json.dumps(label)))
    assert label in cli("run", str(proto), "--dry-run")
    # paths: a log, an arm file and a new log with that name
    log = work / f"{name}.mcap"
    shutil.copy(demo_log, log)
    arm = work / f"{name}.yaml"
    shutil.copy(ROOT / "armctl" / "data" / "default_arm.yaml", arm)
    assert str(log) in cli("info", str(log))
    assert str(log) in cli("replay", str(log), "--dry-run")
    assert str(arm) in cli("arm", "show", "--arm", str(arm))
    assert str(arm) in cli("predict", "--pressures", "10,0,0,0,0,0", "--arm", str(arm))
    csv = work / "m.csv"
    csv.write_text("time_s,marker,x_mm,y_mm,z_mm\n0.0,tip,0,0,1\n")
    out = work / f"{name}-markers.mcap"
    out.unlink(missing_ok=True)
    assert str(out) in cli("import-markers", str(log), str(csv), "-o", str(out))
