"""Every topic a run writes, and how each message is built (called from the log thread).

    /pressure/command           armctl.PressureCommand   every sample (and the final zeros)
    /pressure/measured          armctl.PressureMeasured  every sample
    /protocol/step              armctl.ProtocolStep      when a schedule segment starts
    /protocol/capture           armctl.Capture           at each capture mark
    /prediction/state           armctl.ArmState          every sample, source commanded + measured
    /prediction/tip             foxglove.PoseInFrame     tip from MEASURED pressures
    /prediction/commanded/tip   foxglove.PoseInFrame     tip from commanded pressures
    /prediction/backbone        foxglove.SceneUpdate     backbone line strip (measured)
    /tf                         foxglove.FrameTransforms base -> s1_end -> s2_end ... (measured)
    /log                        foxglove.Log             human-readable run events
    /run/event                  armctl.RunEvent          the same events, machine-readable

Predictions (state, tips) are written every sample up to ``prediction_rate_hz`` (default
``PREDICTION_RATE_HZ``; every n-th sample above it, n = ceil(rate / cap)), the 3D topics
(backbone, /tf) at most at ``VISUAL_RATE_HZ``. Pressure topics are written every sample.
Measured pressures outside the arm's calibrated range are clipped to it for the prediction
and, when off by more than ``CLIP_NOTE_KPA`` (noise around 0 kPa is not), flagged (``error``
in ArmState, counted in ``predictions_clipped``);
unknown (NaN) measured pressures give no measured prediction. Predictions never raise.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from armctl.log import foxglove as fx

PREDICTION_RATE_HZ = 100.0  # default cap on prediction messages (every sample up to it)
VISUAL_RATE_HZ = 50.0  # cap on the 3D topics (backbone, /tf)
CLIP_NOTE_KPA = 0.5  # clipping by less than this (sensor noise around 0 kPa) is not flagged

TOPICS: dict[str, str] = {
    "/pressure/command": "armctl.PressureCommand",
    "/pressure/measured": "armctl.PressureMeasured",
    "/protocol/step": "armctl.ProtocolStep",
    "/protocol/capture": "armctl.Capture",
    "/log": "foxglove.Log",
    "/run/event": "armctl.RunEvent",
}
PREDICTION_TOPICS: dict[str, str] = {
    "/prediction/state": "armctl.ArmState",
    "/prediction/tip": "foxglove.PoseInFrame",
    "/prediction/commanded/tip": "foxglove.PoseInFrame",
    "/prediction/backbone": "foxglove.SceneUpdate",
    "/tf": "foxglove.FrameTransforms",
}
_FX_LEVEL = {"debug": "DEBUG", "info": "INFO", "warning": "WARNING", "error": "ERROR"}


def _no_yield() -> None:
    return None


def channel_names(n_channels: int) -> list[str]:
    """Segment-major chamber names: s1c1, s1c2, s1c3, s2c1, ..."""
    return [f"s{i // 3 + 1}c{i % 3 + 1}" for i in range(n_channels)]


def _nullable(values: np.ndarray) -> list[float | None]:
    return [float(v) if math.isfinite(v) else None for v in values.tolist()]


def segment_entries(
    kappa: list[float],
    phi: list[float],
    theta: list[float],
    length: list[float],
    chamber_lengths: list[float],
    ends: list[list[float]],
    n_segments: int,
) -> list[dict[str, Any]]:
    """``ArmState.segments`` from per-segment lists (chamber lengths: 3 per segment)."""
    return [
        {
            "kappa_per_mm": kappa[i],
            "phi_rad": phi[i],
            "theta_rad": theta[i],
            "length_mm": length[i],
            "chamber_lengths_mm": chamber_lengths[3 * i : 3 * i + 3],
            "end_mm": ends[i],
        }
        for i in range(n_segments)
    ]


def arm_state(
    sample: int,
    t_mono: int,
    source: str,
    tip_mm: list[float] | None,
    segments: list[dict[str, Any]],
    error: str | None,
) -> dict[str, Any]:
    """An ``armctl.ArmState`` message; ``tip_mm`` None: no prediction (``error`` says why)."""
    return {
        "sample": sample,
        "t_mono_ns": t_mono,
        "source": source,
        "tip_mm": [None, None, None] if tip_mm is None else tip_mm,
        "segments": segments,
        "error": error,
    }


class Prediction:
    """One configuration's kinematics (row ``b`` of a batched Forward), as the topics need it."""

    __slots__ = ("tip_mm", "frames", "segments", "backbone_mm", "error")

    def __init__(
        self, fwd: Any, b: int, backbone_mm: Any, n_segments: int, error: str | None
    ) -> None:
        frames = np.asarray(fwd.frames, dtype=float)[b]
        self.frames = frames
        self.tip_mm = np.asarray(fwd.tip_mm, dtype=float)[b].tolist()
        cl = np.asarray(fwd.chamber_lengths_mm, dtype=float)[b].tolist()
        kap = np.asarray(fwd.kappa_per_mm, dtype=float)[b].tolist()
        phi = np.asarray(fwd.phi_rad, dtype=float)[b].tolist()
        th = np.asarray(fwd.theta_rad, dtype=float)[b].tolist()
        ln = np.asarray(fwd.length_mm, dtype=float)[b].tolist()
        ends = frames[:, :3, 3].tolist()
        self.segments = segment_entries(kap, phi, th, ln, cl, ends, n_segments)
        self.backbone_mm = backbone_mm
        self.error = error


