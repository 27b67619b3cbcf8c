"""A plain ``armctl replay LOG --predict-only`` line is read without typer
(armctl.cli.replay_fast): the same log and result as typer's line, the same refusals."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from _analysis_helpers import ROOT, synthetic_log

from armctl.cli.main import build_app
from armctl.cli.replay_fast import fast_args, fast_main
from armctl.log.reader import open_log
from armctl.predict import PREDICTION_TOPICS

ARM = str(ROOT / "armctl" / "data" / "default_arm.yaml")


@pytest.fixture(scope="module")
def log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    p = tmp_path_factory.mktemp("src") / "run.mcap"
    synthetic_log(p, n_samples=600, max_pressure_kpa=60.0)
    return p


def test_only_a_plain_predict_only_line_is_read_without_typer() -> None:
    got = fast_args(["replay", "a.mcap", "--predict-only", "--arm=x.yaml", "--json", "-q"])
    assert got == {
        "log": Path("a.mcap"), "predict_only": True, "arm": Path("x.yaml"), "out": None,
        "visual_rate": None, "force": False, "as_json": True, "quiet": True,
    }  # fmt: skip
    got = fast_args(["replay", "--visual-rate", "20", "a.mcap", "--predict-only", "--force"])
    assert got is not None and got["visual_rate"] == 20.0 and got["force"]
    for odd in (
        ["replay", "a.mcap"],  # a replay on the rig: typer's
        ["replay", "a.mcap", "--arm", "x.yaml"],
        ["replay", "a.mcap", "--predict-only", "--rate", "2"],  # typer refuses it
        ["replay", "a.mcap", "--predict-only", "--live"],
        ["replay", "a.mcap", "--predict-only", "--visual-rate", "fast"],
        ["replay", "a.mcap", "--predict-only", "--predict-only"],
        ["replay", "--help"],
        ["replay"],
        ["predict", "a.mcap", "--predict-only"],
    ):
        assert fast_args(odd) is None, odd


def test_fast_and_typer_lines_write_the_same_predictions(log, tmp_path, capsys) -> None:
    line = ["replay", str(log), "--predict-only", "--arm", ARM, "--json"]
    fast_main(fast_args([*line, "--out", str(tmp_path / "fast.mcap")]))
    fast = json.loads(capsys.readouterr().out)
    build_app("armctl.cli.replay_cmd")(
        args=[*line, "--out", str(tmp_path / "typer.mcap")], prog_name="armctl",
        standalone_mode=False,
    )  # fmt: skip
    slow = json.loads(capsys.readouterr().out)
    for res in (fast, slow):
        for key in ("elapsed_s", "samples_per_s", "out"):
            res.pop(key)
    assert fast == slow and fast["samples"] == 600
    a, b = open_log(tmp_path / "fast.mcap"), open_log(tmp_path / "typer.mcap")
    got = [(m.topic, m.log_time_ns, m.data) for m in a.iter_raw(PREDICTION_TOPICS)]
    assert got == [(m.topic, m.log_time_ns, m.data) for m in b.iter_raw(PREDICTION_TOPICS)]
    assert len(got) > 600


def _main(args: list[str]) -> subprocess.CompletedProcess:
    """``armctl.cli.main.main(args)`` in a fresh interpreter; stderr's last line says the
    exit code and which of typer and its kin were imported."""
    code = (
        "import sys\nfrom armctl.cli.main import main\ntry:\n"
        f"    main({args!r})\nexcept SystemExit as e:\n    code = e.code\n"
        "print(code, sorted(m for m in ('typer', 'click', 'rich') if m in sys.modules), "
        "file=sys.stderr)"
    )
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)


def test_a_plain_line_never_imports_typer_and_refuses_as_typer_does(log, tmp_path) -> None:
    out = tmp_path / "p.mcap"
    r = _main(["replay", str(log), "--predict-only", "--arm", ARM, "--out", str(out), "--json"])
    assert json.loads(r.stdout)["samples"] == 600, r.stderr
    assert r.stderr.strip().splitlines()[-1] == "0 []"
    # bad input: one line, exit 2, nothing written (the same words as typer's branch)
    for args, needle in (
        ([], "needs --arm FILE"),
        (["--arm", ARM, "--out", str(log)], "must not be the source log"),
        (["--arm", ARM, "--out", str(out)], "exists"),  # no replacing without --force
        (["--arm", str(tmp_path / "none.yaml"), "--out", str(tmp_path / "q.mcap")], "none.yaml"),
    ):
        r = _main(["replay", str(log), "--predict-only", *args, "--json"])
        lines = r.stderr.strip().splitlines()
        assert lines[-1] == "2 []", r.stderr
        assert len(lines) == 2 and lines[0].startswith("armctl: error:") and needle in lines[0]
        assert json.loads(r.stdout)["exit_code"] == 2 and "Traceback" not in r.stderr
    assert not (tmp_path / "q.mcap").exists()


def test_the_fast_table_is_typers_replay_command() -> None:
    """Every spelling the fast path reads is the typer option of the same name, kind and
    default (a flag: a typer flag), and its positional is typer's argument: the two cannot
    drift apart."""
    import inspect

    import typer

    from armctl.cli import replay_fast

    cmd = typer.main.get_command(build_app("armctl.cli.replay_cmd")).commands["replay"]
    by_opt = {o: p for p in cmd.params for o in p.opts}
    kinds = {n: a.annotation for n, a in inspect.signature(cmd.callback).parameters.items()}
    for spelling, (name, kind, default) in replay_fast._OPTIONS.items():
        p = by_opt[spelling]
        assert (p.name, p.default, p.is_flag) == (name, default, False), spelling
        assert kinds[name] in (kind, kind.__name__), spelling
    for spelling, name in replay_fast._FLAGS.items():
        p = by_opt[spelling]
        assert (p.name, p.default, p.is_flag) == (name, False, True), spelling
    args = [p for p in cmd.params if isinstance(p, typer.core.TyperArgument)]
    assert [p.name for p in args] == ["log"]


def test_a_bad_arm_file_is_said_before_a_bad_log(tmp_path) -> None:
    """The arm file is validated on a thread while the log is read: its error comes first,
    as when the two were read one after the other; then the log's; nothing is written."""
    bad_arm = tmp_path / "bad_arm.yaml"
    bad_arm.write_text("segments: 3\n")
    not_a_log = tmp_path / "notes.mcap"
    not_a_log.write_text("not an MCAP file\n")
    for log, arm, needle in (
        (not_a_log, bad_arm, "bad_arm.yaml"),
        (not_a_log, ARM, "notes.mcap"),
    ):
        out = tmp_path / "p.mcap"
        r = _main(["replay", str(log), "--predict-only", "--arm", str(arm), "--out", str(out)])
        lines = r.stderr.strip().splitlines()
        assert lines[-1] == "2 []" and len(lines) == 2 and needle in lines[0], r.stderr
        assert not out.exists()
