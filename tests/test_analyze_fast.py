"""A plain ``armctl analyze LOG --json`` line is read without typer (armctl.cli.analyze_fast):
the same report as typer's line, the same refusals, typer never imported."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from _analysis_helpers import PROTOCOLS, ROOT, run_protocol

from armctl.cli.analyze_fast import fast_args, fast_main
from armctl.cli.main import build_app


@pytest.fixture(scope="module")
def log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A short S-motion run on the fake rig: predictions and markers to analyse."""
    d = tmp_path_factory.mktemp("src")
    text = (PROTOCOLS / "s-motion.yaml").read_text()
    text = text.replace("levels_kpa: [40, 50, 60, 70, 80]", "levels_kpa: [40, 80]")
    (d / "s.yaml").write_text(text.replace("repetitions: 5", "repetitions: 1"))
    assert run_protocol(d / "s.yaml", d / "s.mcap", time_scale=0.02).exit_code == 0
    return d / "s.mcap"


def test_only_a_plain_json_line_is_read_without_typer() -> None:
    got = fast_args(["analyze", "a.mcap", "--json", "--window-s=0.3", "--marker", "s1_end"])
    assert got == {
        "log": Path("a.mcap"), "plot": None, "window_s": 0.3, "marker": "s1_end",
        "paper": False, "force": False, "as_json": True,
    }  # fmt: skip
    got = fast_args(["analyze", "--plot", "f.png", "a.mcap", "--paper", "--force", "--json"])
    assert got is not None and got["plot"] == Path("f.png") and got["paper"] and got["force"]
    for odd in (
        ["analyze", "a.mcap"],  # the human table: typer's
        ["analyze", "a.mcap", "--json", "--window-s", "wide"],
        ["analyze", "a.mcap", "--json", "--json"],
        ["analyze", "a.mcap", "b.mcap", "--json"],
        ["analyze", "a.mcap", "--json", "--rate", "2"],
        ["analyze", "--json"],
        ["analyze", "--help"],
        ["calibrate", "a.mcap", "--json"],
    ):
        assert fast_args(odd) is None, odd


def _typer(args: list[str]) -> None:
    build_app("armctl.cli.analysis_cmds")(args=args, prog_name="armctl", standalone_mode=False)


def test_fast_and_typer_lines_give_the_same_report(log, capsys) -> None:
    line = ["analyze", str(log), "--json", "--window-s", "0.25"]
    fast_main(fast_args(line))
    fast = json.loads(capsys.readouterr().out)
    _typer(line)
    slow = json.loads(capsys.readouterr().out)
    for rep in (fast, slow):
        rep.pop("elapsed_s")
    assert fast == slow and fast["ok"] and fast["n_trials"] > 0 and fast["window_s"] == 0.25


def test_a_refusal_is_one_line_and_typer_is_never_imported(log, tmp_path) -> None:
    code = (
        "import sys; from armctl.cli.main import main; sys.argv = ['armctl', *sys.argv[1:]]\n"
        "try:\n    main(sys.argv[1:])\nfinally:\n    print('typer' in sys.modules, file=sys.stderr)"
    )
    ok = subprocess.run(
        [sys.executable, "-c", code, "analyze", str(log), "--json"],
        capture_output=True, text=True, cwd=ROOT,
    )  # fmt: skip
    assert ok.returncode == 0 and json.loads(ok.stdout)["ok"], ok.stderr
    assert ok.stderr.strip().splitlines()[-1] == "False"
    bad = subprocess.run(
        [sys.executable, "-c", code, "analyze", str(tmp_path / "none.mcap"), "--json"],
        capture_output=True, text=True, cwd=ROOT,
    )  # fmt: skip
    assert bad.returncode == 2 and json.loads(bad.stdout)["ok"] is False
    assert "no such file" in bad.stderr and "Traceback" not in bad.stderr
    assert bad.stderr.strip().splitlines()[-1] == "False"