class Publisher:
    """Registers the run's topics on a LogWriter and writes their messages."""

    def __init__(
        self,
        log: Any,
        arm: Any,
        schedule: Any,
        *,
        predict: bool = True,
        prediction_rate_hz: float | None = PREDICTION_RATE_HZ,
    ) -> None:
        self.log = log
        self.arm = arm
        self.schedule = schedule
        self.predict = bool(predict and arm is not None)
        self.names = channel_names(schedule.n_channels)
        rate = float(schedule.rate_hz)
        cap = rate if not prediction_rate_hz else min(rate, float(prediction_rate_hz))
        self.predict_every = max(1, math.ceil(rate / cap - 1e-9))
        pred_rate = rate / self.predict_every
        self.visual_ratio = max(1, math.ceil(pred_rate / VISUAL_RATE_HZ - 1e-9))
        self.clipped = 0
        self.prediction_errors = 0
        self.yield_point: Any = _no_yield  # the log thread's cooperative pause
        self._lo = self._hi = None
        self.n_segments = 0
        self.frame_names: list[str] = []
        if self.predict:
            lo, hi = arm.pressure_range_kpa()
            self._lo = np.asarray(lo, dtype=float)
            self._hi = np.asarray(hi, dtype=float)
            self.n_segments = int(arm.n_segments)
            self.frame_names = fx.segment_frame_names(self.n_segments)

    def register(self) -> None:
        topics = dict(TOPICS)
        if self.predict:
            topics.update(PREDICTION_TOPICS)
        for topic, schema in topics.items():
            meta = {"channels": ",".join(self.names)} if topic.startswith("/pressure") else None
            if topic in ("/prediction/tip", "/prediction/backbone", "/tf"):
                meta = {"source": "measured", "units": "m (Foxglove)"}
            elif topic == "/prediction/commanded/tip":
                meta = {"source": "commanded", "units": "m (Foxglove)"}
            self.log.register(topic, schema, metadata=meta)

    # ------------------------------------------------------------------ predictions
    def _clip(self, p: np.ndarray) -> tuple[np.ndarray | None, str | None]:
        """(pressures clipped to the calibrated range, note) or (None, why) if unknown."""
        if not np.all(np.isfinite(p)):
            return None, "pressure unknown (NaN)"
        q = np.minimum(np.maximum(p, self._lo), self._hi)
        if not np.array_equal(q, p):
            over = np.flatnonzero(np.abs(q - p) > CLIP_NOTE_KPA)
            if not len(over):
                return q, None
            return q, "clipped to the calibrated range: " + ", ".join(
                f"{self.names[i]} {p[i]:.2f} kPa" for i in over
            )
        return q, None

    def predict_pair(
        self, cmd: np.ndarray, measured: np.ndarray, *, backbone: bool
    ) -> tuple[Prediction | None, Prediction | None]:
        """Predictions from the commanded and the measured pressures, in one batched model
        call; never raises (a failure gives None and is counted)."""
        qc, note_c = self._clip(cmd)
        qm, note_m = self._clip(measured)
        if qm is not None and note_m is not None:
            self.clipped += 1
        rows = [q for q in (qc, qm) if q is not None]
        if not rows:
            self.prediction_errors += 1
            return None, None
        arm = self.arm
        try:
            lengths = arm.lengths_from_pressures(np.stack(rows))
            fwd = arm.forward_lengths(lengths)
        except Exception:  # noqa: BLE001 - a prediction must never stop the run
            self.prediction_errors += 1
            return None, None
        pc = pm = None
        b = 0
        if qc is not None:
            pc = Prediction(fwd, 0, None, self.n_segments, note_c)
            b = 1
        if qm is not None:
            bb = None
            if backbone:
                try:
                    bb = arm.backbone_mm(lengths[b])
                except Exception:  # noqa: BLE001
                    self.prediction_errors += 1
            pm = Prediction(fwd, b, bb, self.n_segments, note_m)
        else:
            self.prediction_errors += 1
        return pc, pm

    def _state(
        self, sample: int, t_mono: int, source: str, pr: Prediction | None, why: str
    ) -> dict[str, Any]:
        if pr is None:
            return arm_state(sample, t_mono, source, None, [], why)
        return arm_state(sample, t_mono, source, pr.tip_mm, pr.segments, pr.error)

    # ------------------------------------------------------------------ per sample
    def write_sample(
        self,
        sample: int,
        t_mono: int,
        wall: int,
        lateness_ns: int,
        step_index: int,
        cmd: np.ndarray,
        reading: Any,
        predict: bool,
    ) -> None:
        w = self.log.write
        measured = np.asarray(reading.measured_kpa, dtype=float)
        w(
            "/pressure/command",
            {
                "sample": sample,
                "t_mono_ns": t_mono,
                "step_index": int(step_index),
                "kpa": cmd.tolist(),
            },
            wall,
        )
        w(
            "/pressure/measured",
            {
                "sample": sample,
                "t_mono_ns": int(getattr(reading, "t_ns", t_mono)),
                "kpa": _nullable(measured),
                "lateness_ns": int(lateness_ns),
                "faults": [str(f) for f in reading.faults],
                "retries": int(reading.retries),
                "confirmed": bool(getattr(reading, "confirmed", True)),
            },
            wall,
        )
        if not (predict and self.predict) or sample % self.predict_every:
            return
        visual = (sample // self.predict_every) % self.visual_ratio == 0
        yp = self.yield_point
        yp()
        pc, pm = self.predict_pair(cmd, measured, backbone=visual)
        yp()
        w(
            "/prediction/state",
            self._state(sample, t_mono, "commanded", pc, "prediction failed"),
            wall,
        )
        w(
            "/prediction/state",
            self._state(
                sample, t_mono, "measured", pm, "measured pressures unknown or prediction failed"
            ),
            wall,
        )
        yp()
        if pc is not None:
            w(
                "/prediction/commanded/tip",
                fx.pose_in_frame(wall, "base", pc.tip_mm, fx.quaternion_from_matrix(pc.frames[-1])),
                wall,
            )
        if pm is not None:
            w(
                "/prediction/tip",
                fx.pose_in_frame(wall, "base", pm.tip_mm, fx.quaternion_from_matrix(pm.frames[-1])),
                wall,
            )
            if visual and pm.backbone_mm is not None:
                yp()
                w(
                    "/tf",
                    fx.frame_transforms(
                        wall, fx.chain_transforms(pm.frames.tolist(), names=self.frame_names)
                    ),
                    wall,
                )
                yp()
                w(
                    "/prediction/backbone",
                    fx.scene_update_line_strip(
                        wall,
                        np.asarray(pm.backbone_mm).reshape(-1, 3).tolist(),
                        metadata={"source": "measured", "sample": str(sample)},
                    ),
                    wall,
                )

    def write_final(self, sample: int, t_mono: int, wall: int, zeros: np.ndarray) -> None:
        """The safe-state command (every chamber 0 kPa), step_index -1."""
        self.log.write(
            "/pressure/command",
            {"sample": sample, "t_mono_ns": t_mono, "step_index": -1, "kpa": zeros.tolist()},
            wall,
        )

    def write_step(self, sample: int, wall: int, seg_index: int) -> None:
        seg = self.schedule.segments[seg_index]
        self.log.write(
            "/protocol/step",
            {
                "step_index": int(seg.step_index),
                "kind": seg.kind,
                "label": seg.label,
                "sample": sample,
                "n_samples": int(seg.n_samples),
                "tags": {**seg.tags, "segment_index": seg_index},
            },
            wall,
        )

    def write_capture(self, sample: int, t_mono: int, wall: int, seg: Any) -> None:
        self.log.write(
            "/protocol/capture",
            {
                "sample": sample,
                "t_mono_ns": t_mono,
                "step_index": int(seg.step_index),
                "label": seg.label,
                "tags": dict(seg.tags),
            },
            wall,
        )

    def event(
        self,
        t_mono: int,
        run_clock: Any,
        sample: int | None,
        name: str,
        level: str,
        message: str,
        details: dict[str, Any] | None = None,
    ) -> None:
        wall = run_clock.wall_ns(t_mono)
        self.log.write(
            "/log",
            fx.log_message(wall, _FX_LEVEL.get(level, "INFO"), message, name="armctl.runner"),
            wall,
        )
        self.log.write(
            "/run/event",
            {
                "t_mono_ns": t_mono,
                "sample": sample,
                "event": name,
                "level": level,
                "message": message,
                "details": details or {},
            },
            wall,
        )

    # ------------------------------------------------------------------ without the thread
    def handle_direct(self, item: tuple, run_clock: Any) -> None:
        """Write one log-thread item from the calling thread (when the thread is gone)."""
        from armctl.runner.logthread import LogThread

        kind = item[0]
        if kind == LogThread.EVENT:
            _, sample, t, name, level, msg = item
            self.event(t, run_clock, sample, name, level, msg)
        elif kind == LogThread.FINAL:
            _, sample, t, zeros = item
            self.write_final(sample, t, run_clock.wall_ns(t), zeros)
