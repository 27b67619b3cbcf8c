"""Replay obeys the same envelope as run (issue 24 §1-2): what a replay will send is checked
whole before anything moves (slew at protocol timing, max step, the recorded limit, the
arm's range, the time-scale rule for real backends, the serial link's pacing), a refusal is
exit 2 naming the first offending sample and leaves no file, and a property test checks from
the logs that neither the runner nor a replay ever sends faster than the limits."""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

import numpy as np
import pytest
from _analysis_helpers import synthetic_log
from _hardware_helpers import emulator
from _run_helpers import armctl, armctl_here
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from armctl.log.reader import open_log
from armctl.replay.drive import replay_log
from armctl.runner.execute import execute_protocol

SLOW_RAMP = """\
name: slew50
rate_hz: {rate}
limits: {{max_pressure_kpa: 100, max_slew_kpa_s: 50}}
steps:
  - {{kind: ramp, target_kpa: {{s1c1: 40, s2c2: 20}}, duration_s: {ramp_s}}}
  - {{kind: hold, duration_s: 0.2}}
  - {{kind: ramp, target_kpa: {{s1c1: 10}}, duration_s: 0.6}}
  - {{kind: vent, duration_s: 0.1}}
"""


def _write(tmp: Path, name: str, text: str) -> Path:
    p = tmp / name
    p.write_text(text)
    return p


def _run(protocol: Path, out: Path, time_scale: float = 1.0) -> None:
    """A log to replay, recorded on the fake rig by the library's run in this process (what
    `armctl run --time-scale` calls; the replays below are the CLI's)."""
    res = execute_protocol(protocol, out=out, time_scale=time_scale, install_signals=False)
    assert res.exit_code == 0, res.reason


@pytest.fixture(scope="module")
def half_speed_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A protocol at max_slew 50 kPa/s (ramps at 40-50) run on the fake rig at time scale 0.5:
    its recorded commands rise at up to 100 kPa/s."""
    tmp = tmp_path_factory.mktemp("half")
    proto = _write(tmp, "slew50.yaml", SLOW_RAMP.format(rate=100, ramp_s=0.8))
    out = tmp / "half.mcap"
    _run(proto, out, time_scale=0.5)
    return out


def _commands(path: Path) -> tuple[dict, np.ndarray, np.ndarray, dict[int, str]]:
    """(run metadata, samples, kpa (n, ch), {first sample of a step: its kind})."""
    log = open_log(path)
    run = log.metadata()["run"]
    rows = [(m["sample"], m["kpa"]) for _t, _ts, m in log.iter_messages(["/pressure/command"])]
    steps = {m["sample"]: m["kind"] for _t, _ts, m in log.iter_messages(["/protocol/step"])}
    rows.sort()
    return (
        run,
        np.array([r[0] for r in rows], dtype=np.int64),
        np.array([r[1] for r in rows], dtype=float),
        steps,
    )


def envelope_breaches(path: Path) -> list[str]:
    """Every consecutive pair of logged commands whose change is faster than the logged
    limits allow (an independent reading of the rules, from the log alone): slew judged at
    protocol timing (times min(time_scale, 1)), venting exempt, one-sample set jumps up to
    max_step_kpa accepted, no sample above max_pressure_kpa."""
    return breaches(*_commands(path))


def breaches(run: dict, s: np.ndarray, kpa: np.ndarray, steps: dict[int, str]) -> list[str]:
    """:func:`envelope_breaches` of a log's commands (see :func:`_commands`)."""
    rate = float(run["rate_hz"])
    ts = min(float(run.get("time_scale") or 1.0), 1.0)
    slew = float(run["max_slew_kpa_s"])
    step = float(run["max_step_kpa"]) if run.get("max_step_kpa") else None
    top = np.asarray(json.loads(run["max_pressure_kpa"]), dtype=float)
    starts = np.array(sorted(steps))
    kinds = [steps[k] for k in sorted(steps)]
    out = []
    if (kpa > top + 1e-9).any():
        out.append("above max_pressure_kpa")
    prev_s, prev = -1, np.zeros(kpa.shape[1])
    for i in range(len(s)):
        k = int(np.searchsorted(starts, s[i], side="right") - 1)
        kind = kinds[k] if k >= 0 else "?"
        gap = int(s[i] - prev_s)
        d = np.abs(kpa[i] - prev)
        # steps that began since the last sample sent: when a loaded machine skipped the first
        # samples of a set or a vent, its jump lands on the next sample sent (a vent's fall
        # stays a fall, exempt as venting is)
        began = {kinds[j] for j in range(int(np.searchsorted(starts, prev_s, "right")), k + 1)}
        if "vent" in began:
            d = np.where(kpa[i] < prev, 0.0, d)
        if kind != "vent" and d.max() > 1e-6:
            jump_ok = step is not None and ((gap == 1 and kind == "set") or "set" in began)
            one = d.max() if "set" in began else d.max() / gap  # a set's jump is one sample's
            if step is not None and one > step + 1e-6:
                out.append(f"sample {s[i]}: {one:g} kPa in one sample")
            if not jump_ok and d.max() / gap * rate * ts > slew * (1 + 1e-6) + 1e-6 * rate:
                out.append(f"sample {s[i]} ({kind}): {d.max() / gap * rate:g} kPa/s")
        prev_s, prev = int(s[i]), kpa[i]
    return out


