"""``armctl info``: through typer's CliRunner on register(), and as a subprocess."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
import typer
from _log_helpers import write_sample_log
from test_log_reader import kill9_log
from typer.testing import CliRunner

from armctl.cli.info_cmd import NOT_FINISHED, register
from armctl.errors import InputError


def _app() -> typer.Typer:
    app = typer.Typer()
    register(app)

    @app.command("noop")  # a second command keeps typer in multi-command mode
    def _noop() -> None:
        pass

    return app


def _info_json(path) -> dict:
    r = CliRunner().invoke(_app(), ["info", str(path), "--json"])
    assert r.exit_code == 0, r.output
    lines = r.stdout.strip().splitlines()
    assert len(lines) == 1  # one JSON object
    return json.loads(lines[0])


@pytest.fixture(scope="module")
def full_log(tmp_path_factory):
    p = tmp_path_factory.mktemp("info") / "run.mcap"
    return p, write_sample_log(p, 250)


def test_info_json_on_a_complete_log(full_log):
    p, w = full_log
    info = _info_json(p)
    assert info["ok"] is True and info["complete"] is True and info["truncated"] is False
    assert info["error"] is None and info["recovered"] is None
    assert info["duration_s"] == pytest.approx(2.49)
    assert info["start_ns"] == w["start_ns"] and info["end_ns"] == w["end_ns"]
    assert info["start_utc"].startswith("2027-01-15T")
    topics = {t["topic"]: t for t in info["topics"]}
    assert {k: v["count"] for k, v in topics.items()} == w["counts"]
    assert topics["/pressure/command"]["schema"] == "armctl.PressureCommand"
    assert topics["/pressure/command"]["rate_hz"] == pytest.approx(100.0)
    assert topics["/prediction/backbone"]["rate_hz"] == pytest.approx(10.0)
    assert topics["/never/written"]["rate_hz"] is None
    assert info["message_count"] == sum(w["counts"].values())
    assert info["protocol"] == "demo" and info["backend"] == "fake"
    assert info["exit_code"] == 0 and info["exit_status"] == "0 (done)"
    assert {a["name"]: a["size_bytes"] for a in info["attachments"]} == {
        k: len(v[0]) for k, v in w["attachments"].items()
    }
    # metadata strings come back as the JSON values they hold (numbers, lists, ...)
    from armctl.cli.info_cmd import meta_value

    assert info["metadata"]["run"] == {k: meta_value(v) for k, v in w["metadata"]["run"].items()}


def test_info_human_output(full_log):
    p, _ = full_log
    r = CliRunner().invoke(_app(), ["info", str(p)])
    assert r.exit_code == 0, r.output
    out = r.stdout
    assert "complete" in out and "TRUNCATED" not in out
    assert "/prediction/backbone" in out and "foxglove.SceneUpdate" in out
    assert "exit status 0 (done)" in out and "protocol/demo.yaml" in out


def test_info_on_a_kill_9_log(tmp_path):
    p = kill9_log(tmp_path)
    info = _info_json(p)
    assert info["truncated"] is True and info["complete"] is False and info["error"]
    assert info["exit_status"] == NOT_FINISHED and info["exit_code"] is None
    rec = info["recovered"]
    assert rec["time_span_s"] >= 1.0 and rec["messages"] >= 200
    n_cmd, n_tip = rec["per_topic"]["/pressure/command"], rec["per_topic"]["/prediction/tip"]
    assert n_cmd >= 100 and n_cmd - 1 <= n_tip <= n_cmd
    assert info["protocol"] == "demo"
    assert [a["name"] for a in info["attachments"]] == ["protocol/demo.yaml"]
    r = CliRunner().invoke(_app(), ["info", str(p)])
    assert r.exit_code == 0 and "TRUNCATED" in r.stdout and "recovered" in r.stdout
    # the same through the real entry point, as a user runs it
    s = subprocess.run(
        [sys.executable, "-m", "armctl", "info", str(p), "--json"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert s.returncode == 0, s.stderr
    obj = json.loads(s.stdout)
    assert obj["truncated"] is True and obj["recovered"] == rec


def test_info_truncated_after_run_status_still_reports_the_exit(full_log, tmp_path):
    p, _ = full_log
    data = p.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[:-30])  # footer lost, run_status (before the summary) kept
    info = _info_json(cut)
    assert info["truncated"] is True and info["exit_code"] == 0


def test_info_rejects_non_mcap_and_missing_files(tmp_path):
    bad = tmp_path / "notes.mcap"
    bad.write_text("not a log\n")
    r = CliRunner().invoke(_app(), ["info", str(bad)])
    assert isinstance(r.exception, InputError) and "not an MCAP file" in str(r.exception)
    r = CliRunner().invoke(_app(), ["info", str(tmp_path / "missing.mcap"), "--json"])
    assert isinstance(r.exception, InputError) and "no such file" in str(r.exception)


@pytest.mark.parametrize("which", ["missing", "not-mcap"])
def test_info_subprocess_bad_input_is_one_line_exit_2(tmp_path, which):
    p = tmp_path / "x.mcap"
    if which == "not-mcap":
        p.write_bytes(b"\x00" * 64)
    s = subprocess.run(
        [sys.executable, "-m", "armctl", "info", str(p)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert s.returncode == 2
    lines = [ln for ln in s.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and str(p) in lines[0] and "Traceback" not in s.stderr, s.stderr


def test_info_subprocess_on_a_complete_log(full_log):
    p, w = full_log
    s = subprocess.run(
        [sys.executable, "-m", "armctl", "info", str(p), "--json"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert s.returncode == 0, s.stderr
    obj = json.loads(s.stdout)
    assert obj["message_count"] == sum(w["counts"].values()) and obj["exit_code"] == 0
