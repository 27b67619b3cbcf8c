"""Cross-cutting CLI contract: every command offers --json, usage errors are one line, exit 2."""

from __future__ import annotations

import subprocess
import sys

import pytest
from typer.main import get_command

from armctl.cli.main import build_app

EXPECTED = {
    "predict",
    "reach",
    "workspace",
    "arm",
    "run",
    "info",
    "emulate",
    "ports",
    "replay",
    "analyze",
    "calibrate",
    "import-markers",
    "cameras",
}


def _leaf_commands():
    root = get_command(build_app())
    out = []
    for name, cmd in root.commands.items():
        if hasattr(cmd, "commands"):
            out += [(f"{name} {sub}", c) for sub, c in cmd.commands.items()]
        else:
            out.append((name, cmd))
    return out


def test_every_expected_command_exists():
    names = {n.split()[0] for n, _ in _leaf_commands()}
    assert names >= EXPECTED, f"missing: {sorted(EXPECTED - names)}"


@pytest.mark.parametrize(
    "name,cmd", _leaf_commands(), ids=lambda v: v if isinstance(v, str) else ""
)
def test_every_command_has_json(name, cmd):
    opts = {o for p in cmd.params for o in getattr(p, "opts", [])}
    assert "--json" in opts, f"armctl {name} has no --json"


def _armctl(*args):
    return subprocess.run(
        [sys.executable, "-m", "armctl", *args], capture_output=True, text=True, timeout=60
    )


def test_unknown_option_is_one_line_exit_2():
    r = _armctl("predict", "--no-such-flag")
    assert r.returncode == 2
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("armctl: error:"), r.stderr
    assert "Traceback" not in r.stderr


def test_json_error_shape():
    r = _armctl("predict", "--pressures", "1,2", "--json")
    assert r.returncode == 2
    import json

    obj = json.loads(r.stdout.strip().splitlines()[-1])
    assert obj["ok"] is False and obj["exit_code"] == 2 and obj["error"]


def test_version():
    r = _armctl("--version")
    assert r.returncode == 0 and r.stdout.startswith("armctl ")