def test_the_envelope_check_flags_what_breaks_the_limits_and_not_skipped_samples():
    """The log-only checker: a jump inside a hold, a ramp too fast, a set above max_step are
    breaches; a set's or a vent's jump that lands one sample late (the loop skipped the step's
    first sample) is not."""
    run = {"rate_hz": 100, "max_slew_kpa_s": 100.0, "max_step_kpa": 20.0,
           "max_pressure_kpa": "[80.0]"}  # fmt: skip
    steps = {0: "ramp", 10: "set", 20: "hold", 30: "vent", 40: "ramp"}

    def check(samples: list[int], kpa: list[float]) -> list[str]:
        return breaches(run, np.array(samples), np.array(kpa, float)[:, None], steps)

    ramp = [float(k) for k in range(10)]  # 1 kPa a sample = 100 kPa/s: the limit
    assert check(list(range(10)), ramp) == []
    assert check([*range(10), 10], [*ramp, 25.0]) == []  # the set's jump (16 kPa)
    assert check([*range(10), 11], [*ramp, 25.0]) == []  # ... one sample late
    assert check([*range(10), 10], [*ramp, 35.0]) == ["sample 10: 26 kPa in one sample"]
    assert check([*range(10), 11], [*ramp, 35.0]) == ["sample 11: 26 kPa in one sample"]
    set_then = [*range(10), 10, 21, 22]
    assert check(set_then, [*ramp, 25.0, 25.0, 30.0]) == ["sample 22 (hold): 500 kPa/s"]
    vented = [*range(10), 10, 29, 41]  # the vent (30-39) skipped: its fall lands in the ramp
    assert check(vented, [*ramp, 25.0, 25.0, 1.0]) == []
    assert check(vented, [*ramp, 25.0, 25.0, 45.0]) == ["sample 41 (ramp): 166.667 kPa/s"]
    assert check(list(range(5)), [0.0, 2.0, 4.0, 6.0, 8.0]) == [
        f"sample {k} (ramp): 200 kPa/s" for k in range(1, 5)
    ]


# -- the holes the issue found ------------------------------------------------------------
# (the refusals through the CLI in this process, armctl_here; the emulated-board replay
# below runs as its own process)
def test_a_time_scaled_log_does_not_replay_faster_on_a_real_backend(half_speed_log: Path):
    r = armctl_here(
        "replay", str(half_speed_log), "--backend", "itv0030", "--port", "/dev/null", "--dry-run"
    )
    assert r.returncode == 2
    line = r.stderr.strip()
    assert line.count("\n") == 0 and "--rate" in line and "time scale 0.5" in line, line
    assert "use --rate 0.5 or lower" in line


