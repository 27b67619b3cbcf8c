"""Tip-space protocol steps (`goto`, `path`): validated whole at load time, run closed loop on
the fake rig with the fake tracker, through `armctl run` / execute_protocol."""

from __future__ import annotations

import numpy as np
import pytest
from _run_helpers import armctl, assert_safe_end, validate_all

from armctl.runner import execute_protocol

# the loop's own step (2 kPa a sample at 200 Hz) as the slew limit: without one the rig's
# default (100 kPa/s) halves the loop's pace and the timing under test gets tight
PATH = """name: tip-path
rate_hz: 200
limits: {max_slew_kpa_s: 400}
steps:
  - kind: path
    mode: learned
    tolerance_mm: 0.5
    waypoints_mm:
      - [30.3, -14.3, 186.3]
      - [22.1, -4.6, 189.7]
      - [15.6, 6.3, 191.1]
      - [9.0, 18.4, 190.9]
  - kind: vent
"""


def _write(tmp_path, text, name="p.yaml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_a_learned_path_runs_closed_at_the_ends_and_open_between(tmp_path):
    out = tmp_path / "path.mcap"
    res = execute_protocol(_write(tmp_path, PATH), out=out, time_scale=0.25)
    assert res.exit_code == 0, res.reason
    log, topics = assert_safe_end(out, 0)
    validate_all(out)
    targets = [o for _, o in topics["/control/target"]]
    assert [t["target_mm"] for t in targets] == [[30.3, -14.3, 186.3], [22.1, -4.6, 189.7],
                                                  [15.6, 6.3, 191.1], [9.0, 18.4, 190.9]]
    # these waypoints are the true arm's tip along a line in pressure space (interior points)
    # waypoints after the first start from the learned correction: aimed off the target
    assert targets[0]["aim_mm"] == targets[0]["target_mm"]
    assert all(t["aim_mm"] != t["target_mm"] for t in targets[1:])
    errs = [o for _, o in topics["/control/error"]]
    by_target = {}
    for e in errs:
        by_target.setdefault(tuple(e["target_mm"]), []).append(e)
    decisions = [[e["decision"] for e in v] for v in by_target.values()]
    assert decisions[0][-1] == decisions[3][-1] == "converged"
    assert decisions[1] == decisions[2] == ["open"]
    for e in (by_target[(30.3, -14.3, 186.3)][-1], by_target[(9.0, 18.4, 190.9)][-1]):
        assert e["error_norm_mm"] <= 0.5
    steps = [o for _, o in topics["/protocol/step"]]
    assert [s["kind"] for s in steps].count("goto") == 4


def test_a_goto_that_cannot_finish_in_time_aborts_through_the_safe_state(tmp_path):
    text = "name: short\nsteps:\n  - kind: goto\n    tip_mm: [0, -50, 145]\n    timeout_s: 0.3\n"
    out = tmp_path / "short.mcap"
    res = execute_protocol(_write(tmp_path, text), out=out)
    assert res.exit_code == 1 and "not done within" in res.reason
    assert_safe_end(out, 1)


@pytest.mark.parametrize(
    ("steps", "line", "message"),
    [
        ("  - kind: goto\n    tip_mm: [0, 0, 400]\n", 4, "outside the workspace of the arm: 67."),
        ("  - kind: path\n    waypoints_mm:\n      - [30, -15, 183]\n      - [0, 0, 400]\n", 6,
         "outside the workspace"),
        ("  - kind: goto\n    tip_mm: [30, -15, 183]\n  - kind: hold\n    duration_s: 1\n", 5,
         "only goto, path or vent steps may follow"),
        ("  - kind: goto\n    tip_mm: [30, -15]\n", 4, "at least 3 items"),
        ("  - kind: goto\n    tip_mm: [30, -15, 183]\n    tolerance_mm: 0\n", 5,
         "greater than 0"),
        ("  - kind: path\n    waypoints_mm: [[30, -15, 183]]\n", 4, "at least 2 items"),
    ],
)
def test_tip_steps_are_validated_whole_at_load_time(tmp_path, steps, line, message):
    p = _write(tmp_path, "name: bad\nsteps:\n" + steps)
    r = armctl("run", str(p), "--dry-run")
    assert r.returncode == 2, r.stderr
    assert r.stderr.startswith(f"armctl: error: {p}:{line}:") and message in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_tip_steps_need_a_live_tracker(tmp_path):
    p = _write(tmp_path, "name: t\nsteps:\n  - kind: goto\n    tip_mm: [30, -15, 183]\n")
    out = tmp_path / "none.mcap"
    r = armctl("run", str(p), "--tracker", "none", "--out", str(out))
    assert r.returncode == 2 and "live marker tracker" in r.stderr
    assert not out.exists()


def test_the_dry_run_envelope_holds_the_open_loop_estimate(tmp_path):
    import json

    p = _write(tmp_path, PATH)
    r = armctl("run", str(p), "--dry-run", "--json")
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    env = summary["envelope_kpa"]
    assert max(v["max"] for v in env.values()) > 10  # IK pressures, not zeros
    assert np.all([v["max"] <= 80 for v in env.values()])
