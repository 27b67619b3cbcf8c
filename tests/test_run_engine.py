"""The run loop in-process: timing logic, settle-holds, captures, predictions, every fault
path ending in the safe state. Real fake backend, real MCAP writer and reader."""

from __future__ import annotations

import math

import numpy as np
import pytest
from _log_helpers import HALF_STEP
from _run_helpers import (
    RecordingObserver,
    assert_safe_end,
    commands,
    make_schedule,
    read_log,
    validate_all,
)

from armctl.errors import InputError
from armctl.hal.fake import FakeBackend
from armctl.hal.registry import create_backend
from armctl.log import topics as lt
from armctl.log.writer import LogWriter
from armctl.model import load_arm
from armctl.predict.messages import RESOLUTION
from armctl.runner.clock import VirtualClock
from armctl.runner.engine import run_schedule

ARM = load_arm(None)
A = [40.0, 0, 0, 0, 20.0, 0]
Z = [0.0] * 6


def _expected_commands(schedule) -> list[np.ndarray]:
    return [seg.command(j) for seg in schedule.segments for j in range(seg.n_samples)]


def _run(tmp_path, schedule, backend=None, **kw):
    path = tmp_path / "run.mcap"
    backend = backend if backend is not None else create_backend("fake")
    kw.setdefault("time_source", VirtualClock())
    res = run_schedule(schedule, backend, arm=ARM, log=LogWriter(path), run_dir=tmp_path, **kw)
    return res, path


def test_commands_steps_captures_predictions(tmp_path):
    sch = make_schedule([("up", A, 20), ("cap here", A, 1), ("down", Z, 10)])
    obs = RecordingObserver()
    res, path = _run(tmp_path, sch, observers=[obs])
    assert res.exit_code == 0 and res.reason == "done"
    assert res.samples == 31 and res.missed == 0 and res.lateness_max_ns == 0
    assert validate_all(path) > 31 * 3  # command, measured, state, a few visual messages
    log, topics = assert_safe_end(path, 0)
    cmds = [c for c in commands(topics) if c["step_index"] >= 0]
    assert [c["sample"] for c in cmds] == list(range(31))
    np.testing.assert_allclose([c["kpa"] for c in cmds], _expected_commands(sch))
    steps = [o for _, o in topics["/protocol/step"]]
    assert [(s["sample"], s["label"], s["n_samples"]) for s in steps] == [
        (0, "up", 20),
        (20, "cap here", 1),
        (21, "down", 10),
    ]
    caps = [o for _, o in topics["/protocol/capture"]]
    assert [(c["sample"], c["label"]) for c in caps] == [(20, "cap here")]
    assert obs.started and obs.stopped and obs.captures == [(20, "cap here")]
    assert obs.samples == list(range(31))
    # predictions: commanded and measured states equal the model's forward kinematics
    meas = {o["sample"]: np.array(o["kpa"], float) for _, o in topics["/pressure/measured"]}
    lo, hi = ARM.pressure_range_kpa()
    states = [o for _, o in topics["/prediction/state"]]
    # the measured state every sample, the commanded one on the visual samples (10 Hz)
    visual = list(range(0, 31, 10))
    assert [(o["sample"], o["source"]) for o in states] == [
        (k, src) for k in range(31) for src in ((2, 1) if k in visual else (1,))
    ]
    for st in states:
        k = st["sample"]
        commanded = st["source"] == lt.SOURCE["commanded"]
        p = cmds[k]["kpa"] if commanded else np.clip(meas[k], lo, hi)
        want = ARM.forward_pressures(p)
        np.testing.assert_allclose(st["tip_mm"], want.tip_mm, rtol=0, atol=HALF_STEP["mm"])
        np.testing.assert_allclose(
            st["theta_rad"], want.theta_rad, rtol=0, atol=HALF_STEP["rad"],
        )  # fmt: skip
    tips = [o for _, o in topics["/prediction/tip"]]  # the visual samples only
    meas_states = [s for s in states if s["source"] == lt.SOURCE["measured"]]
    assert [int(t) for t, _ in topics["/prediction/tip"]] == [
        int(t) for t, o in topics["/prediction/state"] if o["sample"] in visual and o["source"] == 1
    ]
    for tip, st in zip(tips, [meas_states[k] for k in visual], strict=True):
        pos = tip["pose"]["position"]
        np.testing.assert_allclose(
            [pos["x"], pos["y"], pos["z"]], np.array(st["tip_mm"]) / 1000, rtol=0,
            atol=(RESOLUTION["m"] + RESOLUTION["mm"] / 1000) / 2,  # each within half its step
        )  # fmt: skip
    tf = topics["/tf"][0][1]["transforms"]
    assert [(t["parent_frame_id"], t["child_frame_id"]) for t in tf] == [
        ("base", "s1_end"),
        ("s1_end", "s2_end"),
    ]
    meta = log.metadata()["run"]
    assert meta["protocol"] == "test" and meta["backend"] == "fake"
    assert any(a.name.startswith("arm/") for a in log.attachment_index())


