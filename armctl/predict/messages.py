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
from armctl.log.writer import encode_many, encode_message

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

Item = tuple[str, bytes, int, Any]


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


class _Encoded(NamedTuple):
    """One batch's encoded messages, per topic (tips: None where a row has none)."""

    wall: list[int]  # log time per row
    state_c: list[bytes]
    state_m: list[bytes]
    tip_c: list[bytes | None]
    tip_m: list[bytes | None]
    visual_rows: list[int]  # the rows with /tf and a backbone, ascending
    tf: list[bytes]
    scenes: list[bytes]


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
        per_seg = []
        for s in range(self.n_seg):
            per_seg.append(
                [
                    {
                        "kappa_per_mm": a,
                        "phi_rad": b,
                        "theta_rad": c,
                        "length_mm": d,
                        "chamber_lengths_mm": e,
                        "end_mm": f,
                    }
                    for a, b, c, d, e, f in zip(
                        k.kappa[:, s].tolist(),
                        k.phi[:, s].tolist(),
                        k.theta[:, s].tolist(),
                        k.length[:, s].tolist(),
                        k.chamber_lengths[:, 3 * s : 3 * s + 3].tolist(),
                        k.frames[:, s, :3, 3].tolist(),
                        strict=True,
                    )
                ]
            )
        segs = [list(row) for row in zip(*per_seg, strict=True)]
        return [
            (tip, sg, note) if ok else None
            for tip, sg, note, ok in zip(k.tip.tolist(), segs, k.notes, k.ok.tolist(), strict=True)
        ]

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
        e = self._encoded(samples, t_mono_ns, wall_ns, cmd_kpa, measured_kpa, visual)
        vis_at = dict(zip(e.visual_rows, range(len(e.visual_rows)), strict=True))
        items: list[Item] = []
        push = items.append
        offsets = [0]
        for i, wall in enumerate(e.wall):
            push(("/prediction/state", e.state_c[i], wall, None))
            push(("/prediction/state", e.state_m[i], wall, None))
            tip_c, tip_m = e.tip_c[i], e.tip_m[i]
            if tip_c is not None:
                push(("/prediction/commanded/tip", tip_c, wall, None))
            if tip_m is not None:
                push(("/prediction/tip", tip_m, wall, None))
            v = vis_at.get(i)
            if v is not None:
                push(("/tf", e.tf[v], wall, None))
                push(("/prediction/backbone", e.scenes[v], wall, None))
            offsets.append(len(items))
        return items, offsets

    def encode_topics(self, *batch: np.ndarray) -> dict[str, tuple[np.ndarray, list[bytes]]]:
        """The messages of :meth:`encode` (same arguments) by topic: ``topic -> (row of each
        message, JSON bytes)``, rows ascending (bulk writers: ``replay --predict-only``)."""
        e = self._encoded(*batch)
        n = len(e.wall)
        state = [b""] * (2 * n)
        state[0::2] = e.state_c
        state[1::2] = e.state_m
        tc = [i for i, m in enumerate(e.tip_c) if m is not None]
        tm = [i for i, m in enumerate(e.tip_m) if m is not None]
        tip_c = [m for m in e.tip_c if m is not None]
        tip_m = [m for m in e.tip_m if m is not None]
        vis = np.asarray(e.visual_rows, dtype=np.int64)
        return {
            "/prediction/state": (np.repeat(np.arange(n), 2), state),
            "/prediction/commanded/tip": (np.asarray(tc, np.int64), tip_c),
            "/prediction/tip": (np.asarray(tm, np.int64), tip_m),
            "/tf": (vis, e.tf),
            "/prediction/backbone": (vis, e.scenes),
        }

    def _encoded(self, *batch: np.ndarray) -> _Encoded:
        """The arguments of :meth:`encode`, encoded per topic."""
        samples, t_mono_ns, wall_ns, cmd_kpa, measured_kpa, visual = batch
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
        tf_rows = self._tf_rows(km.frames[vrows]) if len(vrows) else []

        st_c = self._states(kc)
        st_m = self._states(km)
        pose_c = self._poses(kc)
        pose_m = self._poses(km)
        okm = km.ok.tolist()
        self.unknown += int(np.count_nonzero(~km.ok))
        self.errors += int(np.count_nonzero(~kc.ok)) + int(np.count_nonzero(~km.ok))
        self.clipped += sum(1 for i in range(n) if okm[i] and km.notes[i] is not None)

        sec, nsec = np.divmod(np.asarray(wall_ns, dtype=np.int64), _BILLION)
        stamps = [{"sec": a, "nsec": b} for a, b in zip(sec.tolist(), nsec.tolist(), strict=True)]
        rows = list(zip(samples_l, t_l, strict=True))
        state_c = encode_many(
            [
                _state(s, t, "commanded", st, WHY_COMMANDED)
                for (s, t), st in zip(rows, st_c, strict=True)
            ]
        )
        state_m = encode_many(
            [
                _state(s, t, "measured", st, WHY_MEASURED)
                for (s, t), st in zip(rows, st_m, strict=True)
            ]
        )
        tip_c: list[Any] = _pose_msgs(stamps, pose_c)
        tip_m: list[Any] = _pose_msgs(stamps, pose_m)
        vis_l = vrows.tolist()
        parents = ["base", *self.frame_names[:-1]]
        tf_msgs = encode_many(
            [
                {
                    "transforms": [
                        {
                            "timestamp": stamps[i],
                            "parent_frame_id": par,
                            "child_frame_id": child,
                            "translation": tr,
                            "rotation": rot,
                        }
                        for par, child, (tr, rot) in zip(
                            parents, self.frame_names, tf_rows[r], strict=True
                        )
                    ]
                }
                for r, i in enumerate(vis_l)
            ]
        )
        scene = self._scene
        entity = scene["entities"][0]
        smeta = entity["metadata"][1]
        line = entity["lines"][0]
        scenes = []
        for r, i in enumerate(vis_l):  # one skeleton, refilled: orjson reads it at dumps time
            entity["timestamp"] = stamps[i]
            smeta["value"] = str(samples_l[i])
            line["points"] = bb_text[r]
            scenes.append(encode_message(scene))
        return _Encoded(wall_l, state_c, state_m, tip_c, tip_m, vis_l, tf_msgs, scenes)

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
        """The ``points`` array of each backbone (metres, rounded to 1 um), as JSON text
        built for the whole batch at once by :func:`points_json`."""
        return [orjson.Fragment(t) for t in points_json(pts)]


