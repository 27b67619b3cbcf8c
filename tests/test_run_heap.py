"""The run's fixed malloc mmap threshold (armctl.runner.heap): set once, where glibc runs."""

from __future__ import annotations

import platform
import subprocess
import sys

GLIBC = sys.platform.startswith("linux") and platform.libc_ver()[0] == "glibc"


def test_the_threshold_is_set_once_per_process_on_glibc_and_left_alone_elsewhere() -> None:
    code = (
        "from armctl.runner import heap\n"
        "assert heap._done is False\n"
        f"assert heap.fix_mmap_threshold() is {GLIBC} and heap._done is {GLIBC}\n"
        f"assert heap.fix_mmap_threshold() is {GLIBC}\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr


def test_a_run_sets_it(tmp_path) -> None:
    code = (
        "from armctl.runner import heap\n"
        "from armctl.runner.execute import execute_protocol\n"
        f"r = execute_protocol('protocols/demo.yaml', out={str(tmp_path / 'd.mcap')!r}, "
        "time_scale=0.25, rate_hz=50, install_signals=False)\n"
        "assert r.exit_code == 0, r.reason\n"
        f"assert heap._done is {GLIBC}\n"
    )
    from _run_helpers import ROOT

    r = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=ROOT
    )
    assert r.returncode == 0, r.stderr
