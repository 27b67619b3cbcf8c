"""Behaviour unchanged by the RunSession refactor (issue 23): the run, replay and goto logs of
the same inputs hold the same messages as the tree at 39d8a2b did.

The reference (``tests/data/session_messages_39d8a2b.json``) was made once with this file
run as a script against that tree::

    git worktree add --detach /tmp/before39 39d8a2b
    PYTHONPATH=/tmp/before39 .venv/bin/python tests/test_session_same_messages.py --write

What is compared (timestamps left out; predictions too, since their encoding changes with
log format 2 while their values do not depend on who orchestrates the run):

- run (protocols/demo.yaml, virtual clock) and its replay: every ``/pressure/command`` and
  ``/pressure/measured`` sample (kPa, rounded to 1e-6; read with ``load_run``, so the
  pressure topics' encoding does not matter; the final safe-state zero is left out), every
  ``/run/event`` (name, level, text, sample), ``/protocol/step`` and ``/protocol/capture``
  message and the run's outcome.
  The fake rig's regulators run on the virtual clock here, so measured pressures repeat (the
  fake tracker's markers do not: on a virtual clock the log thread lags the loop by chance).
- goto (real time: the closed loop races the log thread, so its later commands are not
  reproducible): the outcome (exit code, converged, reachable), the first 10 commands (the
  open-loop ramp before any marker arrives), the topics written (predictions aside) and the
  event names.
"""

from __future__ import annotations

import hashlib
import json
import sys
import tempfile
from collections import Counter
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = ROOT / "tests" / "data" / "session_messages_39d8a2b.json"
GOTO_TARGET = [-10.0, 5.0, 170.0]
STATUS_KEYS = ("exit_code", "reason", "samples", "captures", "settle_timeouts", "vented")


def _r(values: Any, nd: int) -> list:
    return [round(float(v), nd) for v in values]


def _digest(rows: list) -> str:
    return hashlib.sha256(json.dumps(rows, sort_keys=True).encode()).hexdigest()[:20]


def _messages(path: Path) -> dict[str, list]:
    from armctl.log.reader import open_log

    rows: dict[str, list] = {}
    for topic, _t, obj in open_log(path).iter_messages():
        rows.setdefault(topic, []).append(obj)
    return rows


def _summary(path: Path) -> dict[str, Any]:
    from armctl.analysis.logdata import load_run
    from armctl.log.reader import open_log

    msgs = _messages(path)  # the JSON topics; the pressures through load_run, whatever encoding
    data, _ = load_run(path, want_state=False, want_markers=False)
    cmd = [[int(k), int(i), _r(v, 6)] for k, i, v in
           zip(data.command.sample, data.command_step, data.command.values, strict=True)]
    meas = [[int(k), _r(v, 6)] for k, v in
            zip(data.measured.sample, data.measured.values, strict=True)]
    events = [[m["event"], m["level"], m["message"], m["sample"]] for m in msgs["/run/event"]]
    steps = [{k: v for k, v in m.items() if k != "t_mono_ns"} for m in msgs["/protocol/step"]]
    caps = [{k: v for k, v in m.items() if k != "t_mono_ns"}
            for m in msgs.get("/protocol/capture", [])]
    status = open_log(path).metadata().get("run_status", {})
    return {
        "command": [len(cmd), _digest(cmd)],
        "measured": [len(meas), _digest(meas)],
        "events": events,
        "steps": [len(steps), _digest(steps)],
        "captures": [len(caps), _digest(caps)],
        "status": {k: status.get(k) for k in STATUS_KEYS},
    }


def _virtual_rig() -> Any:
    """A VirtualClock the fake rig's regulators also run on (so measured pressures repeat)."""
    from armctl.runner.clock import VirtualClock
    from armctl.sim.regulators import RegulatorBank

    vc = VirtualClock(start_ns=10**12)
    RegulatorBank.__init__.__kwdefaults__["clock"] = lambda: vc.now_ns() / 1e9
    return vc


def make_summaries(tmp: Path) -> dict[str, Any]:
    import time

    from armctl.control import goto
    from armctl.replay.drive import replay_log
    from armctl.runner import execute_protocol
    from armctl.sim.regulators import RegulatorBank

    saved = dict(RegulatorBank.__init__.__kwdefaults__)
    try:
        run_log, rep_log = tmp / "run.mcap", tmp / "replay.mcap"
        execute_protocol(ROOT / "protocols" / "demo.yaml", out=run_log, time_scale=0.25,
                         tracker="fake", time_source=_virtual_rig(), install_signals=False)
        replay_log(run_log, out=rep_log, tracker="fake", time_source=_virtual_rig(),
                   install_signals=False)
    finally:
        RegulatorBank.__init__.__kwdefaults__.clear()
        RegulatorBank.__init__.__kwdefaults__.update(saved)
    assert RegulatorBank.__init__.__kwdefaults__["clock"] is time.monotonic
    goto_log = tmp / "goto.mcap"
    # real time, 4x fast, the fake rig's scatter between iterations (0.6-1.2 mm at nearly the
    # same command: its regulators' dead band and hysteresis, most likely; the tracker's noise
    # over 40 markers is ~0.1 mm): at the default 0.5 mm the loop stalled once in 20 (errors
    # 0.55-0.93 mm from iteration 5 on: "the error stopped shrinking"); at 1 mm it
    # converges, and what is compared below does not depend on when
    res = goto(GOTO_TARGET, out=goto_log, time_scale=0.25, rate_hz=200.0, tolerance_mm=1.0,
               install_signals=False)  # fmt: skip
    from armctl.analysis.logdata import load_run

    msgs = _messages(goto_log)
    first = [_r(v, 6) for v in load_run(goto_log, want_state=False)[0].command.values[:10]]
    return {
        "run": _summary(run_log),
        "replay": _summary(rep_log),
        "goto": {
            "exit_code": res.exit_code,
            "converged": res.converged,
            "reachable": res.to_dict()["reachable"],
            "first_commands": first,
            "topics": sorted(t for t in msgs if not t.startswith("/prediction/")),
            "events": sorted(Counter(m["event"] for m in msgs["/run/event"] if
                                     m["event"] != "missed")),
        },
    }


@pytest.mark.timed  # goto runs on the real clock: beside the xdist workers (load 2-4) its loop
# once did not converge in a fresh clone's CI; scripts/test runs it alone
def test_run_replay_goto_logs_hold_the_messages_they_held_before(tmp_path: Path) -> None:
    ref = json.loads(REFERENCE.read_text())
    got = json.loads(json.dumps(make_summaries(tmp_path)))  # tuples -> lists, as stored
    for part in ("run", "replay"):
        for key, want in ref[part].items():
            assert got[part][key] == want, (part, key)
    g, w = got["goto"], ref["goto"]
    assert g["exit_code"] == w["exit_code"] == 0 and g["converged"] and g["reachable"]
    assert g["topics"] == w["topics"] and g["events"] == w["events"]
    assert len(g["first_commands"]) == len(w["first_commands"]) == 10
    for a, b in zip(g["first_commands"], w["first_commands"], strict=True):
        assert max(abs(x - y) for x, y in zip(a, b, strict=True)) < 1e-9


if __name__ == "__main__":  # the reference, made once against the tree at 39d8a2b
    if sys.argv[1:] != ["--write"]:
        raise SystemExit("usage: tests/test_session_same_messages.py --write")
    with tempfile.TemporaryDirectory() as d:
        REFERENCE.write_text(json.dumps(make_summaries(Path(d)), indent=1) + "\n")
    print(f"wrote {REFERENCE}")
