"""Helpers for the replay/analysis tests (area G): real runs on the fake rig, synthetic logs."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
PROTOCOLS = ROOT / "protocols"


def run_protocol(
    protocol: str | Path,
    out: Path,
    *,
    time_scale: float = 0.02,
    tracker: str = "fake",
    true_arm: str | Path | None = None,
    arm: str | Path | None = None,
    seed: int = 0,
) -> Any:
    """Run a protocol on the fake rig through the runner (like ``armctl run --time-scale``)
    with the fake marker tracker."""
    from armctl.runner.execute import execute_protocol

    return execute_protocol(
        protocol,
        out=out,
        time_scale=time_scale,
        tracker=tracker,
        true_arm=true_arm,
        arm=arm,
        backend_opts={"seed": str(seed)},
        install_signals=False,
    )


def synthetic_log(
    path: Path,
    *,
    n_samples: int,
    rate_hz: float = 100.0,
    n_channels: int = 6,
    jitter_ns: int = 0,
    predictions: bool = False,
    seed: int = 0,
    max_pressure_kpa: float = 100.0,
    shape: str = "sine",
    measured: bool = True,
    chunk_size: int = 1024 * 1024,
) -> np.ndarray:
    """A run-shaped log written with the LogWriter: commands (a slow multi-channel sine faded in
    from 0 kPa over 2 s, or ramped blocks),
    measured = command + noise (``measured=False``: no measured topic), steps every 10 s.
    Returns the commands (n, n_ch)."""
    import json

    from armctl.log import cdr, topics
    from armctl.log.writer import LogWriter
    from armctl.runner.publish import Publisher

    rng = np.random.default_rng(seed)
    k = np.arange(n_samples)
    t = k / rate_hz
    phase = np.arange(n_channels) * 0.7
    if shape == "sine":
        # faded in over 2 s: a run starts vented and never jumps beyond its slew limit
        fade = np.clip(t / 2.0, 0.0, 1.0)[:, None]
        cmd = fade * (30.0 + 25.0 * np.sin(2 * np.pi * t[:, None] / 20.0 + phase))
    elif shape == "jump":  # vented, then channel 4 (s2c1) jumps to 40 kPa at 1 s
        cmd = np.zeros((n_samples, n_channels))
        cmd[t >= 1.0, 3] = 40.0
    else:  # 10 s blocks: 4 s ramp up, 3 s hold, 3 s ramp down (piecewise linear)
        u = (t % 10.0)[:, None]
        level = 20.0 + 10.0 * ((k // int(10 * rate_hz)) % 4)[:, None] + phase
        cmd = np.where(u < 4, level * u / 4, np.where(u < 7, level, level * (10 - u) / 3))
    cmd = np.round(cmd, 9)
    meas = cmd + rng.normal(0, 0.2, cmd.shape)
    t0 = 1_000_000_000_000
    period = 1e9 / rate_hz
    mono = (t0 + k * period + rng.integers(0, jitter_ns + 1, n_samples)).astype(np.int64)
    wall0 = 1_700_000_000_000_000_000
    w = LogWriter(path, chunk_size=chunk_size)
    # the pressure topics as a run writes them (log format 2: binary records)
    lay_cmd, lay_meas = topics.pressure_command(n_channels), topics.pressure_measured(n_channels)
    w.register_layout("/pressure/command", lay_cmd)
    w.register_layout("/pressure/measured", lay_meas)
    w.register("/protocol/step", "armctl.ProtocolStep")
    w.metadata(
        "run",
        {
            "rate_hz": rate_hz,
            "n_channels": n_channels,
            "protocol": "synthetic",
            "max_pressure_kpa": json.dumps([max_pressure_kpa] * n_channels),
            "max_samples": n_samples,
        },
    )
    pub = None
    if predictions:
        from types import SimpleNamespace

        from armctl.model import load_arm

        arm = load_arm(None)
        pub = Publisher(w, arm, SimpleNamespace(n_channels=n_channels, rate_hz=rate_hz))
        assert pub.binary["/pressure/measured"].msg_text == lay_meas.msg_text
        from armctl.predict import PREDICTION_TOPICS

        assert pub.predictor is not None
        binary = pub.predictor.layouts()  # the run's own: states and tips in CDR
        for tp, sc in PREDICTION_TOPICS.items():
            if tp in binary:
                w.register_layout(tp, binary[tp])
            else:
                w.register(tp, sc)
    step_every = int(10 * rate_hz)
    for i in range(n_samples):
        wall = wall0 + int(mono[i] - t0)
        if i % step_every == 0:
            w.write(
                "/protocol/step",
                {
                    "step_index": i // step_every,
                    "kind": "ramp",
                    "label": f"block {i // step_every}",
                    "sample": i,
                    "n_samples": step_every,
                    "tags": {},
                },
                wall,
            )
        if pub is not None:
            from armctl.hal.base import Reading

            pub.write_sample(
                i,
                int(mono[i]),
                wall,
                0,
                i // step_every,
                cmd[i],
                Reading(meas[i], int(mono[i])),
                True,
            )
        else:
            c = lay_cmd.packer.pack(cdr.HEADER, i, int(mono[i]), i // step_every, *cmd[i])
            w.write_encoded("/pressure/command", c, wall)
            if measured:
                zeros = [0] * n_channels
                m = lay_meas.packer.pack(cdr.HEADER, i, int(mono[i]), 0, *meas[i], *zeros, 0, 1)
                w.write_encoded("/pressure/measured", m, wall)
    w.close({"exit_code": "0", "reason": "done"})
    return cmd


LEVELS = [40.0, 60.0, 80.0]
INJECT = {40.0: 2.0, 60.0: 5.0, 80.0: 30.0}  # mm, along a per-trial random direction
REPS = 4


def injected_log(
    path: Path, seed: int = 0, chunk_size: int = 1024 * 1024
) -> dict[tuple[float, int], float]:
    """A run-shaped log: per (level, rep) a rise, a capture, a hold; predicted tips on
    /prediction/state and a tip marker offset by a known vector during the still window."""
    from armctl.log.writer import LogWriter

    rng = np.random.default_rng(seed)
    w = LogWriter(path, chunk_size=chunk_size)
    for tp, sc in (
        ("/pressure/command", "armctl.PressureCommand"),
        ("/protocol/step", "armctl.ProtocolStep"),
        ("/protocol/capture", "armctl.Capture"),
        ("/prediction/state", "armctl.ArmState"),
        ("/markers/measured", "armctl.Markers"),
    ):
        w.register(tp, sc)
    w.metadata("run", {"rate_hz": "100.0", "n_channels": "6"})
    truth: dict[tuple[float, int], float] = {}
    k = 0
    si = 0
    for lv in LEVELS:
        for rep in range(1, REPS + 1):
            tags = {"level_kpa": lv, "repetition": rep, "sweep": "s"}
            d = rng.normal(size=3)
            d /= np.linalg.norm(d)
            off = d * INJECT[lv]
            truth[(lv, rep)] = INJECT[lv]
            for kind, n, phase in (
                ("ramp", 10, "rise"),
                ("capture", 1, "capture"),
                ("hold", 30, "hold"),
                ("vent", 10, "vent"),
            ):
                w.write(
                    "/protocol/step",
                    {
                        "step_index": si,
                        "kind": kind,
                        "label": f"{lv} {rep}",
                        "sample": k,
                        "n_samples": n,
                        "tags": {**tags, "phase": phase},
                    },
                    k * 10**7,
                )
                if kind == "capture":
                    w.write(
                        "/protocol/capture",
                        {
                            "sample": k,
                            "t_mono_ns": k * 10**7,
                            "step_index": si,
                            "label": f"{lv} {rep}",
                            "tags": {**tags, "phase": phase},
                        },
                        k * 10**7,
                    )
                for _ in range(n):
                    tip = np.array([0.0, -lv / 2, 190.0 - lv / 10]) + rng.normal(0, 0.05, 3)
                    still = kind in ("capture", "hold")
                    w.write(
                        "/pressure/command",
                        {"sample": k, "t_mono_ns": k * 10**7, "step_index": si, "kpa": [lv] * 6},
                        k * 10**7,
                    )
                    w.write(
                        "/prediction/state",
                        {
                            "sample": k,
                            "t_mono_ns": k * 10**7,
                            "source": "measured",
                            "tip_mm": tip.tolist(),
                            "segments": [],
                        },
                        k * 10**7,
                    )
                    w.write(
                        "/prediction/state",
                        {
                            "sample": k,
                            "t_mono_ns": k * 10**7,
                            "source": "commanded",
                            "tip_mm": (tip + 100).tolist(),
                            "segments": [],
                        },
                        k * 10**7,
                    )
                    if k % 2 == 0:  # a 50 Hz tracker
                        m = tip + (off if still else 50.0)  # moving phases are far off
                        w.write(
                            "/markers/measured",
                            {
                                "sample": k,
                                "t_mono_ns": k * 10**7,
                                "source": "test",
                                "markers": [{"name": "tip", "position_mm": m.tolist()}],
                            },
                            k * 10**7,
                        )
                    k += 1
            si += 1
    w.close({"exit_code": "0", "reason": "done"})
    return truth


# the paper's II.C.1 identification design (the Fig. 5 tables are fitted from it; the shipped
# protocols/identification.yaml identifies the whole arm for `calibrate --method markers`)
PAPER_IDENTIFICATION = """\
name: identification
description: the paper's II.C.1 pressure-length identification (Fig. 5)
rate_hz: 100
limits: {max_pressure_kpa: 100, max_slew_kpa_s: 50}
steps:
  - kind: vent
    label: start vented
  - kind: hold
    label: rest before the sweep
    duration_s: 2.0
  - kind: sweep
    name: identification
    segments: [1, 2]
    segment_chambers: [1]
    levels_kpa: [40, 50, 60, 70, 80]
    repetitions: 5
    order: [group, level, repetition]
    rise_s: 2.0
    settle: {tol_kpa: 2.0, settle_s: 0.5, timeout_s: 5.0}
    hold_s: 1.0
    vent_s: 2.0
    rest_s: 2.0
"""
