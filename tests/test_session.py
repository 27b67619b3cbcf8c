"""RunSession (armctl/runner/session.py): the output rule, the clean-up on every path, the
live slot, "invalid input -> no file left" (replay too), and the runner's import seams."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest

from armctl.errors import CommandRejected, InputError, OutOfRangeError
from armctl.hal.registry import create_backend
from armctl.log.writer import LogWriter
from armctl.runner.clock import VirtualClock
from armctl.runner.session import LiveServer, RunSession, make_run_observers
from armctl.runner.setup import LIVE_STEPS

ROOT = Path(__file__).resolve().parents[1]


class Recorder:
    """An observer that records what the run did to it (exact exchange: no mock library)."""

    name = "recorder"

    def __init__(self, fail_start: bool = False) -> None:
        self.fail_start = fail_start
        self.calls: list[str] = []

    def start(self, ctx) -> None:  # noqa: ANN001
        self.calls.append("start")
        if self.fail_start:  # half-way: a device opened, then the failure
            raise RuntimeError("second camera not found")

    def on_capture(self, *a) -> None:  # noqa: ANN002
        pass

    def on_sample(self, *a) -> None:  # noqa: ANN002
        pass

    def fault(self) -> None:
        return None

    def stop(self) -> None:
        self.calls.append("stop")


class Live:
    def __init__(self) -> None:
        self.calls: list[object] = []

    def attach(self, log) -> None:  # noqa: ANN001
        self.calls.append(("attach", log.path))

    def stop(self) -> None:
        self.calls.append("stop")


def _schedule(n: int = 5):
    from armctl.protocol.schedule import Schedule, Segment

    z = np.zeros(6)
    seg = Segment(step_index=0, kind="hold", label="hold", start_kpa=z, end_kpa=z, n_samples=n)
    return Schedule(name="t", rate_hz=100.0, n_channels=6, segments=(seg,),
                    max_pressure_kpa=np.full(6, 100.0))


def test_an_observer_whose_start_failed_half_way_and_the_ones_after_it_are_stopped(tmp_path):
    from armctl.runner.engine import run_schedule

    ok, bad, later = Recorder(), Recorder(fail_start=True), Recorder()
    res = run_schedule(_schedule(), create_backend("fake"), arm=None,
                       log=LogWriter(tmp_path / "a.mcap"), observers=[ok, bad, later],
                       time_source=VirtualClock(), install_signals=False)
    assert res.exit_code == 1 and "second camera not found" in res.reason
    assert ok.calls == ["start", "stop"] and bad.calls == ["start", "stop"]
    assert later.calls == ["stop"]  # never started, still released (it may hold a device)


def test_session_runs_attaches_and_the_live_server_follows_the_log(tmp_path):
    live = Live()
    assert isinstance(live, LiveServer)
    obs = Recorder()
    out = tmp_path / "s.mcap"
    with RunSession(out, given=True, force=False, backend=create_backend("fake"),
                    observers=[obs], live=live) as s:
        s.attach("notes/a.txt", b"hello", "text/plain")
        res = s.run(_schedule(), arm=None, time_source=VirtualClock(), install_signals=False)
    assert res.exit_code == 0 and res.log_path == str(out) and res.samples == 5
    assert live.calls == [("attach", out), "stop"] and obs.calls == ["start", "stop"]
    from armctl.log.reader import open_log

    log = open_log(out)
    assert [a.name for a in log.attachments()] == ["notes/a.txt"]
    assert log.metadata()["run_status"]["exit_code"] == "0"


def test_invalid_input_in_set_up_leaves_no_file_and_releases_everything(tmp_path):
    live, obs, out = Live(), Recorder(), tmp_path / "bad.mcap"
    backend = create_backend("fake")
    with (
        pytest.raises(InputError, match="no such thing"),
        RunSession(out, given=True, force=False, backend=backend, observers=[obs], live=live),
    ):
        assert out.exists()  # the log is open during set-up
        raise InputError("no such thing", field="--arm")
    assert not out.exists() and obs.calls == ["stop"] and live.calls[-1] == "stop"


def test_another_error_in_set_up_keeps_the_log_finished_with_its_reason(tmp_path):
    out = tmp_path / "kept.mcap"
    with (
        pytest.raises(OSError),
        RunSession(out, given=True, force=False, backend=create_backend("fake")),
    ):
        raise OSError("protocol file vanished")
    from armctl.log.reader import open_log

    st = open_log(out).metadata()["run_status"]
    assert st["exit_code"] == "1" and "protocol file vanished" in st["reason"]


def test_a_default_name_taken_meanwhile_moves_on_and_a_given_one_is_refused(tmp_path):
    taken = tmp_path / "run.mcap"
    taken.write_bytes(b"someone else's")
    with RunSession(taken, given=False, force=False, backend=create_backend("fake")) as s:
        res = s.run(_schedule(), arm=None, time_source=VirtualClock(), install_signals=False)
    assert s.out == tmp_path / "run-2.mcap" and res.log_path == str(s.out)
    assert taken.read_bytes() == b"someone else's"
    with (
        pytest.raises(InputError, match="--force"),
        RunSession(taken, given=True, force=False, backend=create_backend("fake")),
    ):
        pass
    assert taken.read_bytes() == b"someone else's"


def test_a_rejected_command_is_its_own_error_not_input():
    assert not issubclass(CommandRejected, InputError)
    assert not issubclass(CommandRejected, OutOfRangeError)
    b = create_backend("fake")
    b.open()
    with pytest.raises(CommandRejected) as e:
        b.exchange(np.array([0, 0, 0, 0, 501.0, 0]))
    assert e.value.channel == 4 and "never clamped" in str(e.value)


class NoPortBackend:
    """The fake rig whose port turns out missing when the run opens it (nothing moves)."""

    def __new__(cls):  # noqa: ANN204
        from armctl.hal.fake import FakeBackend
        from armctl.hal.rig import load_rig

        class _NoPort(FakeBackend):
            def open(self) -> None:
                raise InputError("serial port /dev/ttyNOPE does not exist", field="--port")

        return _NoPort(load_rig(None))


def test_the_run_refusing_before_motion_leaves_no_log(tmp_path):
    obs, live, out = Recorder(), Live(), tmp_path / "never.mcap"
    with (
        pytest.raises(InputError, match="does not exist"),
        RunSession(out, given=True, force=False, backend=NoPortBackend(), observers=[obs],
                   live=live) as s,
    ):
        s.run(_schedule(), arm=None, time_source=VirtualClock(), install_signals=False)
    assert not out.exists() and obs.calls == ["stop"] and live.calls[-1] == "stop"


def test_replay_leaves_no_log_when_nothing_moved(tmp_path):
    from armctl.replay.drive import replay_log
    from armctl.runner import execute_protocol

    src = tmp_path / "src.mcap"
    execute_protocol(ROOT / "protocols" / "demo.yaml", out=src, tracker="none",
                     time_source=VirtualClock(), install_signals=False, predict=False)
    out = tmp_path / "replay.mcap"
    # /dev/null passes every check before the run (it exists, a character device): the run
    # finds it is no serial port when it opens the backend, before the first exchange
    with pytest.raises(InputError, match="/dev/null is not a serial port"):
        replay_log(src, backend="itv0030", port="/dev/null", out=out, tracker="none",
                   install_signals=False)
    assert not out.exists() and not list(tmp_path.glob("replay*"))


def test_stereo_without_cameras_and_stereo_tracker_without_file_are_refused():
    from armctl.protocol.cameras import CameraSetup

    with pytest.raises(InputError, match="--stereo needs cameras"):
        make_run_observers(CameraSetup(), "fake", stereo="stereo.yaml")
    with pytest.raises(InputError, match="needs --stereo"):
        make_run_observers(CameraSetup(), "stereo")


def _imports(path: Path) -> set[str]:
    """Every module a file imports, at module level and inside functions."""
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
            names.update(f"{node.module}.{a.name}" for a in node.names)
    return names


def test_the_runner_does_not_know_who_drives_a_segment():
    files = sorted((ROOT / "armctl" / "runner").glob("*.py"))
    assert len(files) > 10
    for f in files:
        bad = [m for m in _imports(f) if m.split(".")[:2] in (["armctl", "control"],
                                                             ["armctl", "vision"])]
        assert not bad, f"{f.name} imports {bad}"
    # the goto/path steps come in through the live-step registry, as a plugin's would
    assert "goto" in LIVE_STEPS.names()
    from armctl.control.steps import attach_loops

    assert LIVE_STEPS.load("goto") is attach_loops


def test_no_capability_probes_left_where_the_issue_named_them():
    for rel in ("runner/execute.py", "runner/engine.py", "control/steps.py", "control/run.py"):
        tree = ast.parse((ROOT / "armctl" / rel).read_text())
        probes = [
            node.args[1].value
            for node in ast.walk(tree)
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
            and node.func.id in ("hasattr", "getattr") and len(node.args) > 1
            and isinstance(node.args[1], ast.Constant)
            and node.args[1].value in ("failure", "add_listener", "frame_listeners",
                                       "set_sample_period")
        ]
        assert not probes, (rel, probes)


def test_a_non_observer_is_refused_before_anything_moves(tmp_path):
    from armctl.log.reader import open_log
    from armctl.runner.engine import run_schedule

    backend = create_backend("fake")
    with pytest.raises(InputError, match="object is not a run observer.*has no name, start"):
        run_schedule(_schedule(), backend, arm=None, log=LogWriter(tmp_path / "x.mcap"),
                     observers=[Recorder(), object()], install_signals=False)
    assert open_log(tmp_path / "x.mcap").metadata()["run_status"]["exit_code"] == "2"
    assert backend.exchanges == 0


def test_what_a_refused_observer_lacks_is_named():
    from armctl.runner.observers import Observer, not_an_observer

    class Half:  # a plugin's tracker without name, fault() and the rest
        def start(self, ctx) -> None: ...  # noqa: ANN001

    assert not isinstance(Half(), Observer) and isinstance(Recorder(), Observer)
    assert not_an_observer(Half()) == (
        "Half is not a run observer (armctl.runner.observers.Observer): it has no name, "
        "on_capture, on_sample, fault, stop"
    )