def test_rate_10_is_refused_on_a_real_backend_and_reported_on_the_fake_one(half_speed_log):
    r = armctl_here(
        "replay",
        str(half_speed_log),
        "--rate",
        "10",
        "--dry-run",
        "--json",
        "--backend",
        "itv0030",
        "--port",
        "/dev/null",
    )
    assert r.returncode == 2
    assert json.loads(r.stdout)["ok"] is False and "time scale 0.05" in r.stderr
    r = armctl_here("replay", str(half_speed_log), "--rate", "10", "--dry-run", "--json")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    # the dry run says what would be sent: 20x protocol time, the physical slew, the limit
    assert d["protocol_time_scale"] == pytest.approx(0.05)
    assert max(d["peak_slew_kpa_s"]) == pytest.approx(1000.0, rel=1e-6)  # 50 kPa/s x 20
    assert d["limits"]["max_slew_kpa_s"] == 50.0
    assert any("fake rig only" in w for w in d["warnings"])


def test_replay_on_the_emulated_board_keeps_the_protocols_slew(half_speed_log, tmp_path):
    out = tmp_path / "board.mcap"
    with emulator("--pty") as emu:
        r = armctl(
            "replay",
            str(half_speed_log),
            "--backend",
            "itv0030",
            "--port",
            emu.url,
            "--rate",
            "0.5",
            "--out",
            str(out),
            "--json",
            "-q",
            timeout=60,
        )
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout)
    assert rep["protocol_time_scale"] == pytest.approx(1.0)
    assert envelope_breaches(out) == []
    run, s, kpa, steps = _commands(out)
    rate = float(run["rate_hz"])
    assert rate == pytest.approx(50.0)
    vent = min(k for k, kind in steps.items() if kind == "vent")
    keep = s < vent  # venting is exempt (0 kPa is the safe state)
    slew = np.abs(np.diff(kpa[keep], axis=0)).max(axis=1) / (np.diff(s[keep]) / rate)
    assert 45.0 < slew.max() <= 50.0 + 1e-6  # the ramp really ran at its protocol's 50 kPa/s


def test_a_recorded_jump_is_refused_naming_the_first_offending_sample(tmp_path):
    log = tmp_path / "jump.mcap"
    synthetic_log(log, n_samples=300, shape="jump")
    out = tmp_path / "never.mcap"
    r = armctl_here("replay", str(log), "--out", str(out), "--json")
    assert r.returncode == 2
    err = r.stderr.strip()
    assert err.count("\n") == 0, err
    assert "replay sample 100 at 1.000 s" in err and "recorded sample 100" in err
    assert "channel 4 slews at 4000 kPa/s (a jump in one sample)" in err
    assert "default_max_slew_kpa_s of the rig" in err  # the log's protocol set no slew
    assert not out.exists()  # a refusal leaves nothing behind


def test_without_a_recorded_slew_the_rigs_default_applies_with_a_warning(tmp_path):
    log = tmp_path / "sine.mcap"
    synthetic_log(log, n_samples=400)
    r = armctl_here("replay", str(log), "--dry-run", "--json")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["limits"]["max_slew_kpa_s"] == 100.0
    assert "rig" in d["limits"]["max_slew_from"]
    assert any("sets no limits.max_slew_kpa_s" in w for w in d["warnings"])


def test_a_narrower_arm_range_is_checked(half_speed_log, tmp_path):
    from importlib import resources

    import yaml

    from armctl.model import load_arm

    arm = yaml.safe_load(resources.files("armctl").joinpath("data", "default_arm.yaml").read_text())
    for seg in arm["segments"]:  # calibrated to 30 kPa only
        for table in seg["calibration"].values():
            table["pressure_kpa"] = table["pressure_kpa"][:4]
            table["length_mm"] = table["length_mm"][:4]
    narrow = tmp_path / "narrow.yaml"
    narrow.write_text(yaml.safe_dump(arm))
    _lo, hi = load_arm(narrow).pressure_range_kpa()
    assert float(np.max(hi)) == 30.0
    r = armctl_here("replay", str(half_speed_log), "--arm", str(narrow), "--dry-run")
    assert r.returncode == 2
    assert "s1c1 commanded 40 kPa, outside the arm's calibrated range 0..30 kPa" in r.stderr


