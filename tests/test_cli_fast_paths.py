"""The typer-free fast paths (armctl/cli/main.py FAST_PATHS): every one is a command's word,
its module imports without typer, and it leaves --help, unknown options and other commands'
lines to typer (their own tests check what each one reads)."""

from __future__ import annotations

import importlib
import json
import os
import subprocess
import sys

import pytest

from armctl.cli.main import BLAS_THREADS, COMMAND_OF, FAST_PATHS


@pytest.mark.parametrize("word", sorted(FAST_PATHS))
def test_a_fast_path_leaves_odd_lines_to_typer(word) -> None:
    assert word in COMMAND_OF
    mod = importlib.import_module(FAST_PATHS[word])
    for line in ([word, "--help"], [word, "x", "--no-such-option-here"], ["no-such-command"], []):
        assert mod.fast_args(line) is None, (word, line)


def test_no_fast_path_module_imports_typer() -> None:
    code = (
        "import importlib, sys\n"
        "from armctl.cli.main import FAST_PATHS\n"
        "for m in FAST_PATHS.values():\n"
        "    importlib.import_module(m)\n"
        "print(sorted(m for m in ('typer', 'pydantic', 'rich') if m in sys.modules))"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0 and r.stdout.strip() == "[]", r.stderr


def test_one_blas_thread_unless_the_user_chose() -> None:
    from armctl.cli.main import one_blas_thread

    env: dict[str, str] = {}
    one_blas_thread(env)
    assert env == {"OPENBLAS_NUM_THREADS": "1"}
    for chosen in ({"OPENBLAS_NUM_THREADS": "4"}, {"OMP_NUM_THREADS": "3"}):
        env = dict(chosen)
        one_blas_thread(env)
        assert env == chosen  # the user's number stays, nothing added


def _threads_after_numpy(call: bool) -> int:
    code = (
        "import os\nfrom armctl.cli.main import one_blas_thread\n"
        + ("one_blas_thread()\n" if call else "")
        + "import numpy\nprint(len(os.listdir('/proc/self/task')))"
    )
    env = {k: v for k, v in os.environ.items() if k not in BLAS_THREADS}
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert r.returncode == 0, r.stderr
    return int(r.stdout)


@pytest.mark.skipif(not os.path.isdir("/proc/self/task"), reason="counts threads in /proc")
def test_numpy_starts_no_blas_threads_under_the_cli() -> None:
    assert _threads_after_numpy(call=True) == 1
    if (os.cpu_count() or 1) > 1:  # the control: OpenBLAS's own default, a thread per core
        assert _threads_after_numpy(call=False) > 1


PREDICT = [sys.executable, "-m", "armctl", "predict", "--json", "--pressures"]


def test_a_fast_command_ends_with_its_whole_output_and_its_code() -> None:
    """The fast path's end (no interpreter finalization): stdout whole, the exit code kept (0
    done, 2 invalid input, 1 when the reader of stdout has gone), never a traceback."""
    ok = subprocess.run([*PREDICT, "10,0,0,0,0,0"], capture_output=True, text=True)
    assert ok.returncode == 0 and json.loads(ok.stdout)["ok"], ok.stderr
    bad = subprocess.run([*PREDICT, "10,0"], capture_output=True, text=True)
    assert bad.returncode == 2 and json.loads(bad.stdout)["exit_code"] == 2
    assert len(bad.stderr.strip().splitlines()) == 1 and "Traceback" not in bad.stderr
    r, w = os.pipe()
    os.close(r)  # the reader is gone before a byte is written (as `| head -0`)
    try:
        gone = subprocess.run([*PREDICT, "10,0,0,0,0,0"], stdout=w, stderr=subprocess.PIPE)
    finally:
        os.close(w)
    assert gone.returncode == 1 and b"Traceback" not in gone.stderr, gone.stderr