class JumpClock(VirtualClock):
    """Virtual time that loses ``jump_periods`` at the ``at``-th sleep (a stalled loop)."""

    def __init__(self, period_ns: int, at: int, jump_periods: float) -> None:
        super().__init__()
        self.period_ns, self.at, self.jump = period_ns, at, jump_periods
        self.sleeps = 0

    def sleep_until(self, deadline_ns: int) -> None:
        super().sleep_until(deadline_ns)
        self.sleeps += 1
        if self.sleeps == self.at + 1:
            self.advance(int(self.jump * self.period_ns))


def test_missed_deadlines_are_skipped_and_wall_time_is_kept(tmp_path):
    sch = make_schedule([("up", A, 10), ("cap", A, 1), ("down", Z, 10)])
    res, path = _run(tmp_path, sch, time_source=JumpClock(10_000_000, at=9, jump_periods=3.5))
    assert res.exit_code == 0
    assert res.missed == 3 and res.samples == 21 - 3
    _, topics = assert_safe_end(path, 0)
    cmds = [c for c in commands(topics) if c["step_index"] >= 0]
    assert [c["sample"] for c in cmds] == [*range(9), *range(12, 21)]
    want = _expected_commands(sch)
    for c in cmds:  # the schedule kept wall time: sample k commands schedule position k
        np.testing.assert_allclose(c["kpa"], want[c["sample"]])
    # the capture segment (sample 10) was skipped whole: its mark fires at the next sample
    caps = [o for _, o in topics["/protocol/capture"]]
    assert [c["sample"] for c in caps] == [12]
    steps = {o["label"]: o["sample"] for _, o in topics["/protocol/step"]}
    assert steps == {"up": 0, "cap": 10, "down": 11}
    late = [o["lateness_ns"] for _, o in topics["/pressure/measured"]]
    assert max(late) == 5_000_000  # half a period after the stall, then on time again
    assert any(o["event"] == "missed" for _, o in topics["/run/event"])


def test_skipping_from_a_segment_start_still_logs_every_step(tmp_path):
    sch = make_schedule([("a", A, 5), ("b", A, 1), ("cap c", Z, 1), ("d", Z, 1), ("e", A, 5)])
    # the stall hits right when "b" is due (sample 5): b, c and d are skipped entirely
    res, path = _run(tmp_path, sch, time_source=JumpClock(10_000_000, at=5, jump_periods=3.2))
    assert res.exit_code == 0 and res.missed == 3
    _, topics = read_log(path)
    steps = [(o["label"], o["sample"]) for _, o in topics["/protocol/step"]]
    assert sorted(steps, key=lambda s: s[1]) == [
        ("a", 0),
        ("b", 5),
        ("cap c", 6),
        ("d", 7),
        ("e", 8),
    ]
    assert [o["sample"] for _, o in topics["/protocol/capture"]] == [8]


def test_settle_hold_ends_early_when_measured_settles(tmp_path):
    # real clock at 200 Hz; the simulated regulators run 20x (tau 0.15 s -> 7.5 ms)
    back = create_backend("fake", options={"time_scale": "20", "noise_kpa": "0"})
    sch = make_schedule(
        [("up", A, 4), ("settle", A, 400), ("after", Z, 4)],
        rate_hz=200.0,
        settle={"settle": {"settle_tol_kpa": 3.0, "settle_min_samples": 3}},
    )
    res, path = _run(tmp_path, sch, backend=back, time_source=None)
    assert res.exit_code == 0 and res.settle_timeouts == 0
    _, topics = read_log(path)
    steps = {o["label"]: o["sample"] for _, o in topics["/protocol/step"]}
    assert 4 + 3 <= steps["after"] < 4 + 400
    # samples the loop skipped (missed, on a loaded machine) still take their places
    assert res.samples + res.missed == steps["after"] + 4
    meas = {o["sample"]: np.array(o["kpa"]) for _, o in topics["/pressure/measured"]}
    # the streak that ended the hold: the last 3 samples measured before "after" (a missed
    # sample leaves the streak as it is: armctl.runner.cursor)
    last3 = [meas[k] for k in sorted(k for k in meas if k < steps["after"])[-3:]]
    assert len(last3) == 3
    assert all(np.all(np.abs(m - np.array(A)) <= 3.0) for m in last3)
    assert any(o["event"] == "settled" for _, o in topics["/run/event"])


