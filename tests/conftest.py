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


@pytest.fixture(params=("emulator", "firmware"))
def board_target(request) -> str:
    """The board a driver-vs-board test runs against: the Python emulator, or the firmware
    in simavr (``armctl emulate --firmware``); see _hardware_helpers.target_emulator."""
    return request.param
