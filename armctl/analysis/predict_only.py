"""``armctl replay LOG --predict-only --arm FILE``: recompute every prediction, no hardware.

Copies every record of the source log except the prediction topics (``/prediction/*``,
``/tf``) into a new log, and writes new predictions from the RECORDED pressures with another
arm: the same topics and message shapes as a run (:mod:`armctl.runner.publish`), computed in
vectorized batches (calibration, forward kinematics and backbone for a whole batch at once).
Backbone (``/prediction/backbone``) and ``/tf`` are written at most at ``visual_rate_hz``
(default the runner's rate, :data:`armctl.runner.publish.VISUAL_RATE_HZ`); backbone points are
rounded to 1 um. As in a run, pressures outside the arm's calibrated range are clipped to it
and flagged in ``ArmState.error``; unknown (NaN) measured pressures give no measured
prediction.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from armctl.runner.publish import arm_state, segment_entries

PREDICTION_PREFIXES = ("/prediction/", "/tf")
BATCH = 8192


def arm_from_text(text: str, name: str) -> Any:
    """An Arm from YAML text (e.g. a log attachment). InputError names ``name``."""
    from armctl.model import arm_from_text as _from_text

    return _from_text(text, name)


class BatchPredictor:
    """Predictions of many configurations at once, shaped like the runner's messages."""

    def __init__(self, arm: Any, visual_every: int) -> None:
        from armctl.log import foxglove as fx

        self.arm = arm
        self.fx = fx
        lo, hi = arm.pressure_range_kpa()
        self.lo = np.asarray(lo, dtype=float)
        self.hi = np.asarray(hi, dtype=float)
        self.n_seg = int(arm.n_segments)
        self.visual_every = visual_every
        self.frame_names = fx.segment_frame_names(self.n_seg)
        self.names = [f"s{i // 3 + 1}c{i % 3 + 1}" for i in range(int(arm.n_chambers))]
        self.clipped = 0
        self.unknown = 0

    def batch(self, p: np.ndarray, samples: np.ndarray, visual: bool) -> dict[str, Any]:
        """Arrays for a batch of pressures (n, n_ch): tips, frames, arcs, errors, backbone."""
        ok = np.isfinite(p).all(axis=1)
        q = np.clip(np.where(np.isfinite(p), p, 0.0), self.lo, self.hi)
        clipped = ok & (q != p).any(axis=1)
        lengths = self.arm.lengths_from_pressures(q)
        fw = self.arm.forward_lengths(lengths)
        out: dict[str, Any] = {
            "ok": ok,
            "clipped": clipped,
            "p": p,
            "tip": np.asarray(fw.tip_mm, dtype=float),
            "frames": np.asarray(fw.frames, dtype=float),
            "kappa": np.asarray(fw.kappa_per_mm, dtype=float).reshape(len(p), self.n_seg),
            "phi": np.asarray(fw.phi_rad, dtype=float).reshape(len(p), self.n_seg),
            "theta": np.asarray(fw.theta_rad, dtype=float).reshape(len(p), self.n_seg),
            "length": np.asarray(fw.length_mm, dtype=float).reshape(len(p), self.n_seg),
            "cl": np.asarray(fw.chamber_lengths_mm, dtype=float),
        }
        if visual:
            vis = (samples % self.visual_every == 0) & ok
            bb = np.full((len(p),), None, dtype=object)
            idx = np.flatnonzero(vis)
            if len(idx):
                # backbone points in metres (Foxglove), rounded to 1 um: same schema and
                # shape as a run's, a fraction of the JSON encoding cost
                pts = np.asarray(self.arm.backbone_mm(lengths[idx]), dtype=float)
                pts = np.round(pts.reshape(len(idx), -1, 3) * 1e-3, 6).tolist()
                for k, i in enumerate(idx):
                    bb[i] = [{"x": x, "y": y, "z": z} for x, y, z in pts[k]]
            out["backbone"] = bb
        return out

    def state(
        self, b: dict[str, Any], i: int, sample: int, t_mono: int, source: str
    ) -> dict[str, Any]:
        if not b["ok"][i]:
            self.unknown += 1
            return arm_state(
                sample, t_mono, source, None, [], "measured pressures unknown or prediction failed"
            )
        err = None
        if b["clipped"][i]:
            self.clipped += 1
            p = b["p"][i]
            q = np.clip(p, self.lo, self.hi)
            err = "clipped to the calibrated range: " + ", ".join(
                f"{self.names[c]} {p[c]:.2f} kPa" for c in np.flatnonzero(q != p)
            )
        segs = segment_entries(
            b["kappa"][i].tolist(),
            b["phi"][i].tolist(),
            b["theta"][i].tolist(),
            b["length"][i].tolist(),
            b["cl"][i].tolist(),
            b["frames"][i][:, :3, 3].tolist(),
            self.n_seg,
        )
        return arm_state(sample, t_mono, source, b["tip"][i].tolist(), segs, err)

    def pose(self, b: dict[str, Any], i: int, wall: int) -> dict[str, Any]:
        fx = self.fx
        return fx.pose_in_frame(
            wall, "base", b["tip"][i].tolist(), fx.quaternion_from_matrix(b["frames"][i, -1])
        )

    def tf(self, b: dict[str, Any], i: int, wall: int) -> dict[str, Any]:
        fx = self.fx
        return fx.frame_transforms(
            wall, fx.chain_transforms(b["frames"][i].tolist(), names=self.frame_names)
        )


def _sample_of(data: bytes) -> int:
    """The ``sample`` field of a JSON message (fast path for the writer's compact JSON)."""
    if data.startswith(b'{"sample":'):
        end = data.find(b",", 10)
        if end > 10:
            try:
                return int(data[10:end])
            except ValueError:
                pass
    return int(json.loads(data)["sample"])