def test_a_link_too_slow_for_the_rate_is_refused_before_any_file(tmp_path):
    proto = _write(tmp_path, "fast.yaml", SLOW_RAMP.format(rate=1000, ramp_s=0.8))
    src = tmp_path / "khz.mcap"
    _run(proto, src)
    out = tmp_path / "replayed.mcap"
    for extra in ([], ["--dry-run"]):
        r = armctl_here(
            "replay",
            str(src),
            "--backend",
            "itv0030",
            "--port",
            "/dev/null",
            "--out",
            str(out),
            *extra,
        )
        assert r.returncode == 2
        assert "one exchange takes" in r.stderr and "--rate" in r.stderr
        assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fast.yaml", "khz.mcap"]


# -- the property: nothing the runner or a replay sends exceeds the limits ----------------
@st.composite
def protocols(draw: st.DrawFn) -> tuple[str, float]:
    slew = draw(st.sampled_from([20.0, 50.0, 100.0]))
    step = draw(st.sampled_from([None, 2.0, 5.0]))
    rate = draw(st.sampled_from([50, 100, 200]))
    lines = [
        "name: prop",
        f"rate_hz: {rate}",
        f"limits: {{max_pressure_kpa: 100, max_slew_kpa_s: {slew:g}"
        + ("}" if step is None else f", max_step_kpa: {step:g}}}"),
        "steps:",
    ]
    cur = np.zeros(6)
    for _ in range(draw(st.integers(1, 4))):
        kind = draw(st.sampled_from(["ramp", "ramp", "set", "hold", "vent"]))
        c = draw(st.integers(0, 5))
        name = f"s{c // 3 + 1}c{c % 3 + 1}"
        if kind == "ramp":
            level = draw(st.integers(0, 60))
            dur = max(abs(level - cur[c]) / slew, 1.0 / rate) * draw(st.sampled_from([1.0, 1.5]))
            dur = np.ceil(dur * rate) / rate
            lines.append(
                f"  - {{kind: ramp, target_kpa: {{{name}: {level}}}, duration_s: {dur:g}}}"
            )
            cur[c] = level
        elif kind == "set" and step is not None:
            level = max(0.0, min(60.0, cur[c] + draw(st.sampled_from([-step, step / 2, step]))))
            lines.append(f"  - {{kind: set, kpa: {{{name}: {level:g}}}}}")
            cur[c] = level
        elif kind == "vent":
            lines.append("  - {kind: vent, duration_s: 0.05}")
            cur[:] = 0
        else:
            lines.append("  - {kind: hold, duration_s: 0.1}")
    lines.append("  - {kind: vent, duration_s: 0.05}")
    return "\n".join(lines) + "\n", draw(st.sampled_from([0.5, 1.0]))


@settings(
    max_examples=6,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)
@given(protocols(), st.sampled_from([0.5, 1.0, 3.0]))
def test_no_run_or_replay_sends_faster_than_its_limits(tmp_path, case, rate):
    text, ts = case
    # a fresh folder per call: hypothesis replays a failing example (same text, same name)
    d = Path(tempfile.mkdtemp(prefix="p", dir=tmp_path))
    proto = _write(d, "p.yaml", text)
    run_log = d / "run.mcap"
    # the library's run and replay (what `armctl run` / `armctl replay` call) in this
    # process: the property is about what they send, not the CLI (tested above)
    _run(proto, run_log, time_scale=ts)
    assert envelope_breaches(run_log) == [], text
    rep_log = d / "replay.mcap"
    rep = replay_log(run_log, rate=rate, out=rep_log, install_signals=False)
    assert rep["exit_code"] == 0, rep
    assert envelope_breaches(rep_log) == [], (text, ts, rate)


def test_a_log_too_fast_for_any_rate_says_so(tmp_path):
    proto = _write(tmp_path, "slew50.yaml", SLOW_RAMP.format(rate=100, ramp_s=0.8))
    src = tmp_path / "fast.mcap"
    _run(proto, src, time_scale=0.05)
    r = armctl_here("replay", str(src), "--backend", "itv0030", "--port", "/dev/null", "--dry-run")
    assert r.returncode == 2
    assert "no --rate is slow enough (the lowest is 0.1): replay it on the fake backend" in r.stderr