def test_interlock_aborts_within_the_sample(tmp_path):
    back = create_backend("fake", options={"time_scale": "10", "fault_overpressure": "s2c2@1.0"})
    sch = make_schedule([("up", A, 100), ("hold", A, 400)])
    res, path = _run(tmp_path, sch, backend=back, time_source=None)
    assert res.exit_code == 1 and res.reason.startswith("interlock: s2c2 measured"), res.reason
    assert res.vented and res.samples < 500
    validate_all(path)
    _, topics = assert_safe_end(path, 1)
    meas = sorted((o for _, o in topics["/pressure/measured"]), key=lambda o: o["sample"])
    assert meas[-1]["kpa"][4] > 100.0  # the sample that tripped is the last one executed
    assert all(m["kpa"][4] <= 100.0 for m in meas[:-1])
    cmds = commands(topics)
    assert cmds[-2]["sample"] == meas[-1]["sample"] and cmds[-1]["step_index"] == -1


def test_backend_link_failure(tmp_path):
    back = create_backend("fake", options={"fail_after": "15"})
    res, path = _run(tmp_path, make_schedule([("up", A, 50)]), backend=back)
    assert res.exit_code == 1 and res.reason.startswith("backend fault"), res.reason
    assert res.samples == 15
    assert_safe_end(path, 1)


class ExplodingBackend(FakeBackend):
    """The fake rig with a bug: exchange number ``at`` raises a plain RuntimeError."""

    def __init__(self, at: int, **kw) -> None:
        from armctl.hal.rig import load_rig

        super().__init__(load_rig(None), **kw)
        self.at = at
        self.closed = False

    def exchange(self, command_kpa):
        if self.exchanges + 1 == self.at:
            raise RuntimeError("driver bug")
        return super().exchange(command_kpa)

    def close(self) -> None:
        self.closed = True
        super().close()


def test_exception_in_loop_ends_in_safe_state(tmp_path):
    back = ExplodingBackend(at=7)
    res, path = _run(tmp_path, make_schedule([("up", A, 50)]), backend=back)
    assert res.exit_code == 1 and "internal error: RuntimeError: driver bug" in res.reason
    assert res.samples == 6 and back.closed and res.error
    _, topics = assert_safe_end(path, 1)
    tb = [o for _, o in topics["/run/event"] if o["event"] == "traceback"]
    assert tb and "driver bug" in tb[0]["message"]


@pytest.mark.parametrize(
    "obs,reason",
    [
        (RecordingObserver(fault_at=5), "observer 'rec' fault: camera lost"),
        (RecordingObserver(raise_at=5), "log fault: observer 'rec' on_sample raised ValueError"),
        (RecordingObserver(capture_raises=True), "internal error: RuntimeError: camera exploded"),
    ],
    ids=["fault", "on_sample-raises", "on_capture-raises"],
)
def test_observer_faults_abort_safely(tmp_path, obs, reason):
    sch = make_schedule([("up", A, 30), ("cap", A, 1), ("down", Z, 200)])
    res, path = _run(tmp_path, sch, observers=[obs], time_source=None)
    assert res.exit_code == 1 and res.reason.startswith(reason), res.reason
    assert obs.stopped and res.samples < 231
    assert_safe_end(path, 1)


def test_vent_not_confirmed_fails_the_run(tmp_path):
    back = create_backend("fake", options={"vent_fails": "true"})
    res, path = _run(tmp_path, make_schedule([("up", A, 5)]), backend=back)
    assert res.exit_code == 1 and not res.vented
    assert "did not confirm the vent" in res.reason
    assert res.extra["notes"] == ["vent attempt 1 not confirmed", "vent attempt 2 not confirmed"]
    log, topics = read_log(path)
    assert log.metadata()["run_status"]["vented"] == "false"
    assert commands(topics)[-1]["kpa"] == Z  # the zero command is still logged


class NanBackend(FakeBackend):
    """The fake rig whose s1c2 monitor is unplugged (reads NaN) and s1c1 reads 300 kPa."""

    def __init__(self) -> None:
        from armctl.hal.rig import load_rig

        super().__init__(load_rig(None))

    def exchange(self, command_kpa):
        r = super().exchange(command_kpa)
        r.measured_kpa = r.measured_kpa.copy()
        if self.exchanges % 2:
            r.measured_kpa[1] = np.nan
        else:
            r.measured_kpa[0] = 300.0
        return r


