"""Shared pytest settings. Area helpers live in tests/_<area>_helpers.py."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

ROOT = Path(__file__).resolve().parents[1]
# Some modules import `tests._x_helpers`: importable with `.venv/bin/pytest` too, not only
# with `python -m pytest` (which puts the working directory on sys.path).
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

# Shared, noisy 2-core machines: no per-example deadlines; CI gets a fixed, derandomized profile.
settings.register_profile(
    "armctl", deadline=None, suppress_health_check=[HealthCheck.too_slow], max_examples=100
)
settings.register_profile(
    "ci", parent=settings.get_profile("armctl"), derandomize=True, print_blob=True
)
settings.load_profile("ci" if os.environ.get("CI") else "armctl")

# Subprocess tests run the same interpreter as pytest.
os.environ.setdefault("ARMCTL_TEST_PYTHON", sys.executable)


@pytest.fixture(scope="session", autouse=True)
def _own_lock_dir(tmp_path_factory: pytest.TempPathFactory):
    """Port and camera locks (armctl.hal.portlock) in this session's own directory, unless
    ARMCTL_LOCK_DIR is set: two test sessions (xdist workers, or another checkout's suite on
    the same machine) never see each other's locks on the pylon emulation's camera serials.
    Tests of the lock directory itself set or unset the variable with monkeypatch."""
    if os.environ.get("ARMCTL_LOCK_DIR"):
        yield
        return
    os.environ["ARMCTL_LOCK_DIR"] = str(tmp_path_factory.mktemp("locks"))
    yield
    os.environ.pop("ARMCTL_LOCK_DIR", None)


@pytest.fixture(params=("emulator", "firmware"))
def board_target(request) -> str:
    """The board a driver-vs-board test runs against: the Python emulator, or the firmware
    in simavr (``armctl emulate --firmware``); see _hardware_helpers.target_emulator."""
    return request.param


# ---------------------------------------------------------------- pytest-xdist (scripts/test)
# The modules that time real things (pty links, simavr, live WebSocket ports, pylon's Basler
# emulation, camera triggers, the run loop's lateness and real-time priority, port and camera
# locks, terminals) are marked `timed`. scripts/test runs the rest on xdist workers (`-n`,
# `--dist loadgroup`) and then the timed tests in one process, alone: beside the CPU-heavy
# modules on a loaded 2-core machine they lost samples (a pty demo 341 of 841 unconfirmed, a
# firmware DAC update), and a lower priority for the rest starved its fast fake-rig runs.
# Under xdist each module is one group, so its module-scoped fixtures (a run's log made once,
# read by many tests) are made once, on one worker; timed modules, if run there, are one
# group (one at a time). A single test of another module may carry @pytest.mark.timed itself
# (it then runs in the timed pass).
TIMED_GROUP = "timed"
TIMED_MODULES = (
    "test_serial_*.py",
    "test_firmware_*.py",
    "test_live_*.py",
    "test_camera_basler.py",
    "test_camera_run.py",
    "test_camera_observer.py",
    "test_cli_quiet.py",
    "test_run_lateness.py",
    "test_run_engine.py",
    "test_runner_clock.py",
    "test_replay_timing.py",
    "test_run_signals_after.py",
    "test_hal_portlock.py",
    "test_port_paths.py",
    "test_wire_board.py",
)
# The longest modules start first, so the run's tail is short ones (after the timed group; the
# order of a --durations=0 run at 69a7a6a, 152 s down to 22 s per module on one process).
FIRST_MODULES = (
    "test_analysis_identify.py",
    "test_new_user.py",
    "test_benchmarks_quick.py",
    "test_truearm_bench.py",
    "test_analysis_experiments.py",
    "test_run_cli.py",
    "test_control_stereo.py",
    "test_vision_track.py",
)


def _is_timed(path: Path) -> bool:
    import fnmatch

    return any(fnmatch.fnmatch(path.name, pat) for pat in TIMED_MODULES)


@pytest.hookimpl(tryfirst=True)  # before `-m` deselects by the marker
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        if _is_timed(item.path):
            item.add_marker(pytest.mark.timed)
    if not hasattr(config, "workerinput"):
        return  # not an xdist worker: pytest's own order, no groups

    def rank(item: pytest.Item) -> tuple[int, int]:
        name = item.path.name
        if _is_timed(item.path):
            return (0, 0)
        if name in FIRST_MODULES:
            return (1, FIRST_MODULES.index(name))
        return (2, 0)

    for item in items:
        group = TIMED_GROUP if _is_timed(item.path) else item.path.name
        item.add_marker(pytest.mark.xdist_group(group))
    items.sort(key=rank)  # stable: collection order within a rank
