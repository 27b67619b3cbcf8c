"""Truncated and corrupt logs: a partial replay that says what it skipped, or one clear
input error (exit 2) -- never a traceback."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from _analysis_helpers import injected_log, synthetic_log

from armctl.analysis.analyze import analyze_log
from armctl.analysis.logdata import load_run
from armctl.errors import EXIT_INVALID, InputError
from armctl.replay.drive import replay_log
from armctl.runner.clock import VirtualClock


@pytest.fixture(scope="module")
def complete(tmp_path_factory: pytest.TempPathFactory) -> Path:
    p = tmp_path_factory.mktemp("corrupt") / "full.mcap"
    # several chunks, so that a cut leaves some complete ones
    synthetic_log(p, n_samples=6000, shape="steps", measured=False, chunk_size=64 * 1024)
    return p


def _cut(src: Path, dst: Path, frac: float) -> Path:
    data = src.read_bytes()
    dst.write_bytes(data[: int(len(data) * frac)])
    return dst


def test_truncated_log_replays_what_it_holds(complete: Path, tmp_path: Path) -> None:
    cut = _cut(complete, tmp_path / "cut.mcap", 0.6)
    data, _ = load_run(cut, want_measured=False)
    assert data.truncated and 0 < len(data.command) < 6000
    rep = replay_log(
        cut,
        rate=10.0,
        out=tmp_path / "r.mcap",
        tracker="none",
        predict=False,
        time_source=VirtualClock(),
        install_signals=False,
    )
    assert rep["exit_code"] == 0
    assert rep["samples"] == len(data.command)
    sk = rep["skipped"]
    assert sk["truncated"] and sk["error"]
    assert sk["samples_after_last"] == 6000 - len(data.command)
    assert "safe-state" in " ".join(sk["notes"])  # the source's final zero command is lost
    dry = replay_log(cut, dry_run=True)
    assert dry["skipped"]["truncated"] and dry["n_samples"] == len(data.command)


def test_truncated_log_analysis_warns(tmp_path: Path) -> None:
    full = tmp_path / "inj.mcap"
    injected_log(full, chunk_size=8 * 1024)
    cut = _cut(full, tmp_path / "cut.mcap", 0.6)
    rep = analyze_log(cut)
    assert rep["truncated"] and any("truncated" in w for w in rep["warnings"])
    assert 0 < rep["n_trials"] < 12


@pytest.mark.parametrize("content", [b"", b"time_s,marker\n0,tip\n", b"\x89MCAP0\r\n"])
def test_not_a_log_is_input_error(tmp_path: Path, content: bytes) -> None:
    p = tmp_path / "bad.mcap"
    p.write_bytes(content)
    with pytest.raises(InputError) as e:
        replay_log(p, dry_run=True)
    assert e.value.exit_code == EXIT_INVALID
    assert str(p) in str(e.value)
    with pytest.raises(InputError):
        analyze_log(p)


def test_missing_file_is_input_error(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="no such file"):
        replay_log(tmp_path / "nope.mcap", dry_run=True)


@pytest.mark.parametrize("where", [0.3, 0.5, 0.8])
def test_garbage_inside_gives_partial_replay_or_input_error(
    complete: Path, tmp_path: Path, where: float
) -> None:
    data = bytearray(complete.read_bytes())
    i = int(len(data) * where)
    rng = np.random.default_rng(int(where * 10))
    data[i : i + 200] = rng.integers(0, 256, 200, dtype=np.uint8).tobytes()
    p = tmp_path / "garbled.mcap"
    p.write_bytes(bytes(data))
    try:
        rep = replay_log(p, dry_run=True)
    except InputError as e:
        assert e.exit_code == EXIT_INVALID
        return
    assert rep["n_samples"] > 0