def test_unknown_and_out_of_range_measurements_never_crash(tmp_path):
    sch = make_schedule([("up", A, 20)], max_kpa=400.0)
    res, path = _run(tmp_path, sch, backend=NanBackend())
    assert res.exit_code == 0, res.reason
    assert res.predictions_clipped == 10 and res.prediction_errors == 10
    validate_all(path)
    _, topics = read_log(path)
    measured = lt.SOURCE["measured"]
    meas_states = [o for _, o in topics["/prediction/state"] if o["source"] == measured]
    clipped = [s for s in meas_states if s["flags"] & lt.STATE_FLAGS["clipped"]]
    assert len(clipped) == 10 and all(s["ok"] for s in clipped)
    unknown = [s for s in meas_states if s["flags"] & lt.STATE_FLAGS["pressure_unknown"]]
    assert len(unknown) == 10 and all(not s["ok"] and math.isnan(s["tip_mm"][0]) for s in unknown)
    # the text behind the flags is on /prediction/event, each time it changes (every sample)
    said = [o["message"] for _, o in topics["/prediction/event"]]
    assert sum(m.startswith("measured prediction: clipped to the calibrated range: s1c1 300.00")
               for m in said) == 10  # fmt: skip
    assert said.count("measured prediction: pressures unknown") == 10
    unknown = [o["kpa"][1] for _, o in topics["/pressure/measured"]]
    assert sum(math.isnan(v) for v in unknown) == 10  # NaN: not reported (log format 2)


def test_incompatible_schedule_is_input_error_and_log_is_closed(tmp_path):
    from armctl.protocol.schedule import Schedule, Segment

    z = np.zeros(3)
    sch = Schedule("three", 100.0, 3, (Segment(0, "hold", "h", z, z, 3),), np.full(3, 100.0))
    path = tmp_path / "bad.mcap"
    back = create_backend("fake")
    with pytest.raises(InputError, match="3 chambers but backend 'fake' has 6"):
        run_schedule(sch, back, arm=ARM, log=LogWriter(path), run_dir=tmp_path)
    log, topics = read_log(path)
    assert log.metadata()["run_status"]["exit_code"] == "2"
    assert "/pressure/command" not in topics


def test_prediction_rate_cap_at_high_rates(tmp_path):
    sch = make_schedule([("up", A, 40)], rate_hz=400.0)
    res, path = _run(tmp_path, sch)
    assert res.exit_code == 0
    _, topics = read_log(path)
    assert len(topics["/pressure/command"]) == 41  # every sample (+ the final zeros)
    samples = sorted({o["sample"] for _, o in topics["/prediction/state"]})
    assert samples == list(range(0, 40, 4))  # 400 Hz capped at 100 Hz: every 4th sample
    assert len(topics["/prediction/backbone"]) == 1  # 3D topics at most 10 Hz: sample 0 of 0.1 s


class NoPortBackend(FakeBackend):
    """A backend whose port turns out not to exist when it is opened."""

    def __init__(self) -> None:
        from armctl.hal.rig import load_rig

        super().__init__(load_rig(None))

    def open(self) -> None:
        raise InputError("serial port /dev/ttyNOPE does not exist", field="--port")


def test_input_error_before_motion_raises_after_the_safe_state(tmp_path):
    path = tmp_path / "noport.mcap"
    obs = RecordingObserver()
    with pytest.raises(InputError, match="does not exist"):
        run_schedule(
            make_schedule([("up", A, 5)]),
            NoPortBackend(),
            arm=ARM,
            log=LogWriter(path),
            run_dir=tmp_path,
            observers=[obs],
        )
    log, topics = read_log(path)
    status = log.metadata()["run_status"]
    assert status["exit_code"] == "2" and status["samples"] == "0"
    assert "/pressure/command" not in topics or commands(topics)[-1]["step_index"] == -1
    assert not obs.started


def test_a_command_the_backend_refuses_mid_run_is_a_fault(tmp_path):
    # a hand-built schedule past the regulators' 500 kPa (compile_protocol would refuse it)
    sch = make_schedule([("up", A, 5), ("way up", [600.0, 0, 0, 0, 0, 0], 20)], max_kpa=900)
    res, path = _run(tmp_path, sch)
    assert res.exit_code == 1 and res.reason.startswith("command rejected: channel 1"), res.reason
    ok = [bool(np.all(sch.segments[1].command(j) <= 500)) for j in range(20)]
    assert res.samples == 5 + ok.index(False)  # the first refused command ends the run
    assert_safe_end(path, 1)


def test_realtime_run_restores_the_scheduling_policy(tmp_path):
    import os
    import threading

    before = os.sched_getscheduler(0)
    helper = threading.Thread(target=threading.Event().wait, args=(3,), daemon=True)
    helper.start()
    helper_before = os.sched_getscheduler(helper.native_id)
    res, path = _run(tmp_path, make_schedule([("up", A, 20)]), time_source=None, realtime=True)
    assert res.exit_code == 0
    notes = res.extra.get("notes", [])
    assert not notes or all("realtime priority" in n for n in notes), notes
    assert os.sched_getscheduler(0) == before
    assert os.sched_getscheduler(helper.native_id) == helper_before
    assert_safe_end(path, 0)
