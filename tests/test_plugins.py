"""Backends, cameras and trackers from other packages (entry points): a real pip install of
a tiny plugin package (tests/data/armctl-tinydaq) into a temporary target, then a protocol
run with its backend."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from armctl.errors import InputError
from armctl.plugins import Registry

ROOT = Path(__file__).resolve().parents[1]
PLUGIN = Path(__file__).parent / "data" / "armctl-tinydaq"


@pytest.fixture(scope="module")
def plugin_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    target = tmp_path_factory.mktemp("plugin-site")
    src = tmp_path_factory.mktemp("plugin-src") / PLUGIN.name  # builds leave files beside it
    shutil.copytree(PLUGIN, src)
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "install",
            "--quiet",
            "--no-deps",
            "--no-build-isolation",
            "--no-index",
            "--target",
            str(target),
            str(src),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    return target


def _armctl(plugin_path: Path, *args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(plugin_path), str(ROOT)])}
    return subprocess.run(
        [sys.executable, "-m", "armctl", *args],
        capture_output=True,
        text=True,
        env=env,
        cwd=ROOT,
        timeout=120,
    )


def test_a_protocol_runs_on_a_plugin_backend(plugin_path: Path, tmp_path: Path) -> None:
    out = tmp_path / "run.mcap"
    r = _armctl(
        plugin_path,
        "run",
        "protocols/demo.yaml",
        "--backend",
        "tinydaq",
        "--backend-opt",
        "gain=0.5",
        "--tracker",
        "tinytrack",
        "--time-scale",
        "1",
        "--rate",
        "20",
        "--out",
        str(out),
        "--json",
        "-q",
    )
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout)
    assert rep["ok"] and rep["samples"] > 100 and rep["vented"]
    from armctl.log.reader import open_log

    log = open_log(out)
    run = log.metadata()["run"]
    assert run["backend"] == "tinydaq" and '"gain":0.5' in run["backend_description"].replace(
        " ", ""
    )
    meas = [o["kpa"] for _, _, o in log.iter_messages("/pressure/measured")]
    cmd = [o["kpa"] for _, _, o in log.iter_messages("/pressure/command")]
    # the plugin's physics: half of the remaining step per sample
    assert meas[5][0] == pytest.approx(0.5 * meas[4][0] + 0.5 * cmd[5][0])


def test_plugin_errors_are_input_errors(plugin_path: Path) -> None:
    r = _armctl(
        plugin_path,
        "run",
        "protocols/demo.yaml",
        "--backend",
        "tinydaq",
        "--backend-opt",
        "gain=7",
        "--out",
        "/nonexistent-dir/x.mcap",
        "--json",
    )
    assert r.returncode == 2 and "gain" in r.stderr and "Traceback" not in r.stderr
    r = _armctl(plugin_path, "run", "protocols/demo.yaml", "--backend", "nosuch", "--json")
    assert r.returncode == 2 and "tinydaq" in r.stderr  # installed plugins are listed


def test_registry_names_builtins_and_loads_lazily() -> None:
    reg = Registry("armctl.no-such-group", {"x": "json:dumps"}, what="thing", field="--thing")
    assert reg.names() == ["x"] and "x" in reg and "y" not in reg
    import json as j

    assert reg.load("x") is j.dumps
    with pytest.raises(InputError, match="unknown thing 'y'"):
        reg.load("y")
