"""A log that cannot be written (file-size limit, full disk): the run ends through the safe
state, exit 1, the first stderr line says so and why, no thread tracebacks, and what reached
the disk is readable by `armctl info`. Frame files on a full disk are dropped with a warning,
the run goes on."""

from __future__ import annotations

import contextlib
import json
import resource
import subprocess
from collections.abc import Iterator
from pathlib import Path

from _camera_helpers import write_protocol
from _run_helpers import PROTOCOLS, PY, ROOT

from armctl.cli.info_cmd import log_info
from armctl.log.reader import open_log


def _limited(limit: int):
    def set_limit() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    return set_limit


def _run(args: list[str], limit: int | None = None, cwd: Path = ROOT):
    return subprocess.run(
        [PY, "-m", "armctl", *args],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=cwd,
        preexec_fn=None if limit is None else _limited(limit),
    )


def _check_failed_run(r: subprocess.CompletedProcess, out: Path, why: str) -> None:
    assert r.returncode == 1, r.stderr
    first = r.stderr.splitlines()[0]
    assert first.startswith(f"armctl: error: the log {out} could not be written: {why}"), first
    assert "Traceback" not in r.stderr and "Exception in thread" not in r.stderr, r.stderr
    res = json.loads(r.stdout.strip().splitlines()[-1])
    assert res["vented"] is True and "could not be written" in res["reason"]
    assert res["samples"] < 600  # stopped at the failure (the whole demo is about 900)
    info = log_info(out)  # what reached the disk stays readable
    assert info["truncated"] is True and info["message_count"] > 100
    assert any(t["topic"] == "/pressure/command" and t["count"] > 50 for t in info["topics"])


def test_file_size_limit_stops_the_run_through_the_safe_state(tmp_path: Path) -> None:
    out = tmp_path / "limited.mcap"
    r = _run(["run", str(PROTOCOLS / "demo.yaml"), "--out", str(out), "--json", "-q"],
             limit=150_000)  # the first seconds' chunks (~40 KB each) fit, not the whole demo
    _check_failed_run(r, out, "File too large (EFBIG)")
    assert out.stat().st_size <= 150_000


@contextlib.contextmanager
def tiny_disk(where: Path, size: str) -> Iterator[tuple[Path, int | None]]:
    """A tmpfs of ``size`` at ``where`` (root); elsewhere the same folder under a file-size
    limit of that size (EFBIG instead of ENOSPC: the same failure path). Yields (folder,
    limit for the child or None)."""
    where.mkdir()
    m = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(where)],
                       capture_output=True)
    try:
        yield where, (None if m.returncode == 0 else int(size.rstrip("k")) * 1024)
    finally:
        if m.returncode == 0:
            subprocess.run(["umount", "-l", str(where)], capture_output=True)


def test_a_full_disk_stops_the_run_through_the_safe_state(tmp_path: Path) -> None:
    with tiny_disk(tmp_path / "disk", "150k") as (disk, limit):
        out = disk / "full.mcap"
        r = _run(["run", str(PROTOCOLS / "demo.yaml"), "--out", str(out), "--json", "-q"],
                 limit=limit)
        why = "No space left on device (ENOSPC)" if limit is None else "File too large (EFBIG)"
        _check_failed_run(r, out, why)


def test_frames_on_a_full_disk_are_dropped_and_the_run_goes_on(tmp_path: Path) -> None:
    # 1600x1200 frames (about 2 MB each) cannot be written under a 1 MB file-size limit;
    # the log (a few hundred kB) can.
    proto = write_protocol(tmp_path, n_captures=3, hold_s=0.4, rate_hz=100)
    out = tmp_path / "frames.mcap"
    r = _run(["run", str(proto), "--out", str(out), "--time-scale", "0.75", "--tracker", "none",
              "--cameras", "fake", "--json"], limit=1_000_000)
    assert r.returncode == 0, r.stderr
    assert "Traceback" not in r.stderr
    res = json.loads(r.stdout.strip().splitlines()[-1])
    assert res["captures"] == 3
    # the loop kept time: camera runs on this loaded 2-core machine miss ~5 % anyway
    assert res["missed"] <= 0.15 * res["samples"]
    log = open_log(out)
    assert log.complete
    warnings = [m["message"] for _t, _s, m in log.iter_messages(["/log"])
                if "dropped" in m.get("message", "")]
    assert any("File too large" in w for w in warnings), warnings
    status = log.metadata()["run_status"]
    assert status["exit_code"] == "0"
    assert not list((tmp_path / "frames" / "cameras").rglob("*.tiff"))  # none half-written
    assert not list((tmp_path / "frames" / "cameras").rglob("*.part"))
