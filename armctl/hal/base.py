"""Structural interfaces for hardware. Backends and cameras are plain classes that match these.

A pressure backend drives N chambers (segment-major order) and is used by the runner once
per sample through :meth:`PressureBackend.exchange`: set every channel and read back the
measured pressures in one step (the serial board does this in one frame).

Safety contract: :meth:`vent` commands 0 kPa on every channel, must be safe to call at any
time (also after a fault, also twice) and must not raise for a lost link (it reports
failure by returning False). Out-of-range commands raise, they are never clamped.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from armctl.errors import CommandRejected


@dataclass(slots=True)
class Reading:
    """One exchange's result. ``measured_kpa`` has one value per channel (NaN if unknown)."""

    measured_kpa: np.ndarray
    t_ns: int  # host monotonic time (time.monotonic_ns) when the reading was taken
    faults: tuple[str, ...] = ()  # board/channel fault flags seen in this exchange
    retries: int = 0  # how many retries this exchange needed (serial backends)
    confirmed: bool = True  # False: no valid reply in time; the command may not have arrived
    extra: dict[str, Any] = field(default_factory=dict)


def reject_out_of_range(cmd: np.ndarray, ok: np.ndarray, max_kpa: np.ndarray) -> None:
    """CommandRejected for the first channel whose ``ok`` mask is False (the safety contract:
    out-of-range commands are rejected, never clamped)."""
    if not ok.all():
        i = int(np.flatnonzero(~ok)[0])
        raise CommandRejected(
            f"channel {i + 1}: {cmd[i]!r} kPa is outside 0..{max_kpa[i]:g} kPa "
            "(commands are rejected, never clamped)",
            channel=i,
        )


@runtime_checkable
class PressureBackend(Protocol):
    name: str
    n_channels: int

    def open(self) -> None:
        """Connect and make ready (e.g. wait for a banner). Raises BackendError."""

    def exchange(self, command_kpa: np.ndarray) -> Reading:
        """Command every channel (kPa) and return the measured pressures. Raises BackendError."""

    def vent(self) -> bool:
        """Command 0 kPa on every channel. Best effort, never raises; True if confirmed."""

    def close(self) -> None:
        """Release the connection. Never raises."""

    def describe(self) -> dict[str, Any]:
        """JSON-able description for the log's metadata (backend, port, board id, ...)."""


@runtime_checkable
class Paced(Protocol):
    """A backend whose exchanges must fit the run loop's sample period (serial links).

    The runner (and ``replay``'s checks, before any file exists) calls
    :meth:`set_sample_period` once before the first sample."""

    def set_sample_period(self, period_s: float) -> None:
        """Fit one exchange into ``period_s``; InputError when the link is too slow for it."""
