"""The prediction topics, computed and encoded for a batch of samples (see the package doc).

Per sample, in this order, all at the sample's log time:

    /prediction/state           armctl/msg/ArmState (CDR)   source commanded (visual samples
                                                            only), then measured (every sample)
    /prediction/commanded/tip   foxglove_msgs/msg/PoseInFrame (CDR)  visual samples, when that
                                                            prediction exists
    /prediction/tip             foxglove_msgs/msg/PoseInFrame (CDR)  the same
    /prediction/event           armctl.RunEvent (JSON)      when a source's clip note or its
                                                            reason for no prediction changes
    /tf                         foxglove.FrameTransforms    visual samples, measured
    /prediction/backbone        foxglove.SceneUpdate        the same samples

The visual samples are those the caller marks (at most :data:`VISUAL_RATE_HZ` in a run): the
tips exist for Foxglove's 3D panel (every sample's tip is the measured state's ``tip_mm``),
and a commanded prediction is a function of ``/pressure/command`` and the recorded arm
(docs/log-format.md, "Size").

The binary messages are rows of numpy structured arrays laid out by
:mod:`armctl.log.topics` (one definition per topic); the two JSON topics are dicts encoded by
orjson (:func:`armctl.log.writer.encode_message`).

Rules (the same for a run and for ``replay --predict-only``):

* pressures outside the arm's calibrated range are clipped to it; a chamber clipped by more
  than :data:`CLIP_NOTE_KPA` sets the state's ``clipped`` flag, its text goes to
  ``/prediction/event`` when it changes, and the row counts in :attr:`Predictor.clipped`
  (measured rows); a reading from 0 down to -:data:`VENTED_NOISE_KPA` kPa gauge (a vented
  chamber's sensor noise) is taken as 0 kPa;
* a row with an unknown (NaN) pressure, or whose kinematics fail, has no prediction: its state
  has ``ok`` false, a flag saying why and NaN values, and no pose is written;
* numbers are rounded to a fixed step (:data:`RESOLUTION`): in the binary topics to powers
  of two (lengths and positions 2**-10 mm = 0.98 um, tips in metres 2**-20 m, angles and
  quaternion components 2**-20, curvature 2**-30 /mm), in the JSON ones to decimals (/tf
  translations 1 um, backbone points 10 um, rotations 1e-7). That is far below what the
  model or any marker can tell; it makes a batch's numbers the same bytes as one sample's (a
  vectorised sum may differ in its last bit), leaves the binary values' low bits zero (which
  compresses) and keeps the JSON text short.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from armctl.geometry import quaternions, relative
from armctl.log import foxglove as fx
from armctl.log import topics as lt
from armctl.log.cdr import Layout
from armctl.log.writer import encode_message
from armctl.predict.skeleton import Skeleton, Spliced

# cap on the 3D topics (backbone, /tf): they are for viewing, and the arm is slow (a chamber
# fills in about a second); at 50 Hz they were a third of the log and three quarters of
# replay --predict-only's time (docs/log-format.md, "Size"). replay --visual-rate raises it.
VISUAL_RATE_HZ = 10.0
CLIP_NOTE_KPA = 0.5  # clipping by less than this (sensor noise around 0 kPa) is not noted
VENTED_NOISE_KPA = 2.0  # readings from 0 down to -this kPa gauge count as 0 kPa (noise)

TOPIC_EVENT = "/prediction/event"
#: topic -> schema name (binary topics: their layout's name, see :meth:`Predictor.layouts`)
PREDICTION_TOPICS: dict[str, str] = {
    lt.TOPIC_STATE: "armctl/msg/ArmState",
    lt.TOPIC_TIP: "foxglove_msgs/msg/PoseInFrame",
    lt.TOPIC_COMMANDED_TIP: "foxglove_msgs/msg/PoseInFrame",
    TOPIC_EVENT: "armctl.RunEvent",
    "/prediction/backbone": "foxglove.SceneUpdate",
    "/tf": "foxglove.FrameTransforms",
}
WHY_UNKNOWN = "pressures unknown"
WHY_FAILED = "prediction failed"
_BILLION = 1_000_000_000

Item = tuple[str, bytes, int, Any]


def channel_names(n_channels: int) -> list[str]:
    """Segment-major chamber names: s1c1, s1c2, s1c3, s2c1, ..."""
    return [f"s{i // 3 + 1}c{i % 3 + 1}" for i in range(n_channels)]


class Kinematics(NamedTuple):
    """One batch of predictions (n rows); rows with ``ok`` False have no prediction.

    ``ok``, ``finite``, ``notes`` and ``noted`` are per row; the predictions (``lengths`` to
    ``ends``) are per computed row: row i's are at ``at[i]`` (:meth:`rows`), each run of
    equal pressures computed once (``at`` None: row i's are at i)."""

    ok: np.ndarray  # (n,) bool
    finite: np.ndarray  # (n,) bool: every pressure known
    notes: list[str | None]  # clip note per row (None: nothing worth noting)
    noted: np.ndarray  # (n,) bool: the rows with a note
    lengths: np.ndarray  # (m, n_ch) chamber lengths (mm) of the clipped pressures
    tip: np.ndarray  # (m, 3) mm
    # (m, n_seg, 4, 4) segment end frames in the base frame (mm); None in the compact form
    # of an arm without model terms (:meth:`Predictor.frames` builds the rows it is asked for)
    frames: np.ndarray | None
    kappa: np.ndarray  # (m, n_seg)
    phi: np.ndarray
    theta: np.ndarray
    length: np.ndarray
    chamber_lengths: np.ndarray  # (m, n_ch)
    ends: np.ndarray  # (m, n_seg, 3) predicted segment-end markers (the frames' origins when
    # the arm has no marker offsets or sag)
    at: np.ndarray | None = None  # (n,) each row's computed row; None: the same row

    def rows(self, rows: Any) -> Any:
        """The computed rows of ``rows`` (an index of rows: an array, a slice, ``...``)."""
        if self.at is None:
            return rows
        return self.at[rows]


# The binary topics' steps are powers of two: a multiple of 2**-14 mm is a double whose low
# mantissa bits are zero, which zstd stores in a fraction of the bytes a decimal step's
# double takes (whose every bit looks random). The JSON topics round to decimals (short text).
# About 1 um and 1 urad (issue 20: a thousandth of the model's location error, a
# hundredth of the tip's jitter from 0.2 kPa sensor noise; finer steps only store noise).
MM_BITS = 10  # 2**-10 mm = 0.98 um
M_BITS = 20  # 2**-20 m = 0.95 um
ANGLE_BITS = 20  # 2**-20 rad = 0.95e-6 rad (quaternion components too)
KAPPA_BITS = 30  # 2**-30 /mm = 0.93e-9 /mm (over a 150 mm segment: 0.14e-6 rad)
#: backbone points per bending section in /prediction/backbone (a view, not a measurement):
#: a 100 mm section bent 90 deg is drawn in chords of 11.25 deg, about 0.3 mm inside its arc
BACKBONE_POINTS = 8
M_DECIMALS = 6  # JSON: /tf translations, m (1 um)
BACKBONE_DECIMALS = 5  # JSON: backbone points, m (10 um: a line drawn in the 3D panel)
QUAT_DECIMALS = 7  # JSON: /tf rotations
RESOLUTION = {
    "mm": 2.0**-MM_BITS,
    "m": 2.0**-M_BITS,
    "rad": 2.0**-ANGLE_BITS,
    "quaternion": 2.0**-ANGLE_BITS,
    "kappa_per_mm": 2.0**-KAPPA_BITS,
    "tf_m": 10.0**-M_DECIMALS,
    "tf_quaternion": 10.0**-QUAT_DECIMALS,
    "backbone_m": 10.0**-BACKBONE_DECIMALS,
}


def quantized(x: np.ndarray, bits: int) -> np.ndarray:
    """``x`` rounded to the nearest multiple of 2**-bits (exact arithmetic: scaling by a
    power of two loses nothing)."""
    return np.round(np.asarray(x, dtype=float) * 2.0**bits) * 2.0**-bits


class Deferred(NamedTuple):
    """JSON messages whose numbers are computed and whose text is not written yet
    (``Predictor(defer_text=True)``: a bulk writer renders them on its writing thread)."""

    skeleton: Skeleton
    ints: np.ndarray
    floats: np.ndarray

    def render(self) -> list[bytes]:
        return self.skeleton.render(self.ints, self.floats)

    def spliced(self) -> Spliced:
        """The text laid out, to be joined in one copy (a bulk writer's framing:
        :func:`armctl.log.framing.frame`)."""
        return self.skeleton.spliced(self.ints, self.floats)


class Encoded(NamedTuple):
    """One topic's messages for a batch: the row of each, and the messages (a structured
    array of fixed-size CDR messages, a list of JSON bytes, or JSON still to render)."""

    rows: np.ndarray
    messages: np.ndarray | list[bytes] | Deferred


class Predictor:
    """Predictions of an arm and their encoded messages, for batches of samples."""

    def __init__(self, arm: Any, *, every_sample: bool = False, defer_text: bool = False) -> None:
        """``every_sample``: the tips and the commanded states on every sample too, as logs
        before issue 20 held them (benchmarks that write that layout for comparison); a run
        and ``replay --predict-only`` write them on the visual samples only.
        ``defer_text``: :meth:`messages` gives ``/tf`` and the backbone as :class:`Deferred`
        (their numbers; the text is written by ``.render()``, e.g. on a writing thread)."""
        self.arm = arm
        self.every_sample = bool(every_sample)
        self.defer_text = bool(defer_text)  # /tf and backbone from messages() as Deferred
        lo, hi = arm.pressure_range_kpa()
        self.lo = np.asarray(lo, dtype=float)
        self.hi = np.asarray(hi, dtype=float)
        # readings in here are neither clipped nor noted (below 0: maybe vented noise)
        self._quiet_lo = np.maximum(self.lo, 0.0)
        self.n_seg = int(arm.n_segments)
        self.names = channel_names(int(arm.n_chambers))
        self.frame_names = fx.segment_frame_names(self.n_seg)
        self.clipped = 0  # measured rows whose clip was noted
        self.unknown = 0  # measured rows without a prediction (NaN pressure)
        self.errors = 0  # predictions that could not be computed (kinematics, backbone)
        self.state_layout = lt.arm_state(self.n_seg, int(arm.n_chambers))
        self.pose_layout = lt.pose_in_frame("base")
        self._said: dict[str, str | None] = {"commanded": None, "measured": None}  # last text
        self._tf_skeleton: Skeleton | None = None  # the visual messages' text, cut at numbers
        self._scene_skeleton: Skeleton | None = None

    def layouts(self) -> dict[str, Layout]:
        """The binary prediction topics and their layouts (the rest are JSON)."""
        return {
            lt.TOPIC_STATE: self.state_layout,
            lt.TOPIC_TIP: self.pose_layout,
            lt.TOPIC_COMMANDED_TIP: self.pose_layout,
        }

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
        """(lengths, Forward, ok) for clipped pressures; rows that fail get NaN, ok False.
        The Forward has frames only where the arm's model needs them (:meth:`frames`)."""
        arm = self.arm  # forward_pressures: the one prediction path (the arm's every term)
        try:
            fw = arm.forward_pressures(q, frames=False)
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
        fw = arm.forward_pressures(good, frames=False)
        return fw.chamber_lengths_mm, fw, ok

    def kinematics(self, p_kpa: np.ndarray, compact: bool = False) -> Kinematics:
        """Predictions for pressures (n, n_ch): clipped, noted, forward kinematics.
        ``compact``: the predictions of each run of equal rows once (:attr:`Kinematics.at`),
        the frames only when asked (:meth:`frames`); else one per row, frames included."""
        p = np.asarray(p_kpa, dtype=float).reshape(-1, len(self.lo))
        n = len(p)
        if bool(((p >= self._quiet_lo) & (p <= self.hi)).all()):  # nothing to clip or note
            finite, q = np.ones(n, dtype=bool), p
            notes: list[str | None] = [None] * n
            noted = np.zeros(n, dtype=bool)
        else:
            finite = np.isfinite(p).all(axis=1)
            q = np.clip(np.where(finite[:, None], p, self.lo), self.lo, self.hi)
            notes, noted = self._notes(p, q, finite)
        # commands hold for many samples: each run of equal rows is computed once
        new = np.ones(n, dtype=bool)
        if n > 1:
            new[1:] = (q[1:] != q[:-1]).any(axis=1)
        runs = int(np.count_nonzero(new))
        # worth it when a quarter of the rows go (compact: only the rows written are picked),
        # half of them (the full form spreads every value back over every row)
        at = np.cumsum(new) - 1 if (4 * runs < 3 * n if compact else 2 * runs < n) else None
        lengths, fw, ok = self._forward(q if at is None else q[new])
        frames = fw.frames
        if frames is None and not compact:
            frames = self.arm.frames_from_lengths(lengths)
        m, ns = (n if at is None else runs), self.n_seg
        expand = at is not None and not compact

        def rows(v: Any, *shape: int) -> np.ndarray:
            a = np.asarray(v, dtype=float).reshape(m, *shape)
            return a[at] if expand else a

        return Kinematics(
            ok=finite & (ok if at is None else ok[at]),
            finite=finite,
            notes=notes,
            noted=noted,
            lengths=rows(lengths, 3 * ns),
            tip=rows(fw.tip_mm, 3),
            frames=None if frames is None else rows(frames, ns, 4, 4),
            kappa=rows(fw.kappa_per_mm, ns),
            phi=rows(fw.phi_rad, ns),
            theta=rows(fw.theta_rad, ns),
            length=rows(fw.length_mm, ns),
            chamber_lengths=rows(fw.chamber_lengths_mm, 3 * ns),
            ends=rows(fw.marker_points_mm, ns, 3),
            at=None if expand else at,
        )

    def frames(self, k: Kinematics, computed: Any) -> np.ndarray:
        """The segment end frames (r, n_seg, 4, 4) of ``k``'s computed rows ``computed``
        (e.g. ``k.rows(rows)``)."""
        if k.frames is not None:
            return k.frames[computed]
        return self.arm.frames_from_lengths(k.lengths[computed])

    def _backbone(
        self, lengths: np.ndarray, frames: np.ndarray
    ) -> tuple[np.ndarray | None, np.ndarray]:
        """Backbone points in metres (m, k, 3) of lengths whose segment frames are known,
        and which rows succeeded."""
        if not len(lengths):
            return None, np.zeros(0, dtype=bool)
        try:
            pts = self.arm.backbone_mm(lengths, BACKBONE_POINTS, frames=frames)
            pts = np.asarray(pts, dtype=float)
            ok = np.ones(len(lengths), dtype=bool)
        except Exception:  # noqa: BLE001
            rows, ok = [], np.ones(len(lengths), dtype=bool)
            for i in range(len(lengths)):
                try:
                    one = self.arm.backbone_mm(lengths[i : i + 1], BACKBONE_POINTS)
                    rows.append(np.asarray(one)[0])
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
        ``items[offsets[i]:offsets[i + 1]]`` (topic, message bytes, log time, None)."""
        got = self.messages(samples, t_mono_ns, wall_ns, cmd_kpa, measured_kpa, visual)
        wall = np.asarray(wall_ns, dtype=np.int64).reshape(-1).tolist()
        per_row: list[list[Item]] = [[] for _ in wall]
        for topic in _ROW_ORDER:  # a row's messages in this order, topic by topic
            r = got[topic]
            msgs = r.messages
            if isinstance(msgs, np.ndarray):
                body, size = msgs.tobytes(), msgs.dtype.itemsize
                datas = [body[i : i + size] for i in range(0, len(body), size)]
            else:
                datas = msgs.render() if isinstance(msgs, Deferred) else msgs
            for row, data in zip(r.rows.tolist(), datas, strict=True):
                per_row[row].append((topic, data, wall[row], None))
        items: list[Item] = []
        offsets = [0]
        for one in per_row:
            items.extend(one)
            offsets.append(len(items))
        return items, offsets

    def messages(self, *batch: np.ndarray) -> dict[str, Encoded]:
        """The messages of :meth:`encode` (same arguments) by topic, each topic's in one
        piece (bulk writers: ``replay --predict-only`` hands them to
        :meth:`armctl.log.writer.LogWriter.write_message_groups`)."""
        samples, t_mono_ns, wall_ns, cmd_kpa, measured_kpa, visual = batch
        samples = np.asarray(samples, dtype=np.int64).reshape(-1)
        t_mono = np.asarray(t_mono_ns, dtype=np.int64).reshape(-1)
        wall = np.asarray(wall_ns, dtype=np.int64).reshape(-1)
        n = len(samples)
        kc = self.kinematics(cmd_kpa, compact=True)  # commands hold: each run once
        km = self.kinematics(measured_kpa, compact=True)
        shown = np.asarray(visual, dtype=bool).reshape(n)
        sparse = np.ones(n, dtype=bool) if self.every_sample else shown
        vrows = np.flatnonzero(shown & km.ok)
        vk = km.rows(vrows)
        vframes = self.frames(km, vk)
        tip_frames = vframes if sparse is shown else None  # the measured tips' rows too
        pts, bb_ok = self._backbone(km.lengths[vk], vframes)
        self.errors += int(np.count_nonzero(~bb_ok))
        vrows, vframes = vrows[bb_ok], vframes[bb_ok]
        if pts is not None:
            pts = pts[bb_ok]
        self.unknown += int(np.count_nonzero(~km.ok))
        self.errors += int(np.count_nonzero(~kc.ok)) + int(np.count_nonzero(~km.ok))
        self.clipped += int(np.count_nonzero(km.ok & km.noted))
        sec, nsec = np.divmod(wall, _BILLION)
        out = {
            lt.TOPIC_STATE: self._states(kc, km, samples, t_mono, sparse),
            lt.TOPIC_COMMANDED_TIP: self._tips(kc, sec, nsec, sparse),
            lt.TOPIC_TIP: self._tips(km, sec, nsec, sparse, tip_frames),
            TOPIC_EVENT: self._events(kc, km, samples, t_mono),
        }
        if len(vrows) and pts is not None:
            out["/tf"] = self._tf(vframes, vrows, sec[vrows], nsec[vrows])
            out["/prediction/backbone"] = self._scenes(
                pts, vrows, sec[vrows], nsec[vrows], samples[vrows]
            )
        else:
            out["/tf"] = out["/prediction/backbone"] = Encoded(np.zeros(0, np.int64), [])
        return out

    # one topic each ----------------------------------------------------------------
    def _states(
        self,
        kc: Kinematics,
        km: Kinematics,
        samples: np.ndarray,
        t_mono: np.ndarray,
        sparse: np.ndarray,
    ) -> Encoded:
        """The measured ArmState of every row and the commanded one of the ``sparse`` rows
        (commanded first where a row has both), rows in order."""
        rows_c = np.flatnonzero(sparse)
        n_c, n = len(rows_c), len(samples)
        # each message's place (per row: commanded, then measured); each source's messages
        # are filled field by field in order (zeroed padding), then put in their places as
        # whole records (bytes: padding included), every place once
        pos_m = np.arange(n, dtype=np.int64) + np.searchsorted(rows_c, np.arange(n), "right")
        pos_c = pos_m[rows_c] - 1
        a = np.empty(n_c + n, dtype=self.state_layout.dtype())
        whole = np.dtype(("V", a.dtype.itemsize))
        rows = np.empty(n_c + n, np.int64)
        rows[pos_c], rows[pos_m] = rows_c, np.arange(n)
        for k, source, at, pos in ((kc, "commanded", rows_c, pos_c), (km, "measured", ..., pos_m)):
            part = self.state_layout.empty(len(pos))
            ok, finite, noted = k.ok[at], k.finite[at], k.noted[at]
            ka = k.rows(at)  # their predictions' rows
            flags = np.where(noted & ok, lt.STATE_FLAGS["clipped"], 0)
            flags |= np.where(~finite, lt.STATE_FLAGS["pressure_unknown"], 0)
            flags |= np.where(finite & ~ok, lt.STATE_FLAGS["failed"], 0)
            bad = None if ok.all() else ~ok[:, None]
            cols: dict[str, Any] = {
                "sample": samples[at],
                "t_mono_ns": t_mono[at],
                "source": lt.SOURCE[source],
                "ok": ok,
                "flags": flags,
                "tip_mm": (k.tip[ka], MM_BITS),
                "kappa_per_mm": (k.kappa[ka], KAPPA_BITS),
                "phi_rad": (k.phi[ka], ANGLE_BITS),
                "theta_rad": (k.theta[ka], ANGLE_BITS),
                "length_mm": (k.length[ka], MM_BITS),
                "chamber_lengths_mm": (k.chamber_lengths[ka], MM_BITS),
                "end_mm": (k.ends[ka].reshape(len(ok), 3 * self.n_seg), MM_BITS),
            }
            for name, v in cols.items():
                if isinstance(v, tuple):  # a prediction: rounded to its step, NaN if none
                    v = quantized(*v) if bad is None else np.where(bad, np.nan, quantized(*v))
                part[name] = v
            a.view(whole)[pos] = part.view(whole)
        return Encoded(rows, a)

    def _tips(
        self, k: Kinematics, sec: np.ndarray, nsec: np.ndarray, sparse: np.ndarray,
        frames: np.ndarray | None = None,
    ) -> Encoded:  # fmt: skip
        """PoseInFrame of the ``sparse`` rows with a prediction: tip in metres, end
        orientation (``frames``: those rows' segment frames, when already built)."""
        rows = np.flatnonzero(k.ok & sparse)
        a = self.pose_layout.empty(len(rows))
        a["timestamp.sec"] = sec[rows]
        a["timestamp.nanosec"] = nsec[rows]
        kr = k.rows(rows)  # their predictions' rows
        pos = quantized(k.tip[kr] * fx.MM_TO_M, M_BITS)
        if frames is None:
            frames = self.frames(k, kr)
        quat = quantized(quaternions(frames[:, -1]), ANGLE_BITS)
        for c, name in enumerate("xyz"):
            a[f"pose.position.{name}"] = pos[:, c]
        for c, name in enumerate("xyzw"):
            a[f"pose.orientation.{name}"] = quat[:, c]
        return Encoded(rows, a)

    def _events(
        self, kc: Kinematics, km: Kinematics, samples: np.ndarray, t_mono: np.ndarray
    ) -> Encoded:
        """``/prediction/event`` where a source's text (its clip note, why it has no
        prediction, or none) differs from the row before (the last batch's last row)."""
        found: list[tuple[int, int, bytes]] = []  # (row, source order, message)
        for j, (k, source) in enumerate(((kc, "commanded"), (km, "measured"))):
            quiet = k.ok & ~k.noted
            last = self._said[source]
            # rows worth a look: the first, every row with text, and every change of quiet
            look = ~quiet
            look[0] = True
            look[1:] |= quiet[1:] != quiet[:-1]
            for r in np.flatnonzero(look).tolist():
                if quiet[r]:
                    text = None
                elif not k.finite[r]:
                    text = WHY_UNKNOWN
                elif not k.ok[r]:
                    text = WHY_FAILED
                else:
                    text = k.notes[r]
                if text == last:
                    continue
                last = text
                found.append((r, j, self._event(samples[r], t_mono[r], source, text)))
            self._said[source] = last
        found.sort(key=lambda f: (f[0], f[1]))
        return Encoded(np.array([f[0] for f in found], np.int64), [f[2] for f in found])

    @staticmethod
    def _event(sample: Any, t_mono: Any, source: str, text: str | None) -> bytes:
        state = (
            "ok" if text is None else "clipped" if text.startswith("clipped") else "unavailable"
        )
        return encode_message(
            {
                "t_mono_ns": int(t_mono),
                "event": "prediction",
                "sample": int(sample),
                "level": "info" if state == "ok" else "warning",
                "message": f"{source} prediction: " + (text or "ok"),
                "details": {"source": source, "state": state},
            }
        )

    def _tf(
        self, frames: np.ndarray, rows: np.ndarray, sec: np.ndarray, nsec: np.ndarray
    ) -> Encoded:
        """FrameTransforms base -> s1_end -> s2_end ... (metres) of the visual rows."""
        ns, m = self.n_seg, len(rows)
        rel = [frames[:, 0]] + [relative(frames[:, j - 1], frames[:, j]) for j in range(1, ns)]
        tr = np.round(np.stack([m_[:, :3, 3] for m_ in rel], axis=1) * fx.MM_TO_M, M_DECIMALS)
        rot = np.round(np.stack([quaternions(m_) for m_ in rel], axis=1), QUAT_DECIMALS)
        if self._tf_skeleton is None:
            mark = Skeleton.mark
            stamp = {"sec": mark("sec"), "nsec": mark("nsec")}
            names = self.frame_names
            msg = _tf_msg(
                stamp, ["base", *names[:-1]], names,
                [[mark(f"t{j}{c}") for c in "xyz"] for j in range(ns)],
                [[mark(f"q{j}{c}") for c in "xyzw"] for j in range(ns)],
            )  # fmt: skip
            slots = [f"t{j}{c}" for j in range(ns) for c in "xyz"]
            slots += [f"q{j}{c}" for j in range(ns) for c in "xyzw"]
            self._tf_skeleton = Skeleton(msg, ["sec", "nsec"], slots)
        ints = np.stack([sec, nsec], axis=1)
        floats = np.concatenate([tr.reshape(m, 3 * ns), rot.reshape(m, 4 * ns)], axis=1)
        return Encoded(rows, self._text(self._tf_skeleton, ints, floats))

    def _scenes(
        self, pts: np.ndarray, rows: np.ndarray, sec: np.ndarray, nsec: np.ndarray,
        samples: np.ndarray,
    ) -> Encoded:  # fmt: skip
        """SceneUpdate with the backbone line strip (metres, 1 um) of the visual rows."""
        if self._scene_skeleton is None:
            mark = Skeleton.mark
            scene = fx.scene_update_line_strip(0, [], metadata={"source": "measured"})
            entity = scene["entities"][0]
            entity["timestamp"] = {"sec": mark("sec"), "nsec": mark("nsec")}
            entity["metadata"].append({"key": "sample", "value": Skeleton.text("sample")})
            k = pts.shape[1]  # the arm's backbone points (fixed)
            entity["lines"][0]["points"] = [
                {c: mark(f"p{i}{c}") for c in "xyz"} for i in range(k)
            ]
            slots = [f"p{i}{c}" for i in range(k) for c in "xyz"]
            self._scene_skeleton = Skeleton(scene, ["sec", "nsec", "sample"], slots)
        ints = np.stack([sec, nsec, samples], axis=1)
        points = np.round(pts, BACKBONE_DECIMALS).reshape(len(rows), -1)
        return Encoded(rows, self._text(self._scene_skeleton, ints, points))

    def _text(self, sk: Skeleton, ints: np.ndarray, floats: np.ndarray) -> Any:
        """The messages of a skeleton (or, with ``defer_text``, what renders them)."""
        job = Deferred(sk, ints, floats)
        return job if self.defer_text else job.render()


_ROW_ORDER = (
    lt.TOPIC_STATE,
    lt.TOPIC_COMMANDED_TIP,
    lt.TOPIC_TIP,
    TOPIC_EVENT,
    "/tf",
    "/prediction/backbone",
)


# ---------------------------------------------------------------------- message builders
def _xyz(v: list[Any]) -> dict[str, Any]:
    return {"x": v[0], "y": v[1], "z": v[2]}


def _xyzw(v: list[Any]) -> dict[str, Any]:
    return {"x": v[0], "y": v[1], "z": v[2], "w": v[3]}


def _tf_msg(
    stamp: dict[str, Any], parents: list[str], children: list[str], tr: list[Any],
    rot: list[Any],
) -> dict[str, Any]:  # fmt: skip
    return {
        "transforms": [
            {
                "timestamp": stamp,
                "parent_frame_id": par,
                "child_frame_id": child,
                "translation": _xyz(t),
                "rotation": _xyzw(q),
            }
            for par, child, t, q in zip(parents, children, tr, rot, strict=True)
        ]
    }
