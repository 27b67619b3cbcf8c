"""The prediction topics, computed and encoded for a batch of samples (see the package doc).

Per sample, in this order, all at the sample's log time:

    /prediction/state           armctl.ArmState         source "commanded", then "measured"
    /prediction/commanded/tip   foxglove.PoseInFrame    when the commanded prediction exists
    /prediction/tip             foxglove.PoseInFrame    when the measured prediction exists
    /tf                         foxglove.FrameTransforms  visual samples, measured, with backbone
    /prediction/backbone        foxglove.SceneUpdate      the same samples

Rules (the same for a run and for ``replay --predict-only``):

* pressures outside the arm's calibrated range are clipped to it; a chamber clipped by more
  than :data:`CLIP_NOTE_KPA` (sensor noise around 0 kPa is not) is named in
  ``ArmState.error`` and the row counts in :attr:`Predictor.clipped` (measured rows);
* a row with an unknown (NaN) pressure, or whose kinematics fail, has no prediction: its state
  says why (``tip_mm`` nulls, no segments) and no pose is written;
* backbone points are in metres (Foxglove), rounded to 1 um; positions in metres, everything
  else in mm and rad. Encoding: :func:`armctl.log.writer.encode_message` (orjson).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
import orjson

from armctl.geometry import quaternions, relative
from armctl.log import foxglove as fx
from armctl.log.writer import encode_message

VISUAL_RATE_HZ = 50.0  # cap on the 3D topics (backbone, /tf)
CLIP_NOTE_KPA = 0.5  # clipping by less than this (sensor noise around 0 kPa) is not noted

PREDICTION_TOPICS: dict[str, str] = {
    "/prediction/state": "armctl.ArmState",
    "/prediction/tip": "foxglove.PoseInFrame",
    "/prediction/commanded/tip": "foxglove.PoseInFrame",
    "/prediction/backbone": "foxglove.SceneUpdate",
    "/tf": "foxglove.FrameTransforms",
}
WHY_COMMANDED = "prediction failed"
WHY_MEASURED = "measured pressures unknown or prediction failed"
_BILLION = 1_000_000_000

Item = tuple[str, bytes, int, None]


def channel_names(n_channels: int) -> list[str]:
    """Segment-major chamber names: s1c1, s1c2, s1c3, s2c1, ..."""
    return [f"s{i // 3 + 1}c{i % 3 + 1}" for i in range(n_channels)]


class Kinematics(NamedTuple):
    """One batch of predictions (n rows); rows with ``ok`` False have no prediction."""

    ok: np.ndarray  # (n,) bool
    notes: list[str | None]  # clip note per row (None: nothing worth noting)
    lengths: np.ndarray  # (n, n_ch) chamber lengths (mm) of the clipped pressures
    tip: np.ndarray  # (n, 3) mm
    frames: np.ndarray  # (n, n_seg, 4, 4) segment end frames in the base frame (mm)
    kappa: np.ndarray  # (n, n_seg)
    phi: np.ndarray
    theta: np.ndarray
    length: np.ndarray
    chamber_lengths: np.ndarray  # (n, n_ch)


class Predictor:
    """Predictions of an arm and their encoded messages, for batches of samples."""

    def __init__(self, arm: Any) -> None:
        self.arm = arm
        lo, hi = arm.pressure_range_kpa()
        self.lo = np.asarray(lo, dtype=float)
        self.hi = np.asarray(hi, dtype=float)
        self.n_seg = int(arm.n_segments)
        self.names = channel_names(int(arm.n_chambers))
        self.frame_names = fx.segment_frame_names(self.n_seg)
        self.clipped = 0  # measured rows whose clip was noted
        self.unknown = 0  # measured rows without a prediction (NaN pressure)
        self.errors = 0  # predictions that could not be computed (kinematics, backbone)
        # message skeletons, filled per row (orjson reads them at dumps time)
        self._scene = fx.scene_update_line_strip(0, [], metadata={"source": "measured"})
        self._scene["entities"][0]["metadata"].append({"key": "sample", "value": ""})

    # ------------------------------------------------------------------ numbers
    def _notes(self, p: np.ndarray, q: np.ndarray, finite: np.ndarray) -> list[str | None]:
        over = (np.abs(q - p) > CLIP_NOTE_KPA) & finite[:, None]
        notes: list[str | None] = [None] * len(p)
        names = self.names
        for i in np.flatnonzero(over.any(axis=1)).tolist():
            notes[i] = "clipped to the calibrated range: " + ", ".join(
                f"{names[c]} {p[i, c]:.2f} kPa" for c in np.flatnonzero(over[i]).tolist()
            )
        return notes

    def _forward(self, q: np.ndarray) -> tuple[np.ndarray, Any, np.ndarray]:
        """(lengths, Forward, ok) for clipped pressures; rows that fail get NaN, ok False."""
        arm = self.arm
        try:
            lengths = arm.lengths_from_pressures(q)
            return lengths, arm.forward_lengths(lengths), np.ones(len(q), dtype=bool)
        except Exception:  # noqa: BLE001 - a prediction never raises: find the bad rows
            pass
        ok = np.ones(len(q), dtype=bool)
        good = q.copy()
        for i in range(len(q)):
            try:
                arm.forward_lengths(arm.lengths_from_pressures(q[i : i + 1]))
            except Exception:  # noqa: BLE001
                ok[i] = False
                good[i] = self.lo
        lengths = arm.lengths_from_pressures(good)
        return lengths, arm.forward_lengths(lengths), ok

    def kinematics(self, p_kpa: np.ndarray) -> Kinematics:
        """Predictions for pressures (n, n_ch): clipped, noted, forward kinematics."""
        p = np.asarray(p_kpa, dtype=float).reshape(-1, len(self.lo))
        n = len(p)
        finite = np.isfinite(p).all(axis=1)
        q = np.clip(np.where(finite[:, None], p, self.lo), self.lo, self.hi)
        lengths, fw, ok = self._forward(q)
        ns = self.n_seg
        return Kinematics(
            ok=finite & ok,
            notes=self._notes(p, q, finite),
            lengths=lengths,
            tip=np.asarray(fw.tip_mm, dtype=float).reshape(n, 3),
            frames=np.asarray(fw.frames, dtype=float).reshape(n, ns, 4, 4),
            kappa=np.asarray(fw.kappa_per_mm, dtype=float).reshape(n, ns),
            phi=np.asarray(fw.phi_rad, dtype=float).reshape(n, ns),
            theta=np.asarray(fw.theta_rad, dtype=float).reshape(n, ns),
            length=np.asarray(fw.length_mm, dtype=float).reshape(n, ns),
            chamber_lengths=np.asarray(fw.chamber_lengths_mm, dtype=float).reshape(n, 3 * ns),
        )

    def _backbone(self, lengths: np.ndarray) -> tuple[np.ndarray | None, np.ndarray]:
        """Backbone points in metres rounded to 1 um (m, k, 3) and which rows succeeded."""
        if not len(lengths):
            return None, np.zeros(0, dtype=bool)
        try:
            pts = np.asarray(self.arm.backbone_mm(lengths), dtype=float)
            ok = np.ones(len(lengths), dtype=bool)
        except Exception:  # noqa: BLE001
            rows, ok = [], np.ones(len(lengths), dtype=bool)
            for i in range(len(lengths)):
                try:
                    rows.append(np.asarray(self.arm.backbone_mm(lengths[i : i + 1]))[0])
                except Exception:  # noqa: BLE001
                    ok[i] = False
            if not rows:
                return None, ok
            pts = np.zeros((len(lengths), *rows[0].shape))
            pts[ok] = np.stack(rows)
        return np.round(pts * fx.MM_TO_M, 6), ok

    # ------------------------------------------------------------------ messages
    def _states(self, k: Kinematics) -> list[Any]:
        """Per row (tip_mm, segments, error) of its ArmState, or None: no prediction."""
        ns = self.n_seg
        tips = k.tip.tolist()
        kap, phi, th, ln = k.kappa.tolist(), k.phi.tolist(), k.theta.tolist(), k.length.tolist()
        cl = k.chamber_lengths.tolist()
        ends = k.frames[:, :, :3, 3].tolist()
        ok = k.ok.tolist()
        out: list[Any] = []
        for i in range(len(ok)):
            if not ok[i]:
                out.append(None)
                continue
            c, e = cl[i], ends[i]
            segs = [
                {
                    "kappa_per_mm": kap[i][s],
                    "phi_rad": phi[i][s],
                    "theta_rad": th[i][s],
                    "length_mm": ln[i][s],
                    "chamber_lengths_mm": c[3 * s : 3 * s + 3],
                    "end_mm": e[s],
                }
                for s in range(ns)
            ]
            out.append((tips[i], segs, k.notes[i]))
        return out

    def encode(
        self,
        samples: np.ndarray,
        t_mono_ns: np.ndarray,
        wall_ns: np.ndarray,
        cmd_kpa: np.ndarray,
        measured_kpa: np.ndarray,
        visual: np.ndarray,
    ) -> tuple[list[Item], list[int]]:
        """Every prediction message of n samples: ``(items, offsets)``, row i's messages are
        ``items[offsets[i]:offsets[i + 1]]`` (topic, JSON bytes, log time, None)."""
        samples_l = np.asarray(samples, dtype=np.int64).tolist()
        t_l = np.asarray(t_mono_ns, dtype=np.int64).tolist()
        wall_l = np.asarray(wall_ns, dtype=np.int64).tolist()
        n = len(samples_l)
        kc = self.kinematics(cmd_kpa)
        km = self.kinematics(measured_kpa)
        vis = np.asarray(visual, dtype=bool).reshape(n) & km.ok
        vrows = np.flatnonzero(vis)
        pts, bb_ok = self._backbone(km.lengths[vrows])
        self.errors += int(np.count_nonzero(~bb_ok))
        vrows = vrows[bb_ok]
        if pts is not None:
            pts = pts[bb_ok]
        bb_text = self._points_text(pts) if pts is not None and len(vrows) else []
        vis_at = dict(zip(vrows.tolist(), range(len(vrows)), strict=True))
        tf_rows = self._tf_rows(km.frames[vrows]) if len(vrows) else []

        st_c = self._states(kc)
        st_m = self._states(km)
        pose_c = self._poses(kc)
        pose_m = self._poses(km)
        okm = km.ok.tolist()
        self.unknown += int(np.count_nonzero(~km.ok))
        self.errors += int(np.count_nonzero(~kc.ok)) + int(np.count_nonzero(~km.ok))
        self.clipped += sum(1 for i in range(n) if okm[i] and km.notes[i] is not None)

        enc = encode_message
        scene = self._scene
        entity = scene["entities"][0]
        smeta = entity["metadata"][1]
        line = entity["lines"][0]
        parents = ["base", *self.frame_names[:-1]]
        items: list[Item] = []
        push = items.append
        offsets = [0]
        for i in range(n):
            s, t, wall = samples_l[i], t_l[i], wall_l[i]
            for src, st, why in (
                ("commanded", st_c[i], WHY_COMMANDED),
                ("measured", st_m[i], WHY_MEASURED),
            ):
                if st is None:
                    msg = {
                        "sample": s,
                        "t_mono_ns": t,
                        "source": src,
                        "tip_mm": [None, None, None],
                        "segments": [],
                        "error": why,
                    }
                else:
                    msg = {
                        "sample": s,
                        "t_mono_ns": t,
                        "source": src,
                        "tip_mm": st[0],
                        "segments": st[1],
                        "error": st[2],
                    }
                push(("/prediction/state", enc(msg), wall, None))
            sec, nsec = divmod(wall, _BILLION)
            ts = {"sec": sec, "nsec": nsec}
            for topic, pose in (
                ("/prediction/commanded/tip", pose_c[i]),
                ("/prediction/tip", pose_m[i]),
            ):
                if pose is not None:
                    push(
                        (
                            topic,
                            enc({"timestamp": ts, "frame_id": "base", "pose": pose}),
                            wall,
                            None,
                        )
                    )
            r = vis_at.get(i)
            if r is not None:
                tfs = [
                    {
                        "timestamp": ts,
                        "parent_frame_id": par,
                        "child_frame_id": child,
                        "translation": tr,
                        "rotation": rot,
                    }
                    for par, child, (tr, rot) in zip(
                        parents, self.frame_names, tf_rows[r], strict=True
                    )
                ]
                push(("/tf", enc({"transforms": tfs}), wall, None))
                entity["timestamp"] = ts
                smeta["value"] = str(s)
                line["points"] = bb_text[r]
                push(("/prediction/backbone", enc(scene), wall, None))
            offsets.append(len(items))
        return items, offsets

    def _poses(self, k: Kinematics) -> list[Any]:
        """Per row the ``pose`` of a PoseInFrame (tip in metres, end orientation), or None."""
        pos = (k.tip * fx.MM_TO_M).tolist()
        quat = quaternions(k.frames[:, -1]).tolist()
        ok = k.ok.tolist()
        return [
            {
                "position": {"x": p[0], "y": p[1], "z": p[2]},
                "orientation": {"x": q[0], "y": q[1], "z": q[2], "w": q[3]},
            }
            if ok[i]
            else None
            for i, (p, q) in enumerate(zip(pos, quat, strict=True))
        ]

    def _tf_rows(self, frames: np.ndarray) -> list[list[tuple[dict, dict]]]:
        """Per row, per segment (translation, rotation) of base -> s1_end -> s2_end ..."""
        rel = [frames[:, 0]] + [
            relative(frames[:, j - 1], frames[:, j]) for j in range(1, self.n_seg)
        ]
        per_seg = []
        for m in rel:
            tr = (m[:, :3, 3] * fx.MM_TO_M).tolist()
            q = quaternions(m).tolist()
            per_seg.append(
                [
                    (
                        {"x": a[0], "y": a[1], "z": a[2]},
                        {"x": b[0], "y": b[1], "z": b[2], "w": b[3]},
                    )
                    for a, b in zip(tr, q, strict=True)
                ]
            )
        return [list(row) for row in zip(*per_seg, strict=True)]

    @staticmethod
    def _points_text(pts: np.ndarray) -> list[orjson.Fragment]:
        """The ``points`` array of each backbone, encoded in bulk: one orjson call for the
        whole batch with sentinel numbers where the keys go, turned into the keys by
        ``bytes.replace`` (numbers never contain them), split per row."""
        m, k, _ = pts.shape
        arr = np.empty((m, k, 5))
        arr[:, :, 0] = pts[:, :, 0]
        arr[:, :, 1] = _SENT_Y
        arr[:, :, 2] = pts[:, :, 1]
        arr[:, :, 3] = _SENT_Z
        arr[:, :, 4] = pts[:, :, 2]
        text = orjson.dumps(arr, option=orjson.OPT_SERIALIZE_NUMPY)
        text = (
            text[3:-3]
            .replace(b"]],[[", b"\n")
            .replace(b"],[", b'},{"x":')
            .replace(_SENT_Y_TEXT, b',"y":')
            .replace(_SENT_Z_TEXT, b',"z":')
        )
        return [orjson.Fragment(b'[{"x":' + row + b"}]") for row in text.split(b"\n")]


_SENT_Y = 7.25e300  # never a backbone coordinate in metres
_SENT_Z = 9.75e300
_SENT_Y_TEXT = b"," + orjson.dumps(_SENT_Y) + b","
_SENT_Z_TEXT = b"," + orjson.dumps(_SENT_Z) + b","
