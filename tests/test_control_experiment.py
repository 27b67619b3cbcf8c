"""experiments/fig6_closed_loop.py runs (reduced) and writes its figure, table and numbers."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PY = os.environ.get("ARMCTL_TEST_PYTHON", sys.executable)


def test_fig6_closed_loop_quick(tmp_path):
    r = subprocess.run(
        [PY, str(ROOT / "experiments" / "fig6_closed_loop.py"), "--quick", "--out", str(tmp_path)],
        capture_output=True, text=True, timeout=300, cwd=ROOT,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    res = json.loads((tmp_path / "fig6_closed_loop.json").read_text())
    by = {lv["level_kpa"]: lv["runs"][0] for lv in res}
    assert set(by) == {40.0, 50.0, 60.0, 70.0, 80.0}
    for level in (40.0, 50.0, 60.0):  # the closed loop beats the open loop where it can reach
        assert by[level]["final_error_mm"] < by[level]["open_loop_error_mm"]
        assert by[level]["final_error_mm"] < 1.0
    # the model's 80 kPa tip lies beyond the simulated arm's reach: it says so, exit 0
    assert by[80.0]["reachable"] is False and by[80.0]["exit_code"] == 0
    assert (tmp_path / "fig6_closed_loop.png").stat().st_size > 1000
    assert "| 80 |" in (tmp_path / "fig6_closed_loop.md").read_text()
    assert not list(tmp_path.glob("*.mcap"))  # the per-target logs are not kept
