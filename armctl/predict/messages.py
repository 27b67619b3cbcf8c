"""The prediction topics, computed and encoded for a batch of samples (see the package doc).

Per sample, in this order, all at the sample's log time:

    /prediction/state           armctl.ArmState         source "commanded", then "measured"
    /prediction/commanded/tip   foxglove.PoseInFrame    when the commanded prediction exists
    /prediction/tip             foxglove.PoseInFrame    when the measured prediction exists
    /tf                         foxglove.FrameTransforms  visual samples, measured, with backbone
    /prediction/backbone        foxglove.SceneUpdate      the same samples

Rules (the same for a run and for ``replay --predict-only``):

* pressures outside the arm's calibrated range are clipped to it; a chamber clipped by more
  than :data:`CLIP_NOTE_KPA` is named in ``ArmState.error`` and the row counts in
  :attr:`Predictor.clipped` (measured rows); a reading from 0 down to
  -:data:`VENTED_NOISE_KPA` kPa gauge (a vented chamber's sensor noise) is taken as 0 kPa;
* a row with an unknown (NaN) pressure, or whose kinematics fail, has no prediction: its state
  says why (``tip_mm`` nulls, no segments) and no pose is written;
* numbers are written at a fixed resolution (:data:`RESOLUTION`): lengths and positions in
  mm to 0.1 um, positions in metres (Foxglove) to 0.1 um, backbone points to 1 um, angles
  and quaternion components to 1e-9, curvature to 1e-12 /mm. That is far below what the
  model or any marker can tell, and it lets the text of thousands of messages be rendered
  at once from integer arrays (:class:`armctl.log.jsontext.Template`), byte for byte what
  :func:`armctl.log.writer.encode_message` (orjson) writes for the same rounded message.
  Rows the templates cannot hold (no prediction, a clip note, a huge or non-finite value)
  are built as dicts and encoded by orjson.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from armctl.geometry import quaternions, relative
from armctl.log import foxglove as fx
from armctl.log.jsontext import Slot, Template, render, rounded, split
from armctl.log.mcap_file import message_headers
from armctl.log.writer import encode_message

VISUAL_RATE_HZ = 50.0  # cap on the 3D topics (backbone, /tf)
CLIP_NOTE_KPA = 0.5  # clipping by less than this (sensor noise around 0 kPa) is not noted
VENTED_NOISE_KPA = 2.0  # readings from 0 down to -this kPa gauge count as 0 kPa (noise)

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
    noted: np.ndarray  # (n,) bool: the rows with a note
    lengths: np.ndarray  # (n, n_ch) chamber lengths (mm) of the clipped pressures
    tip: np.ndarray  # (n, 3) mm
    frames: np.ndarray  # (n, n_seg, 4, 4) segment end frames in the base frame (mm)
    kappa: np.ndarray  # (n, n_seg)
    phi: np.ndarray
    theta: np.ndarray
    length: np.ndarray
    chamber_lengths: np.ndarray  # (n, n_ch)
    ends: np.ndarray  # (n, n_seg, 3) predicted segment-end markers (the frames' origins when
    # the arm has no marker offsets or sag)


# decimals of each kind of number (see the module doc)
MM_DECIMALS = 4
M_DECIMALS = 7
BACKBONE_DECIMALS = 6
ANGLE_DECIMALS = 9
QUAT_DECIMALS = 9
KAPPA_DECIMALS = 12
RESOLUTION = {
    "mm": 10.0**-MM_DECIMALS,
    "m": 10.0**-M_DECIMALS,
    "backbone_m": 10.0**-BACKBONE_DECIMALS,
    "rad": 10.0**-ANGLE_DECIMALS,
    "quaternion": 10.0**-QUAT_DECIMALS,
    "kappa_per_mm": 10.0**-KAPPA_DECIMALS,
}


class Rendered(NamedTuple):
    """One topic's messages for a batch: the row of each, their text (records when rendered
    with a head) one after another and the n + 1 offsets."""

    rows: np.ndarray
    body: bytes
    offsets: np.ndarray


Head = Any  # (topic, count) -> (channel id, first sequence number); None: no record headers


class Predictor:
    """Predictions of an arm and their encoded messages, for batches of samples."""

    def __init__(self, arm: Any, *, templates: bool = True) -> None:
        """``templates=False``: every message built as a dict and encoded by orjson, one by
        one (the reference the templates are tested against; slow)."""
        self.arm = arm
        self.use_templates = templates
        lo, hi = arm.pressure_range_kpa()
        self.lo = np.asarray(lo, dtype=float)
        self.hi = np.asarray(hi, dtype=float)
        self.n_seg = int(arm.n_segments)
        self.names = channel_names(int(arm.n_chambers))
        self.frame_names = fx.segment_frame_names(self.n_seg)
        self.clipped = 0  # measured rows whose clip was noted
        self.unknown = 0  # measured rows without a prediction (NaN pressure)
        self.errors = 0  # predictions that could not be computed (kinematics, backbone)
        self._templates: dict[tuple[Any, ...], Template] = {}  # by message kind, on first use

    # ------------------------------------------------------------------ numbers
    def _notes(
        self, p: np.ndarray, q: np.ndarray, finite: np.ndarray
    ) -> tuple[list[str | None], np.ndarray]:
        """(the clip note of each row, which rows have one)."""
        # a vented chamber's reading a little below 0 kPa gauge is noise, not a clip
        ref = np.where((p < 0.0) & (p >= -VENTED_NOISE_KPA), 0.0, p)
        over = (np.abs(q - ref) > CLIP_NOTE_KPA) & finite[:, None]
        noted = over.any(axis=1)
        notes: list[str | None] = [None] * len(p)
        names = self.names
        for i in np.flatnonzero(noted).tolist():
            notes[i] = "clipped to the calibrated range: " + ", ".join(
                f"{names[c]} {p[i, c]:.2f} kPa" for c in np.flatnonzero(over[i]).tolist()
            )
        return notes, noted

    def _forward(self, q: np.ndarray) -> tuple[np.ndarray, Any, np.ndarray]:
        """(lengths, Forward, ok) for clipped pressures; rows that fail get NaN, ok False."""
        arm = self.arm  # forward_pressures: the one prediction path (the arm's every term)
        try:
            fw = arm.forward_pressures(q)
            return fw.chamber_lengths_mm, fw, np.ones(len(q), dtype=bool)
        except Exception:  # noqa: BLE001 - a prediction never raises: find the bad rows
            pass
        ok = np.ones(len(q), dtype=bool)
        good = q.copy()
        for i in range(len(q)):
            try:
                arm.forward_pressures(q[i : i + 1])
            except Exception:  # noqa: BLE001
                ok[i] = False
                good[i] = self.lo
        fw = arm.forward_pressures(good)
        return fw.chamber_lengths_mm, fw, ok

    def kinematics(self, p_kpa: np.ndarray) -> Kinematics:
        """Predictions for pressures (n, n_ch): clipped, noted, forward kinematics."""
        p = np.asarray(p_kpa, dtype=float).reshape(-1, len(self.lo))
        n = len(p)
        finite = np.isfinite(p).all(axis=1)
        q = np.clip(np.where(finite[:, None], p, self.lo), self.lo, self.hi)
        # commands hold for many samples: each run of equal rows is computed once
        new = np.ones(n, dtype=bool)
        if n > 1:
            new[1:] = (q[1:] != q[:-1]).any(axis=1)
        runs = int(np.count_nonzero(new))
        at = np.cumsum(new) - 1 if 2 * runs < n else None
        lengths, fw, ok = self._forward(q if at is None else q[new])
        m, ns = (n if at is None else runs), self.n_seg

        def rows(v: Any, *shape: int) -> np.ndarray:
            a = np.asarray(v, dtype=float).reshape(m, *shape)
            return a if at is None else a[at]

        notes, noted = self._notes(p, q, finite)
        return Kinematics(
            ok=finite & (ok if at is None else ok[at]),
            notes=notes,
            noted=noted,
            lengths=lengths if at is None else lengths[at],
            tip=rows(fw.tip_mm, 3),
            frames=rows(fw.frames, ns, 4, 4),
            kappa=rows(fw.kappa_per_mm, ns),
            phi=rows(fw.phi_rad, ns),
            theta=rows(fw.theta_rad, ns),
            length=rows(fw.length_mm, ns),
            chamber_lengths=rows(fw.chamber_lengths_mm, 3 * ns),
            ends=rows(fw.marker_points_mm, ns, 3),
        )

    def _backbone(
        self, lengths: np.ndarray, frames: np.ndarray
    ) -> tuple[np.ndarray | None, np.ndarray]:
        """Backbone points in metres (m, k, 3) of lengths whose segment frames are known,
        and which rows succeeded."""
        if not len(lengths):
            return None, np.zeros(0, dtype=bool)
        try:
            pts = np.asarray(self.arm.backbone_mm(lengths, frames=frames), dtype=float)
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
        return pts * fx.MM_TO_M, ok

    # ------------------------------------------------------------------ messages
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
        got = self.render(samples, t_mono_ns, wall_ns, cmd_kpa, measured_kpa, visual)
        wall = np.asarray(wall_ns, dtype=np.int64).reshape(-1).tolist()
        per_row: list[list[Item]] = [[] for _ in wall]
        for topic in _ROW_ORDER:  # a row's messages in this order, topic by topic
            r = got[topic]
            for row, data in zip(r.rows.tolist(), split(r.body, r.offsets), strict=True):
                per_row[row].append((topic, data, wall[row], None))
        items: list[Item] = []
        offsets = [0]
        for msgs in per_row:
            items.extend(msgs)
            offsets.append(len(items))
        return items, offsets

    def render(self, *batch: np.ndarray, head: Head = None) -> dict[str, Rendered]:
        """The messages of :meth:`encode` (same arguments) by topic, each topic's text in
        one piece (bulk writers: ``replay --predict-only``). With ``head`` (a function of
        (topic, count) giving (channel id, first sequence number)) each message is an MCAP
        Message record, ready for :meth:`armctl.log.writer.LogWriter.write_record_groups`."""
        return {topic: job.run() for topic, job in self.prepare(*batch, head=head).items()}

    def prepare(self, *batch: np.ndarray, head: Head = None) -> dict[str, Job]:
        """:meth:`render` in two steps: the predictions and every number now, the text when
        each topic's :meth:`Job.run` is called (the C renderer releases the GIL, so a bulk
        writer renders one batch in a thread while it predicts the next)."""
        samples, t_mono_ns, wall_ns, cmd_kpa, measured_kpa, visual = batch
        samples = np.asarray(samples, dtype=np.int64).reshape(-1)
        t_mono = np.asarray(t_mono_ns, dtype=np.int64).reshape(-1)
        wall = np.asarray(wall_ns, dtype=np.int64).reshape(-1)
        n = len(samples)
        kc = self.kinematics(cmd_kpa)
        km = self.kinematics(measured_kpa)
        vis = np.asarray(visual, dtype=bool).reshape(n) & km.ok
        vrows = np.flatnonzero(vis)
        pts, bb_ok = self._backbone(km.lengths[vrows], km.frames[vrows])
        self.errors += int(np.count_nonzero(~bb_ok))
        vrows = vrows[bb_ok]
        if pts is not None:
            pts = pts[bb_ok]
        self.unknown += int(np.count_nonzero(~km.ok))
        self.errors += int(np.count_nonzero(~kc.ok)) + int(np.count_nonzero(~km.ok))
        self.clipped += int(np.count_nonzero(km.ok & km.noted))
        sec, nsec = np.divmod(wall, _BILLION)
        stamp = np.stack([sec, nsec], axis=1)
        ids = np.stack([samples, t_mono], axis=1)
        out = {
            "/prediction/state": self._states(kc, km, ids, wall, head),
            "/prediction/commanded/tip": self._tips("/prediction/commanded/tip", kc, stamp, wall,
                                                    head),
            "/prediction/tip": self._tips("/prediction/tip", km, stamp, wall, head),
        }  # fmt: skip
        if len(vrows) and pts is not None:
            out["/tf"] = self._tf(km.frames[vrows], vrows, stamp[vrows], wall[vrows], head)
            out["/prediction/backbone"] = self._scenes(
                pts, vrows, np.concatenate([stamp[vrows], samples[vrows, None]], axis=1),
                wall[vrows], head,
            )  # fmt: skip
        else:
            out["/tf"] = out["/prediction/backbone"] = Job(
                "", [], np.zeros(0, bool), None, np.zeros(0, np.int64), None
            )
        return out  # fmt: skip

    # one topic each ----------------------------------------------------------------
    def _states(
        self, kc: Kinematics, km: Kinematics, ids: np.ndarray, wall: np.ndarray, head: Head
    ) -> Job:
        """Two ArmStates per row (commanded, then measured), rows in order."""
        n, ns = len(ids), self.n_seg
        srcs = ((kc, "commanded", WHY_COMMANDED), (km, "measured", WHY_MEASURED))
        items, values = [], []
        for k, source, _ in srcs:
            mm = np.concatenate(
                [k.tip]
                + [
                    np.concatenate(
                        [
                            k.length[:, s : s + 1],
                            k.chamber_lengths[:, 3 * s : 3 * s + 3],
                            k.ends[:, s],
                        ],
                        axis=1,
                    )  # fmt: skip
                    for s in range(ns)
                ],
                axis=1,
            )
            rad = np.stack([k.phi, k.theta], axis=2).reshape(n, 2 * ns)
            groups = {"i": ids, "mm": mm, "rad": rad, "k": k.kappa}
            tpl = self._template(("state", source), lambda s=source: _state_skeleton(s, ns))
            items.append((tpl, groups))
            values.append(groups)
        plain = np.empty(2 * n, dtype=bool)
        for t, (k, _, _) in enumerate(srcs):
            plain[t::2] = k.ok & ~k.noted

        def one(j: int) -> bytes:
            r, t = divmod(j, 2)
            k, source, why = srcs[t]
            g = values[t]
            sample, tm = int(ids[r, 0]), int(ids[r, 1])
            if not k.ok[r]:
                return encode_message(_state(sample, tm, source, None, why))
            mm = rounded(g["mm"][r], MM_DECIMALS).tolist()
            rad = rounded(g["rad"][r], ANGLE_DECIMALS).tolist()
            ka = rounded(g["k"][r], KAPPA_DECIMALS).tolist()
            segs = [
                _segment(ka[s], rad[2 * s], rad[2 * s + 1], mm[3 + 7 * s : 10 + 7 * s])
                for s in range(ns)
            ]
            return encode_message(_state(sample, tm, source, (mm[:3], segs, k.notes[r]), why))

        rows = np.repeat(np.arange(n, dtype=np.int64), 2)
        plain &= self.use_templates
        return _topic("/prediction/state", items, plain, one, rows, np.repeat(wall, 2), head)

    def _tips(
        self, topic: str, k: Kinematics, stamp: np.ndarray, wall: np.ndarray, head: Head
    ) -> Job:
        """PoseInFrame of the rows with a prediction: tip in metres, end orientation."""
        rows = np.flatnonzero(k.ok)
        pos = k.tip[rows] * fx.MM_TO_M
        quat = quaternions(k.frames[rows, -1])
        st = stamp[rows]
        tpl = self._template(("pose",), _pose_skeleton)

        def one(r: int) -> bytes:
            s = st[r].tolist()
            p = rounded(pos[r], M_DECIMALS).tolist()
            q = rounded(quat[r], QUAT_DECIMALS).tolist()
            return encode_message(_pose_msg({"sec": s[0], "nsec": s[1]}, p, q))

        items = [(tpl, {"i": st, "m": pos, "q": quat})]
        plain = np.full(len(rows), self.use_templates)
        return _topic(topic, items, plain, one, rows, wall[rows], head)

    def _tf(
        self, frames: np.ndarray, rows: np.ndarray, stamp: np.ndarray, wall: np.ndarray,
        head: Head,
    ) -> Job:  # fmt: skip
        """FrameTransforms base -> s1_end -> s2_end ... (metres) of the visual rows."""
        ns = self.n_seg
        rel = [frames[:, 0]] + [relative(frames[:, j - 1], frames[:, j]) for j in range(1, ns)]
        tr = np.concatenate([m[:, :3, 3] * fx.MM_TO_M for m in rel], axis=1)
        rot = np.concatenate([quaternions(m) for m in rel], axis=1)
        names = self.frame_names
        parents = ["base", *names[:-1]]
        tpl = self._template(("tf",), lambda: _tf_skeleton(parents, names))

        def one(r: int) -> bytes:
            s = stamp[r].tolist()
            t = rounded(tr[r], M_DECIMALS).reshape(ns, 3).tolist()
            q = rounded(rot[r], QUAT_DECIMALS).reshape(ns, 4).tolist()
            return encode_message(_tf_msg({"sec": s[0], "nsec": s[1]}, parents, names, t, q))

        items = [(tpl, {"i": np.tile(stamp, (1, ns)), "m": tr, "q": rot})]
        return _topic("/tf", items, np.full(len(rows), self.use_templates), one, rows, wall, head)

    def _scenes(
        self, pts: np.ndarray, rows: np.ndarray, ints: np.ndarray, wall: np.ndarray, head: Head
    ) -> Job:
        """SceneUpdate with the backbone line strip (metres, 1 um) of the visual rows;
        ``ints`` per row: sec, nsec, sample."""
        m, kp, _ = pts.shape
        flat = pts.reshape(m, 3 * kp)
        tpl = self._template(("scene", kp), lambda: _scene_skeleton(kp))

        def one(r: int) -> bytes:
            s, ns_, sample = ints[r].tolist()
            p = rounded(flat[r], BACKBONE_DECIMALS).reshape(kp, 3).tolist()
            return encode_message(_scene_msg({"sec": s, "nsec": ns_}, str(sample), p))

        items = [(tpl, {"i": ints, "p": flat})]
        plain = np.full(m, self.use_templates)
        return _topic("/prediction/backbone", items, plain, one, rows, wall, head)

    def _template(self, key: tuple[Any, ...], make: Any) -> Template:
        tpl = self._templates.get(key)
        if tpl is None:
            tpl = self._templates[key] = Template(make())
        return tpl


_ROW_ORDER = (
    "/prediction/state",
    "/prediction/commanded/tip",
    "/prediction/tip",
    "/tf",
    "/prediction/backbone",
)


# ---------------------------------------------------------------------- message builders
# One builder per message: called with Slots they make the templates, with numbers the
# messages of the rows the templates cannot hold; so both write the same keys in one order.
def _segment(kappa: Any, phi: Any, theta: Any, mm7: list[Any]) -> dict[str, Any]:
    """One segment of an ArmState; ``mm7``: length, 3 chamber lengths, end (x, y, z)."""
    return {
        "kappa_per_mm": kappa,
        "phi_rad": phi,
        "theta_rad": theta,
        "length_mm": mm7[0],
        "chamber_lengths_mm": mm7[1:4],
        "end_mm": mm7[4:7],
    }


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


def _state_skeleton(source: str, n_seg: int) -> dict[str, Any]:
    mm = [Slot("mm", c, MM_DECIMALS) for c in range(3 + 7 * n_seg)]
    segs = [
        _segment(Slot("k", s, KAPPA_DECIMALS), Slot("rad", 2 * s, ANGLE_DECIMALS),
                 Slot("rad", 2 * s + 1, ANGLE_DECIMALS), mm[3 + 7 * s : 10 + 7 * s])
        for s in range(n_seg)
    ]  # fmt: skip
    return _state(Slot("i", 0), Slot("i", 1), source, (mm[:3], segs, None), "")  # type: ignore[arg-type]


def _xyz(v: list[Any]) -> dict[str, Any]:
    return {"x": v[0], "y": v[1], "z": v[2]}


def _xyzw(v: list[Any]) -> dict[str, Any]:
    return {"x": v[0], "y": v[1], "z": v[2], "w": v[3]}


def _pose_msg(stamp: dict[str, Any], pos: list[Any], quat: list[Any]) -> dict[str, Any]:
    return {
        "timestamp": stamp,
        "frame_id": "base",
        "pose": {"position": _xyz(pos), "orientation": _xyzw(quat)},
    }


def _pose_skeleton() -> dict[str, Any]:
    return _pose_msg(
        {"sec": Slot("i", 0), "nsec": Slot("i", 1)},
        [Slot("m", c, M_DECIMALS) for c in range(3)],
        [Slot("q", c, QUAT_DECIMALS) for c in range(4)],
    )


def _tf_msg(
    stamp: Any, parents: list[str], children: list[str], tr: list[Any], rot: list[Any]
) -> dict[str, Any]:
    """``stamp``: one timestamp for every transform, or one per transform."""
    stamps = stamp if isinstance(stamp, list) else [stamp] * len(children)
    return {
        "transforms": [
            {
                "timestamp": ts,
                "parent_frame_id": par,
                "child_frame_id": child,
                "translation": _xyz(t),
                "rotation": _xyzw(q),
            }
            for ts, par, child, t, q in zip(stamps, parents, children, tr, rot, strict=True)
        ]
    }


def _tf_skeleton(parents: list[str], children: list[str]) -> dict[str, Any]:
    ns = len(children)
    stamps = [{"sec": Slot("i", 2 * j), "nsec": Slot("i", 2 * j + 1)} for j in range(ns)]
    tr = [[Slot("m", 3 * j + c, M_DECIMALS) for c in range(3)] for j in range(ns)]
    rot = [[Slot("q", 4 * j + c, QUAT_DECIMALS) for c in range(4)] for j in range(ns)]
    return _tf_msg(stamps, parents, children, tr, rot)


def _scene_msg(stamp: dict[str, Any], sample: Any, pts: list[Any]) -> dict[str, Any]:
    """foxglove.SceneUpdate: the backbone line strip (points in metres) of one sample."""
    scene = fx.scene_update_line_strip(0, [], metadata={"source": "measured"})
    entity = scene["entities"][0]
    entity["timestamp"] = stamp
    entity["metadata"].append({"key": "sample", "value": sample})
    entity["lines"][0]["points"] = [_xyz(p) for p in pts]
    return scene


def _scene_skeleton(k: int) -> dict[str, Any]:
    pts = [[Slot("p", 3 * j + c, BACKBONE_DECIMALS) for c in range(3)] for j in range(k)]
    stamp = {"sec": Slot("i", 0), "nsec": Slot("i", 1)}
    return _scene_msg(stamp, Slot("i", 2, quoted=True), pts)


# ---------------------------------------------------------------------- rendering
class Job(NamedTuple):
    """One topic's messages of a batch, numbers ready, text not yet rendered."""

    topic: str
    items: list[tuple[Template, dict[str, np.ndarray]]]
    plain: np.ndarray  # per message: the template may write it
    one: Any  # one(j): message j built as a dict, JSON bytes
    rows: np.ndarray  # the row of each message
    head: tuple[int, np.ndarray, np.ndarray] | None

    def run(self) -> Rendered:
        """The messages (see :func:`_topic`); safe in another thread."""
        rows = np.asarray(self.rows, dtype=np.int64)
        if not len(self.plain):
            return Rendered(rows, b"", np.zeros(1, np.int64))
        body, offs, bad = render(self.items, self.head)
        redo = np.flatnonzero(bad | ~self.plain)
        if len(redo):
            body, offs = _patched(body, offs, redo.tolist(), self.one, self.head)
        return Rendered(rows, body, offs)


