"""goto and path loops obey the slew limit in force, checked from the log's /pressure/command
samples: ``armctl goto`` the rig file's ``default_max_slew_kpa_s``, a protocol's goto/path
steps its ``limits.max_slew_kpa_s`` (else the rig's), at the run's rate and judged at protocol
timing on a time-scaled fake rig (per-sample change x rate x min(time scale, 1)), as the
compiler judges a ramp. And they still converge."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from _run_helpers import armctl, assert_safe_end, commands

from armctl.hal.rig import DEFAULT_MAX_SLEW_KPA_S
from armctl.runner import execute_protocol

TARGET = [30.3, -14.3, 186.3]  # the true arm's tip at moderate pressures (reachable)
REL = 1e-9


def _slews(path: Path, time_scale: float) -> tuple[np.ndarray, dict]:
    """Per sample and chamber, the commanded slew at protocol timing (kPa/s) of every change
    except the final vent to 0 kPa; and the run's metadata."""
    log, topics = assert_safe_end(path, 0)
    meta = log.metadata()["run"]
    rate = float(meta["rate_hz"])
    cmds = commands(topics)
    kpa = np.array([c["kpa"] for c in cmds[:-1]], dtype=float)  # the last: the safe state
    kpa = np.vstack([np.zeros(kpa.shape[1]), kpa])  # a run starts vented
    # consecutive commands logged: a sample missed on a loaded machine (none commanded) only
    # makes the slew between the two lower than judged here
    assert np.all(np.diff([c["sample"] for c in cmds[:-1]]) >= 1)
    return np.abs(np.diff(kpa, axis=0)) * rate * min(time_scale, 1.0), meta


def _rig(tmp_path: Path, slew: float) -> Path:
    from armctl.hal.rig import load_rig

    text = load_rig(None, n_channels=6).source_text
    assert "default_max_slew_kpa_s:" in text
    lines = [
        f"default_max_slew_kpa_s: {slew:g}" if ln.startswith("default_max_slew_kpa_s:") else ln
        for ln in text.splitlines()
    ]
    p = tmp_path / "rig.yaml"
    p.write_text("\n".join(lines) + "\n")
    return p


def test_cli_goto_holds_to_the_rigs_default_slew(tmp_path: Path) -> None:
    """Real time (time scale 1) at 100 Hz, the built-in rig: 100 kPa/s, 1 kPa a sample (the
    loop's own 2 kPa a sample would be 200 kPa/s). Steps no larger than the regulators' dead
    band (1 kPa) make the loop need more iterations: a 1 mm tolerance keeps it well in time."""
    out = tmp_path / "g.mcap"
    r = armctl(
        "goto",
        *map(str, TARGET),
        "--out",
        str(out),
        "--json",
        "-q",
        "--tolerance-mm",
        "1.0",
        timeout=300,
    )
    assert r.returncode == 0, r.stdout + r.stderr
    d = json.loads(r.stdout)
    assert d["converged"] and d["final_error_mm"] <= 1.0
    slew, meta = _slews(out, 1.0)
    assert float(meta["max_slew_kpa_s"]) == DEFAULT_MAX_SLEW_KPA_S
    assert meta["max_slew_from"] == "rig"
    assert slew.max() <= DEFAULT_MAX_SLEW_KPA_S * (1 + REL)
    assert slew.max() == pytest.approx(DEFAULT_MAX_SLEW_KPA_S, rel=1e-6)  # it moved at it
    assert float(meta["loop_step_kpa"]) == pytest.approx(1.0, rel=REL)
    # the log replays within the envelope it records (2 kPa a sample would be refused)
    r = armctl("replay", str(out), "--dry-run", "--json")
    assert r.returncode == 0, r.stdout + r.stderr
    rep = json.loads(r.stdout)
    assert rep["ok"] and rep["limits"]["max_slew_kpa_s"] == DEFAULT_MAX_SLEW_KPA_S


def test_library_goto_time_scaled_on_a_rig_file(tmp_path: Path) -> None:
    """A rig file's default_max_slew_kpa_s (40 kPa/s) on the fake rig at time scale 0.25 and
    200 Hz: 0.8 kPa a sample, 40 kPa/s at protocol timing."""
    from armctl.control import goto

    out = tmp_path / "g.mcap"
    res = goto(TARGET, out=out, rig=_rig(tmp_path, 40.0), time_scale=0.25, rate_hz=200.0)
    assert res.exit_code == 0 and res.converged, res.reason
    assert res.final_error_mm is not None and res.final_error_mm <= 0.5
    slew, meta = _slews(out, 0.25)
    assert float(meta["max_slew_kpa_s"]) == 40.0
    assert slew.max() <= 40.0 * (1 + REL)
    assert slew.max() == pytest.approx(40.0, rel=1e-6)


GOTO = """name: slewed-goto
rate_hz: 200
{limits}steps:
  - kind: goto
    tip_mm: {a}
    tolerance_mm: 1.0
    timeout_s: 60
  - kind: path
    tolerance_mm: 1.0
    timeout_s: 60
    waypoints_mm:
      - {b}
      - {c}
  - kind: vent
"""


@pytest.mark.parametrize(
    ("limits", "rig_slew", "slew"),
    [
        ("limits: {max_slew_kpa_s: 30}\n", None, 30.0),  # the protocol's limit
        ("", 60.0, 60.0),  # none: the rig file's default
    ],
)
def test_protocol_goto_and_path_hold_to_the_slew_in_force(
    tmp_path: Path, limits: str, rig_slew: float | None, slew: float
) -> None:
    p = tmp_path / "p.yaml"
    p.write_text(GOTO.format(limits=limits, a=TARGET, b=[22.1, -4.6, 189.7], c=[15.6, 6.3, 191.1]))
    out = tmp_path / "p.mcap"
    rig = None if rig_slew is None else _rig(tmp_path, rig_slew)
    res = execute_protocol(p, out=out, time_scale=0.25, rig=rig, install_signals=False)
    assert res.exit_code == 0, res.reason
    got, meta = _slews(out, 0.25)
    assert float(meta["max_slew_kpa_s"]) == slew
    log, topics = assert_safe_end(out, 0)
    vents = {o["step_index"] for _, o in topics["/protocol/step"] if o["kind"] == "vent"}
    steps = np.array([c["step_index"] for c in commands(topics)[:-1]])
    moving = ~np.isin(steps, sorted(vents))  # venting is exempt, as in the compiler
    assert got[moving].max() <= slew * (1 + REL)
    assert got[moving].max() == pytest.approx(slew, rel=1e-6)
    errs = [o for _, o in topics["/control/error"]]
    done = [e for e in errs if e["decision"] == "converged"]
    assert len(done) == 3 and all(e["error_norm_mm"] <= 1.0 for e in done)