def _state(sample: int, t: int, source: str, st: Any, why: str) -> dict[str, Any]:
    if st is None:
        return {
            "sample": sample,
            "t_mono_ns": t,
            "source": source,
            "tip_mm": [None, None, None],
            "segments": [],
            "error": why,
        }
    return {
        "sample": sample,
        "t_mono_ns": t,
        "source": source,
        "tip_mm": st[0],
        "segments": st[1],
        "error": st[2],
    }


def _pose_msgs(stamps: list[dict[str, int]], poses: list[Any]) -> list[bytes | None]:
    """Encoded PoseInFrame per row (None where the row has no prediction)."""
    return [
        None if p is None else encode_message({"timestamp": ts, "frame_id": "base", "pose": p})
        for ts, p in zip(stamps, poses, strict=True)
    ]


_POINT_KEYS = (b'{"x":', b',"y":', b',"z":')
_NUM = 11  # sign, 3 integer digits, point, 6 decimals


def points_json(pts_m: np.ndarray) -> list[bytes]:
    """``[{"x":..,"y":..,"z":..},...]`` for each row of (m, k, 3) coordinates in metres that
    are multiples of 1e-6 (rounded to 1 um): numbers as exact decimals with at most six
    places, trailing zeros dropped (0.0123, -0.5, 1.0), formatted with numpy for the whole
    batch. Rows with a non-finite or >= 1 km value are encoded by orjson (null for NaN)."""
    m, k, _ = pts_m.shape
    if m == 0:
        return []
    with np.errstate(invalid="ignore"):
        big = ~np.isfinite(pts_m) | (np.abs(pts_m) >= 999.0)
        ki = np.rint(np.where(big, 0.0, pts_m) * 1e6).astype(np.int64)
    a = np.abs(ki)
    ip, fp = np.divmod(a, 1_000_000)
    num = np.empty((m, k, 3, _NUM), np.uint8)
    keep = np.empty((m, k, 3, _NUM), bool)
    num[..., 0] = ord("-")
    keep[..., 0] = ki < 0
    for j, p in enumerate((100, 10, 1)):
        num[..., 1 + j] = 48 + (ip // p) % 10
        keep[..., 1 + j] = ip >= p
    keep[..., 3] = True
    num[..., 4] = ord(".")
    keep[..., 4] = True
    for j in range(6):
        num[..., 5 + j] = 48 + (fp // 10 ** (5 - j)) % 10
        keep[..., 5 + j] = (fp % 10 ** (6 - j)) != 0
    keep[..., 5] = True
    width = 3 * (5 + _NUM) + 2
    text = np.empty((m, k, width), np.uint8)
    mask = np.ones((m, k, width), bool)
    for c in range(3):
        at = c * (5 + _NUM)
        text[:, :, at : at + 5] = np.frombuffer(_POINT_KEYS[c], np.uint8)
        text[:, :, at + 5 : at + 5 + _NUM] = num[:, :, c]
        mask[:, :, at + 5 : at + 5 + _NUM] = keep[:, :, c]
    text[:, :, -2:] = np.frombuffer(b"},", np.uint8)
    mask[:, -1, -1] = False  # no comma after the last point
    flat = text[mask].tobytes()
    ends = np.cumsum(mask.reshape(m, -1).sum(axis=1)).tolist()
    out, start = [], 0
    bad = big.reshape(m, -1).any(axis=1).tolist()
    for r, end in enumerate(ends):
        if bad[r]:
            pts = pts_m[r].tolist()
            out.append(orjson.dumps([{"x": x, "y": y, "z": z} for x, y, z in pts]))
        else:
            out.append(b"[" + flat[start:end] + b"]")
        start = end
    return out