def _topic(
    topic: str, items: list[tuple[Template, dict[str, np.ndarray]]], plain: np.ndarray,
    one: Any, rows: np.ndarray, wall: np.ndarray, head: Head,
) -> Job:  # fmt: skip
    """The m messages of one topic (``items``: templates rendered row by row, see
    :func:`armctl.log.jsontext.render`); message j is written by ``one(j)`` (a dict
    through orjson) where it is not ``plain`` or the template could not hold a value.
    ``head`` is asked for the sequence numbers now."""
    m = len(plain)
    h = None
    if head is not None:
        ch, seq0 = head(topic, m)
        h = (ch, seq0 + np.arange(m, dtype=np.int64), wall)
    return Job(topic, items, plain, one, rows, h)


def _patched(
    body: bytes, offs: np.ndarray, redo: list[int], one: Any,
    head: tuple[int, np.ndarray, np.ndarray] | None,
) -> tuple[bytes, np.ndarray]:  # fmt: skip
    """``body`` with messages ``redo`` (ascending) replaced by ``one(j)``, framed like the
    others."""
    o = offs.tolist()
    lens = np.diff(offs)
    pieces: list[bytes] = []
    done = 0  # messages already in pieces
    for j in redo:
        pieces.append(body[o[done] : o[j]])
        data = one(j)
        if head is not None:
            data = _framed(head[0], head[1][j : j + 1], head[2][j : j + 1], [data])[0]
        pieces.append(data)
        lens[j] = len(data)
        done = j + 1
    pieces.append(body[o[done] :])
    offsets = np.zeros(len(offs), dtype=np.int64)
    np.cumsum(lens, out=offsets[1:])
    return b"".join(pieces), offsets


def _framed(ch: int, seq: np.ndarray, wall: np.ndarray, msgs: list[bytes]) -> list[bytes]:
    """Each message with its MCAP Message record header in front."""
    heads = message_headers(ch, seq, wall, np.fromiter(map(len, msgs), np.int64, len(msgs)))
    return [h + d for h, d in zip(heads, msgs, strict=True)]
