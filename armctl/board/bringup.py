"""Bring-up of a wire protocol v1 board: identify it, step-test each channel, flash it.

:func:`board_info` and :func:`board_test` talk to the board through the ``itv0030``
backend (the same driver a run uses); the step test is a run of its own schedule (logged,
vented on every exit: :class:`armctl.runner.session.RunSession`). :func:`flash_command` is
the avrdude command line for an Arduino Mega 2560 with its stock bootloader.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from armctl.hal.itv0030 import Itv0030Backend
from armctl.hal.rig import RigConfig
from armctl.protocol.schedule import Schedule, Segment
from armctl.runner.session import RunSession, check_out, rig_file
from armctl.runner.setup import free_out_path
from armctl.wire import protocol as P


def _ascii_id(board_id: int) -> str:
    raw = board_id.to_bytes(4, "little")
    return raw.decode("ascii") if all(32 <= b < 127 for b in raw) else ""


def open_board(port: str, rig: RigConfig, *, baud: int | None = None) -> Itv0030Backend:
    """Open the backend for bring-up: no idle heartbeats, full scales reported not enforced."""
    b = Itv0030Backend(rig, port, baud=baud, heartbeat=False, check_rig=False)
    b.open()
    return b


def board_info(port: str, rig: RigConfig, *, baud: int | None = None) -> dict[str, Any]:
    """Identity, status and the monitor readings. Opening the session clears the RESET and
    WATCHDOG flags (docs/wire-protocol.md section 8), so the flags are those after that."""
    b = open_board(port, rig, baud=baud)
    try:
        ident = b.identity
        assert ident is not None
        st = b.status()
        rd = b.read()
    finally:
        b.close()
    names = [c.name for c in rig.channels]
    fs_kpa = [fs / P.DKPA_PER_KPA for fs in ident.full_scale_dkpa]
    return {
        "ok": True,
        "port": port,
        "baud": b.baud,
        "protocol": f"{ident.major}.{ident.minor}",
        "board_id": f"0x{ident.board_id:08x}",
        "board_name": _ascii_id(ident.board_id),
        "n_channels": ident.n_channels,
        "full_scale_kpa": fs_kpa,
        "rig_full_scale_kpa": rig.max_kpa().tolist(),
        "full_scale_matches_rig": fs_kpa == rig.max_kpa().tolist(),
        "watchdog_ms": st.watchdog_ms,
        "uptime_ms": st.uptime_ms,
        "crc_errors": st.crc_errors,
        "last_error": st.last_error,
        "board_flags": P.board_flag_names(rd.board_flags),
        "channels": [
            {
                "channel": i + 1,
                "name": names[i],
                "monitor_kpa": None
                if rd.channel_flags[i] & P.CF_NO_MONITOR
                else rd.monitor_dkpa[i] / P.DKPA_PER_KPA,
                "setpoint_kpa": rd.setpoint_dkpa[i] / P.DKPA_PER_KPA,
                "flags": [n for bit, n in P.CHANNEL_FLAG_NAMES.items() if rd.channel_flags[i] & bit]
                + (["no_monitor"] if rd.channel_flags[i] & P.CF_NO_MONITOR else []),
            }
            for i in range(ident.n_channels)
        ],
    }


@dataclass
class ChannelResult:
    channel: int  # 1-based
    name: str
    ok: bool
    target_kpa: float
    reached_kpa: float | None  # mean monitor over the last 20 % of the hold (None: no reading)
    offset_kpa: float | None  # reached - target
    response_s: float | None  # command to 90 % of the step (None: never)
    others_max_kpa: float  # the largest reading on any other channel (wiring check)
    vented_kpa: float | None  # reading after venting (None: the test stopped before)
    problem: str


class _Readings:
    """Observer keeping every sample's measured pressures (called on the run's log thread)."""

    name = "board-test"

    def __init__(self) -> None:
        self.measured: dict[int, np.ndarray] = {}

    def start(self, ctx: Any) -> None:
        return None

    def on_capture(self, mono_ns: int, sample: int, label: str, tags: dict[str, Any]) -> None:
        return None

    def on_sample(
        self, mono_ns: int, sample: int, command_kpa: np.ndarray, measured_kpa: np.ndarray
    ) -> None:
        self.measured[int(sample)] = np.array(measured_kpa, dtype=float)

    def fault(self) -> str | None:
        return None

    def stop(self) -> None:
        return None


def step_schedule(rig: RigConfig, max_kpa: float, n_hold: int, n_vent: int, rate_hz: float):
    """Each channel in turn: ``max_kpa`` for ``n_hold`` samples, then 0 kPa for ``n_vent``."""
    n = rig.n_channels
    segs = []
    zeros = np.zeros(n)
    for ch in range(n):  # holds (start == end): the step is sent at the segment's first sample
        cmd = np.zeros(n)
        cmd[ch] = max_kpa
        segs.append(Segment(ch, "hold", f"channel {ch + 1} at {max_kpa:g} kPa", cmd, cmd, n_hold,
                            tags={"channel": ch + 1}))
        segs.append(Segment(ch, "vent", f"channel {ch + 1} vented", zeros, zeros, n_vent,
                            tags={"channel": ch + 1}))
    return Schedule(
        name="board test", rate_hz=rate_hz, n_channels=n, segments=tuple(segs),
        max_pressure_kpa=np.asarray(rig.max_kpa(), dtype=float),
        meta={"protocol": "board test", "steps": [
            {"index": ch, "kind": "hold", "label": f"channel {ch + 1}"} for ch in range(n)]},
    )  # fmt: skip


def _judge(ch: int, name: str, hold: list[tuple[float, np.ndarray]],
           vent: list[np.ndarray], max_kpa: float, tol: float) -> ChannelResult:
    mine = np.array([m[ch] for _t, m in hold])
    tail = mine[int(len(mine) * 0.8) :]
    mean = float(np.mean(tail)) if len(tail) else float("nan")
    reached = round(mean, 2) if np.isfinite(mean) else None
    t90 = next((t for t, m in hold if m[ch] >= 0.9 * max_kpa), None)
    others = max((float(np.nanmax(np.abs(np.delete(m, ch)))) for _t, m in hold), default=0.0)
    last = float(vent[-1][ch]) if vent else float("nan")
    vented = round(last, 2) if np.isfinite(last) else None
    problem = ""
    if reached is None:
        problem = "no monitor reading"
    elif abs(reached - max_kpa) > tol:
        problem = f"monitor reached {reached:.1f} kPa, not {max_kpa:g} +/- {tol:g}"
    elif others > tol:
        problem = f"another channel read {others:.1f} kPa (wiring swapped?)"
    elif vented is not None and abs(vented) > tol:
        problem = f"still {vented:.1f} kPa after venting"
    return ChannelResult(
        ch + 1, name, not problem, max_kpa, reached,
        None if reached is None else round(reached - max_kpa, 2),
        None if t90 is None else round(t90, 3), round(others, 2), vented, problem,
    )  # fmt: skip


def board_test(
    port: str,
    rig: RigConfig,
    *,
    max_kpa: float = 30.0,
    hold_s: float = 1.5,
    tol_kpa: float | None = None,
    baud: int | None = None,
    period_s: float = 0.02,
    out: str | Path | None = None,
    force: bool = False,
    runs_dir: str | Path = "runs",
    install_signals: bool = True,
    time_source: Any = None,
) -> dict[str, Any]:
    """Step each channel in turn to ``max_kpa`` for ``hold_s``, check that its monitor
    follows within ``tol_kpa`` (default: the rig's health-check tolerance, 2 % F.S.) and
    that no other channel moves, then vent it. It is a run (:mod:`armctl.runner.session`):
    logged to ``out`` (default ``runs/<UTC time>-board-test.mcap``), the interlock at the
    rig's full scale, every chamber vented on every exit. A board fault flag (a regulator
    without supply, stuck) stops it as it stops any run: that channel fails with the reason,
    the ones after it are listed as ``untested``."""
    tol = float(tol_kpa if tol_kpa is not None else rig.sim.fault_tol_fs * rig.max_kpa().min())
    names = [c.name or f"ch{i + 1}" for i, c in enumerate(rig.channels)]
    rate = 1.0 / float(period_s)
    n_hold = max(1, round(hold_s * rate))
    n_vent = max(1, round(min(hold_s, 1.0) * rate))
    schedule = step_schedule(rig, max_kpa, n_hold, n_vent, rate)
    path = Path(out) if out is not None else free_out_path("board-test", runs_dir)
    check_out(path, force)
    backend = Itv0030Backend(rig, port, baud=baud, heartbeat=False, check_rig=False)
    readings = _Readings()
    with RunSession(path, given=out is not None, force=force, backend=backend,
                    observers=[readings]) as session:  # fmt: skip
        rf = rig_file(rig)
        if rf is not None:
            session.attach(f"rig/{rf[0]}", rf[1])
        meta = {"command": "board test", "port": port, "max_kpa": max_kpa, "hold_s": hold_s,
                "tol_kpa": tol}  # fmt: skip
        run = session.run(schedule, arm=None, run_meta=meta, install_signals=install_signals,
                          time_source=time_source)  # fmt: skip
    results: list[ChannelResult] = []
    for ch in range(rig.n_channels):
        s0 = ch * (n_hold + n_vent)
        hold = [((k - s0) / rate, readings.measured[k]) for k in range(s0, s0 + n_hold)
                if k in readings.measured]  # fmt: skip
        vent = [readings.measured[k] for k in range(s0 + n_hold, s0 + n_hold + n_vent)
                if k in readings.measured]  # fmt: skip
        if len(hold) < n_hold or len(vent) < n_vent:  # the run stopped during this channel
            if hold:  # a board fault flag, the interlock, Ctrl-C: this channel failed
                partial = _judge(ch, names[ch], hold, vent, max_kpa, tol)
                results.append(replace(partial, ok=False, problem=f"test stopped: {run.reason}"))
            break
        results.append(_judge(ch, names[ch], hold, vent, max_kpa, tol))
    done = run.exit_code == 0 and len(results) == rig.n_channels
    return {
        "ok": done and all(r.ok for r in results),
        "exit_code": run.exit_code,
        "reason": run.reason,
        "port": port,
        "max_kpa": max_kpa,
        "hold_s": hold_s,
        "tol_kpa": tol,
        "channels": [asdict(r) for r in results],
        "untested": list(range(len(results) + 1, rig.n_channels + 1)),
        "out": run.log_path,
    }


def flash_command(port: str, hex_file: Path) -> list[str]:
    """avrdude for a Mega 2560 through its bootloader (flash only, no chip erase)."""
    return [
        "avrdude", "-p", "m2560", "-c", "wiring", "-P", port, "-b", "115200", "-D",
        "-U", f"flash:w:{hex_file}:i",
    ]  # fmt: skip
