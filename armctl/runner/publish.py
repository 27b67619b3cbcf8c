"""Every topic a run writes, and how each message is built (called from the log thread).

    /pressure/command           armctl/msg/PressureCommand   every sample (and the final zeros), CDR
    /pressure/measured          armctl/msg/PressureMeasured  every sample, CDR
    /protocol/step              armctl.ProtocolStep      when a schedule segment starts
    /protocol/capture           armctl.Capture           at each capture mark
    /prediction/state           armctl/msg/ArmState      measured every sample, commanded on the
                                                         visual samples, CDR
    /prediction/tip             foxglove_msgs/msg/PoseInFrame  tip from MEASURED pressures,
                                                         visual samples, CDR
    /prediction/commanded/tip   foxglove_msgs/msg/PoseInFrame  tip from commanded pressures, ditto
    /prediction/event           armctl.RunEvent          a prediction's clip note / why none
    /prediction/backbone        foxglove.SceneUpdate     backbone line strip (measured)
    /tf                         foxglove.FrameTransforms base -> s1_end -> s2_end ... (measured)
    /log                        foxglove.Log             human-readable run events
    /run/event                  armctl.RunEvent          the same events, machine-readable

Predictions (the measured state) are written every sample up to ``prediction_rate_hz``
(default ``PREDICTION_RATE_HZ``; every n-th sample above it, n = ceil(rate / cap)); the tips,
the commanded state and the 3D topics (backbone, /tf) on the visual samples, at most
``VISUAL_RATE_HZ`` (docs/log-format.md, "Size"). Pressure topics are written every sample.
The prediction messages (and their rules: clipping, notes, unknown pressures) come from
:class:`armctl.predict.Predictor`, one sample at a time: the same bytes ``replay
--predict-only`` writes for the whole log. Predictions never raise.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from armctl.log import foxglove as fx
from armctl.log import topics as lt
from armctl.log.cdr import HEADER
from armctl.predict import PREDICTION_TOPICS, VISUAL_RATE_HZ, Predictor, channel_names
from armctl.runner.messages import Kind

PREDICTION_RATE_HZ = 100.0  # default cap on prediction messages (every sample up to it)

TOPICS: dict[str, str] = {
    "/pressure/command": "armctl.PressureCommand",
    "/pressure/measured": "armctl.PressureMeasured",
    "/protocol/step": "armctl.ProtocolStep",
    "/protocol/capture": "armctl.Capture",
    "/log": "foxglove.Log",
    "/run/event": "armctl.RunEvent",
}
_FX_LEVEL = {"debug": "DEBUG", "info": "INFO", "warning": "WARNING", "error": "ERROR"}


def _no_yield() -> None:
    return None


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
        self.yield_point: Any = _no_yield  # the log thread's cooperative pause
        self.predictor = Predictor(arm) if self.predict else None
        n = int(schedule.n_channels)
        # the per-sample pressure topics: fixed-size CDR records (armctl.log.topics)
        self.binary = {
            "/pressure/command": lt.pressure_command(n),
            "/pressure/measured": lt.pressure_measured(n),
        }
        self._pack_command = self.binary["/pressure/command"].packer.pack
        self._pack_measured = self.binary["/pressure/measured"].packer.pack
        self._no_faults = [0] * n
        self._last_faults: tuple[Any, ...] = ()

    def register(self) -> None:
        topics = dict(TOPICS)
        binary = dict(self.binary)
        if self.predict:
            topics.update(PREDICTION_TOPICS)
            assert self.predictor is not None
            binary.update(self.predictor.layouts())
        for topic, schema in topics.items():
            meta = {"channels": ",".join(self.names)} if topic.startswith("/pressure") else None
            if topic in ("/prediction/tip", "/prediction/backbone", "/tf"):
                meta = {"source": "measured", "units": "m (Foxglove)"}
            elif topic == "/prediction/commanded/tip":
                meta = {"source": "commanded", "units": "m (Foxglove)"}
            if topic in binary:
                self.log.register_layout(topic, binary[topic], metadata=meta)
            else:
                self.log.register(topic, schema, metadata=meta)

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
        we = self.log.write_encoded
        measured = np.asarray(reading.measured_kpa, dtype=float)
        n = len(self.names)
        we(
            "/pressure/command",
            self._pack_command(HEADER, sample, t_mono, int(step_index), *cmd.tolist()),
            wall,
        )
        faults = lt.fault_masks(reading.faults, n) if reading.faults else self._no_faults
        we(
            "/pressure/measured",
            self._pack_measured(
                HEADER,
                sample,
                int(reading.t_ns),
                int(lateness_ns),
                *measured.tolist(),
                *faults,
                min(int(reading.retries), 0xFFFF),
                bool(reading.confirmed),
            ),
            wall,
        )
        if reading.faults and tuple(reading.faults) != self._last_faults:
            self._fault_text(sample, t_mono, wall, reading.faults)
        self._last_faults = tuple(reading.faults)
        if not (predict and self.predictor is not None) or sample % self.predict_every:
            return
        visual = (sample // self.predict_every) % self.visual_ratio == 0
        self.yield_point()
        assert self.predictor is not None
        items, _ = self.predictor.encode(
            np.array([sample]),
            np.array([t_mono]),
            np.array([wall]),
            np.asarray(cmd, dtype=float)[None],
            measured[None],
            np.array([visual]),
        )
        self.yield_point()
        we = self.log.write_encoded
        for topic, data, t, _ in items:
            we(topic, data, t)

    @property
    def clipped(self) -> int:
        return self.predictor.clipped if self.predictor is not None else 0

    @property
    def prediction_errors(self) -> int:
        return self.predictor.errors if self.predictor is not None else 0

    def write_final(self, sample: int, t_mono: int, wall: int, zeros: np.ndarray) -> None:
        """The safe-state command (every chamber 0 kPa), step_index -1."""
        data = self._pack_command(HEADER, sample, t_mono, -1, *zeros.tolist())
        self.log.write_encoded("/pressure/command", data, wall)

    def _fault_text(self, sample: int, t_mono: int, wall: int, faults: Any) -> None:
        """The fault names behind the measured topic's bit masks, when they change (text that
        varies goes to the event topic, docs/log-format.md)."""
        self.log.write(
            "/run/event",
            {
                "t_mono_ns": t_mono,
                "sample": sample,
                "event": "faults",
                "level": "warning",
                "message": ", ".join(str(f) for f in faults),
                "details": {"faults": [str(f) for f in faults]},
            },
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
        kind = item[0]
        if kind == Kind.EVENT:
            _, sample, t, name, level, msg = item
            self.event(t, run_clock, sample, name, level, msg)
        elif kind == Kind.FINAL:
            _, sample, t, zeros = item
            self.write_final(sample, t, run_clock.wall_ns(t), zeros)
