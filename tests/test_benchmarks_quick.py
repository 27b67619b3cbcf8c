"""Every benchmark runs in its quick mode, so none rots unnoticed (bench_replay.py once
crashed on a renamed report key, found only when someone ran it).

Each ``benchmarks/bench_*.py`` is found by glob (benchmarks added later are included) and
run as ``python bench_x.py --quick`` in a subprocess of this interpreter (the venv's), two
at a time: it must exit 0, print no traceback and print its figures. These are smoke runs:
the figures of a quick run on a loaded machine mean nothing and are not judged here.

The benchmarks start on pool threads while this worker goes on with other tests, some of
which change ``os.environ`` (an in-process ``armctl`` sets ``OPENBLAS_NUM_THREADS``; test
helpers set and restore variables). A child started with the parent's live environment
(``env=None``: ``execv`` reads the C ``environ`` array in the shared memory of a vfork) can
find that array reallocated under it, and its exec fails with EFAULT, "Bad address" (a CI
run failed so; a thread spawning beside a thread calling ``setenv`` fails about one spawn in
two). Each benchmark gets a copy of the environment taken before the pool starts.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BENCHMARKS = sorted((ROOT / "benchmarks").glob("bench_*.py"))
TIMEOUT_S = 120  # per benchmark: a hang fails instead of blocking the suite
NUMBER = re.compile(r"(?<![\w.])[-+]?\d+(?:[.,]\d+)*(?:\.\d+)?(?:e[-+]?\d+)?")


def _run(script: Path, env: dict[str, str]) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(script), "--quick"],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=TIMEOUT_S,
    )


@pytest.fixture(scope="module")
def runs(request) -> dict[str, Future]:
    """The selected benchmarks, started together on two workers (several of them mostly
    wait on the wall clock: runs at real time, serial lines paced at the baud rate)."""
    here = request.module.__name__
    wanted = [
        item.callspec.params["script"]
        for item in request.session.items
        if item.module.__name__ == here and hasattr(item, "callspec")
    ]
    env = dict(os.environ)  # a snapshot: see the module's docstring
    pool = ThreadPoolExecutor(2)
    futures = {s.name: pool.submit(_run, s, env) for s in wanted}
    yield futures
    pool.shutdown(wait=True, cancel_futures=True)


def test_every_benchmark_is_found() -> None:
    names = {p.name for p in BENCHMARKS}
    assert {"bench_replay.py", "bench_runner.py", "bench_vision.py"} <= names


@pytest.mark.parametrize("script", BENCHMARKS, ids=lambda p: p.stem)
def test_benchmark_quick_mode_runs_and_prints_its_figures(script: Path, runs) -> None:
    assert "--quick" in script.read_text(), f"{script.name} has no --quick mode"
    r = runs[script.name].result()
    tail = (r.stderr or "")[-2000:]
    assert r.returncode == 0, f"{script.name} --quick: exit {r.returncode}\n{tail}"
    assert "Traceback" not in r.stderr, tail
    lines = [ln for ln in r.stdout.splitlines() if NUMBER.search(ln)]
    assert len(lines) >= 2, f"{script.name} --quick printed no figures:\n{r.stdout[-1000:]}"
    figures = [m for ln in lines for m in NUMBER.findall(ln)]
    assert len(figures) >= 3, r.stdout[-1000:]
