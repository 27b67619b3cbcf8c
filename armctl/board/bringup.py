"""Bring-up of a wire protocol v1 board: identify it, step-test each channel, flash it.

:func:`board_info` and :func:`board_test` talk to the board through the ``itv0030``
backend (the same driver a run uses); :func:`flash_command` is the avrdude command line for
an Arduino Mega 2560 with its stock bootloader.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from armctl.hal.itv0030 import Itv0030Backend
from armctl.hal.rig import RigConfig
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
    reached_kpa: float  # mean monitor over the last 20 % of the hold
    offset_kpa: float  # reached - target
    response_s: float | None  # command to 90 % of the step (None: never)
    others_max_kpa: float  # the largest reading on any other channel (wiring check)
    vented_kpa: float  # reading after venting
    problem: str


def _sample(b: Itv0030Backend, cmd: np.ndarray, seconds: float, period: float):
    t0 = time.monotonic()
    out = []
    while (now := time.monotonic()) - t0 < seconds:
        r = b.exchange(cmd)
        out.append((now - t0, r.measured_kpa.copy()))
        time.sleep(max(0.0, period - (time.monotonic() - now)))
    return out


def board_test(
    port: str,
    rig: RigConfig,
    *,
    max_kpa: float = 30.0,
    hold_s: float = 1.5,
    tol_kpa: float | None = None,
    baud: int | None = None,
    period_s: float = 0.02,
) -> dict[str, Any]:
    """Step each channel in turn to ``max_kpa`` for ``hold_s``, check that its monitor
    follows within ``tol_kpa`` (default: the rig's health-check tolerance, 2 % F.S.) and
    that no other channel moves, then vent it. Every channel is vented at the end."""
    tol = float(tol_kpa if tol_kpa is not None else rig.sim.fault_tol_fs * rig.max_kpa().min())
    names = [c.name or f"ch{i + 1}" for i, c in enumerate(rig.channels)]
    n = rig.n_channels
    results: list[ChannelResult] = []
    b = open_board(port, rig, baud=baud)
    try:
        for ch in range(n):
            cmd = np.zeros(n)
            cmd[ch] = max_kpa
            hold = _sample(b, cmd, hold_s, period_s)
            vent = _sample(b, np.zeros(n), min(hold_s, 1.0), period_s)
            mine = np.array([m[ch] for _t, m in hold])
            tail = mine[int(len(mine) * 0.8) :]
            reached = float(np.mean(tail)) if len(tail) else float("nan")
            t90 = next((t for t, m in hold if m[ch] >= 0.9 * max_kpa), None)
            others = max(
                (float(np.nanmax(np.abs(np.delete(m, ch)))) for _t, m in hold), default=0.0
            )
            vented = float(vent[-1][1][ch]) if vent else float("nan")
            problem = ""
            if not np.isfinite(reached):
                problem = "no monitor reading"
            elif abs(reached - max_kpa) > tol:
                problem = f"monitor reached {reached:.1f} kPa, not {max_kpa:g} +/- {tol:g}"
            elif others > tol:
                problem = f"another channel read {others:.1f} kPa (wiring swapped?)"
            elif abs(vented) > tol:
                problem = f"still {vented:.1f} kPa after venting"
            results.append(
                ChannelResult(
                    ch + 1,
                    names[ch],
                    not problem,
                    max_kpa,
                    round(reached, 2),
                    round(reached - max_kpa, 2),
                    None if t90 is None else round(t90, 3),
                    round(others, 2),
                    round(vented, 2),
                    problem,
                )
            )
    finally:
        b.vent()
        b.close()
    return {
        "ok": all(r.ok for r in results),
        "port": port,
        "max_kpa": max_kpa,
        "hold_s": hold_s,
        "tol_kpa": tol,
        "channels": [asdict(r) for r in results],
    }


def flash_command(port: str, hex_file: Path) -> list[str]:
    """avrdude for a Mega 2560 through its bootloader (flash only, no chip erase)."""
    return [
        "avrdude", "-p", "m2560", "-c", "wiring", "-P", port, "-b", "115200", "-D",
        "-U", f"flash:w:{hex_file}:i",
    ]  # fmt: skip