def predict_only(
    src: str | Path,
    out: str | Path,
    arm: Any,
    *,
    source_sha256: str,
    batch: int = BATCH,
    visual_rate_hz: float | None = None,
) -> dict[str, Any]:
    """Write ``out``: the source log with every prediction recomputed by ``arm``."""
    from armctl.analysis.logdata import load_run, skipped_summary
    from armctl.errors import InputError
    from armctl.log.writer import LogWriter
    from armctl.runner.publish import PREDICTION_TOPICS, VISUAL_RATE_HZ

    t_start = time.perf_counter()
    data, log = load_run(src, want_state=False, want_markers=False)
    if data.n_channels != int(arm.n_chambers):
        raise InputError(
            f"the log drives {data.n_channels} chambers but the arm has {arm.n_chambers}",
            field="--arm",
        )
    vis_rate = VISUAL_RATE_HZ if visual_rate_hz is None else float(visual_rate_hz)
    if not (np.isfinite(vis_rate) and vis_rate > 0):
        raise InputError(f"must be > 0 Hz, got {visual_rate_hz!r}", field="--visual-rate")
    visual_every = max(1, int(np.ceil(data.rate_hz / vis_rate - 1e-9)))
    pred = BatchPredictor(arm, visual_every)
    topics = log.topics()
    schemas = log.schemas()
    w = LogWriter(out)
    try:
        for tp, info in topics.items():
            if tp.startswith(PREDICTION_PREFIXES):
                continue
            w.register(
                tp, info.schema_name, schema=schemas.get(info.schema_name), metadata=info.metadata
            )
        for tp, schema in PREDICTION_TOPICS.items():
            meta = {
                "source": "commanded" if "commanded" in tp else "measured",
                "units": "m (Foxglove)",
                "arm": str(arm.source),
            }
            w.register(tp, schema, metadata=meta)
        for a in log.attachments():
            if a.name.startswith("arm/"):
                continue
            w.attach(a.name, a.data or b"", a.media_type, a.log_time_ns)
        w.attach(
            f"arm/{Path(str(arm.source)).name}",
            (arm.source_text or "").encode(),
            "application/yaml",
        )
        for name, rec in data.metadata.items():
            if name in ("run_status",):
                continue
            if name == "run":
                rec = {**rec, "arm": str(arm.source), "predicted_by": "replay --predict-only"}
            w.metadata(name, rec)

        cmd_idx = {int(s): i for i, s in enumerate(data.command.sample)}
        meas_idx = {int(s): i for i, s in enumerate(data.measured.sample)}
        cache: dict[str, tuple[int, dict[str, Any]]] = {}

        def batch_for(kind: str, row: int) -> tuple[int, dict[str, Any]]:
            start, b = cache.get(kind, (-1, {}))
            if start < 0 or not (start <= row < start + len(b["ok"])):
                series = data.command if kind == "commanded" else data.measured
                start = (row // batch) * batch
                sl = slice(start, start + batch)
                b = pred.batch(series.values[sl], series.sample[sl], visual=kind == "measured")
                cache[kind] = (start, b)
            return start, b

        n_written = 0
        wr = w.write
        for m in log.iter_raw():
            if m.topic.startswith(PREDICTION_PREFIXES):
                continue
            w.write_encoded(m.topic, m.data, m.log_time_ns, m.publish_time_ns)
            if m.topic != "/pressure/measured":
                continue
            s = _sample_of(m.data)
            wall = m.log_time_ns
            ci, mi = cmd_idx.get(s), meas_idx.get(s)
            if ci is None or mi is None:
                continue
            t_mono = int(data.command.t_mono_ns[ci])
            cs, cb = batch_for("commanded", ci)
            ms, mb = batch_for("measured", mi)
            wr("/prediction/state", pred.state(cb, ci - cs, s, t_mono, "commanded"), wall)
            wr("/prediction/state", pred.state(mb, mi - ms, s, t_mono, "measured"), wall)
            wr("/prediction/commanded/tip", pred.pose(cb, ci - cs, wall), wall)
            if mb["ok"][mi - ms]:
                wr("/prediction/tip", pred.pose(mb, mi - ms, wall), wall)
                bb = mb["backbone"][mi - ms]
                if bb is not None:
                    wr("/tf", pred.tf(mb, mi - ms, wall), wall)
                    scene = pred.fx.scene_update_line_strip(
                        wall, [], metadata={"source": "measured", "sample": str(s)}
                    )
                    scene["entities"][0]["lines"][0]["points"] = bb
                    wr("/prediction/backbone", scene, wall)
            n_written += 1
        skipped = skipped_summary(data)
        w.metadata(
            "replay",
            {
                "mode": "predict-only",
                "source_path": str(Path(src).resolve()),
                "source_sha256": source_sha256,
                "arm": str(arm.source),
                "samples": n_written,
                "truncated_source": data.truncated,
            },
        )
        elapsed = time.perf_counter() - t_start
        status = {
            "exit_code": "0",
            "reason": "done",
            "mode": "predict-only",
            "samples": str(n_written),
        }
    except BaseException:
        w.close({"exit_code": "1", "reason": "predict-only failed"})
        raise
    w.close(status)
    return {
        "ok": True,
        "mode": "predict-only",
        "source": str(src),
        "source_sha256": source_sha256,
        "out": str(out),
        "arm": str(arm.source),
        "samples": n_written,
        "predictions_clipped": pred.clipped,
        "predictions_unknown": pred.unknown,
        "elapsed_s": round(elapsed, 3),
        "samples_per_s": round(n_written / elapsed, 1) if elapsed > 0 else None,
        "skipped": skipped,
    }
