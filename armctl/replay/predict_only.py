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

    def batch(
        self, p: np.ndarray, samples: np.ndarray, visual: bool, points: bool = True
    ) -> dict[str, Any]:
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
                out["backbone_mm"] = pts
                if points:
                    for k, i in enumerate(idx):
                        bb[i] = _points(pts[k])
            out["backbone"] = bb
            out["backbone_idx"] = idx
            out["_vis"] = {int(i): k for k, i in enumerate(idx.tolist())}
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


def _points(pts_mm: np.ndarray) -> list[dict[str, float]]:
    """Backbone points in metres (Foxglove), rounded to 1 um."""
    pts = np.round(np.asarray(pts_mm, dtype=float).reshape(-1, 3) * 1e-3, 6).tolist()
    return [{"x": x, "y": y, "z": z} for x, y, z in pts]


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


_NEG0 = -(1 << 62)  # key of -0.0 in the micrometre string cache


class _UmReprs(dict):
    """repr of k/1e6 (a value rounded to 1 um, in metres) by integer k, computed once."""

    def __missing__(self, k: int) -> str:
        s = "-0.0" if k == _NEG0 else repr(k / 1e6)
        self[k] = s
        return s


def _quaternions(m: np.ndarray) -> np.ndarray:
    """:func:`armctl.log.foxglove.quaternion_from_matrix` for (n, >=3, >=3) matrices, with
    the same operations in the same order (bit-identical results). Returns (n, 4) x,y,z,w."""
    m00, m01, m02 = m[:, 0, 0], m[:, 0, 1], m[:, 0, 2]
    m10, m11, m12 = m[:, 1, 0], m[:, 1, 1], m[:, 1, 2]
    m20, m21, m22 = m[:, 2, 0], m[:, 2, 1], m[:, 2, 2]
    tr = m00 + m11 + m22
    out = np.empty((len(m), 4))
    c1 = tr > 0.0
    c2 = ~c1 & (m00 > m11) & (m00 > m22)
    c3 = ~c1 & ~c2 & (m11 > m22)
    c4 = ~(c1 | c2 | c3)
    with np.errstate(all="ignore"):
        if c1.any():
            i = c1
            s = np.sqrt(tr[i] + 1.0) * 2.0
            out[i, 3] = 0.25 * s
            out[i, 0] = (m21[i] - m12[i]) / s
            out[i, 1] = (m02[i] - m20[i]) / s
            out[i, 2] = (m10[i] - m01[i]) / s
        if c2.any():
            i = c2
            s = np.sqrt(1.0 + m00[i] - m11[i] - m22[i]) * 2.0
            out[i, 3] = (m21[i] - m12[i]) / s
            out[i, 0] = 0.25 * s
            out[i, 1] = (m01[i] + m10[i]) / s
            out[i, 2] = (m02[i] + m20[i]) / s
        if c3.any():
            i = c3
            s = np.sqrt(1.0 + m11[i] - m00[i] - m22[i]) * 2.0
            out[i, 3] = (m02[i] - m20[i]) / s
            out[i, 0] = (m01[i] + m10[i]) / s
            out[i, 1] = 0.25 * s
            out[i, 2] = (m12[i] + m21[i]) / s
        if c4.any():
            i = c4
            s = np.sqrt(1.0 + m22[i] - m00[i] - m11[i]) * 2.0
            out[i, 3] = (m10[i] - m01[i]) / s
            out[i, 0] = (m02[i] + m20[i]) / s
            out[i, 1] = (m12[i] + m21[i]) / s
            out[i, 2] = 0.25 * s
        x, y, z, w = out[:, 0], out[:, 1], out[:, 2], out[:, 3]
        n = np.sqrt(x * x + y * y + z * z + w * w)
        n = np.where(w < 0.0, -n, n)
        return out / n[:, None]


def _relative(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``armctl.log.foxglove._relative`` for (n, 4, 4) stacks (same operation order)."""
    r = np.zeros(a.shape)
    d = [b[:, i, 3] - a[:, i, 3] for i in range(3)]
    for i in range(3):
        for j in range(3):
            r[:, i, j] = a[:, 0, i] * b[:, 0, j] + a[:, 1, i] * b[:, 1, j] + a[:, 2, i] * b[:, 2, j]
        r[:, i, 3] = a[:, 0, i] * d[0] + a[:, 1, i] * d[1] + a[:, 2, i] * d[2]
    r[:, 3, 3] = 1.0
    return r


class _Encoder:
    """JSON text of the prediction messages for a batch, built from templates with one
    ``%`` per message (floats are formatted with repr, as the log writer's json encoder
    does, so the bytes are those of :func:`armctl.log.writer.encode_message` on the dicts
    the runner's builders make). Rows with a non-finite number use the dict path."""

    def __init__(self, pred: BatchPredictor) -> None:
        from armctl.log.writer import encode_message

        self.pred = pred
        self.enc = encode_message
        n_seg = pred.n_seg
        seg = (
            '{"kappa_per_mm":%r,"phi_rad":%r,"theta_rad":%r,"length_mm":%r,'
            '"chamber_lengths_mm":[%r,%r,%r],"end_mm":[%r,%r,%r]}'
        )
        self.state_t = '"tip_mm":[%r,%r,%r],"segments":[' + ",".join([seg] * n_seg) + '],"error":'
        self.unknown = (
            '"tip_mm":[null,null,null],"segments":[],"error":'
            + json.dumps("measured pressures unknown or prediction failed", ensure_ascii=False)
            + "}"
        )
        self.pose_t = (
            '"frame_id":"base","pose":{"position":{"x":%r,"y":%r,"z":%r},'
            '"orientation":{"x":%r,"y":%r,"z":%r,"w":%r}}}'
        )
        parents = ["base", *pred.frame_names[:-1]]
        parts = []
        for par, child in zip(parents, pred.frame_names, strict=True):
            parts.append(
                '{"timestamp":%s,"parent_frame_id":'
                + json.dumps(par, ensure_ascii=False).replace("%", "%%")
                + ',"child_frame_id":'
                + json.dumps(child, ensure_ascii=False).replace("%", "%%")
                + ',"translation":{"x":%r,"y":%r,"z":%r},"rotation":{"x":%r,"y":%r,"z":%r,"w":%r}}'
            )
        self.tf_t = '{"transforms":[' + ",".join(parts) + "]}"
        t_probe = 1_234_567_890_123_456_789
        scene = pred.fx.scene_update_line_strip(
            t_probe, [], metadata={"source": "measured", "sample": "SAMPLE_PROBE"}
        )
        text = encode_message(scene).decode("utf-8").replace("%", "%%")
        text = text.replace('{"sec":1234567890,"nsec":123456789}', '{"sec":%d,"nsec":%d}', 1)
        text = text.replace('"SAMPLE_PROBE"', '"%d"', 1)
        head, tail = text.split('"points":[]', 1)
        self.scene_head = head + '"points":['
        self.scene_tail = "]" + tail
        self.um = _UmReprs()
        self.pt_t: dict[int, str] = {}
        self.memo: dict[bytes, tuple[str | None, str | None]] = {}

    def batch(self, b: dict[str, Any], visual: bool) -> dict[str, list[Any]]:
        """Per row: state body (after ``"source":...,``), pose body (after the timestamp),
        and with ``visual`` the /tf float tuple and the backbone points text."""
        pred = self.pred
        n = len(b["ok"])
        nseg = pred.n_seg
        frames = b["frames"]
        tip = b["tip"]
        cols = [tip]
        for i in range(nseg):
            cols += [
                b["kappa"][:, i : i + 1],
                b["phi"][:, i : i + 1],
                b["theta"][:, i : i + 1],
                b["length"][:, i : i + 1],
                b["cl"][:, 3 * i : 3 * i + 3],
                frames[:, i, :3, 3],
            ]
        st = np.concatenate(cols, axis=1)
        pose = np.concatenate([tip * 1e-3, _quaternions(frames[:, -1])], axis=1)
        fin = np.isfinite(st).all(axis=1) & np.isfinite(pose).all(axis=1)
        ok = b["ok"].tolist()
        clipped = b["clipped"].tolist()
        states: list[str | None] = []
        poses: list[str | None] = []
        # repeated pressure rows (holds) are formatted once: same numbers, same text
        keys = [r.tobytes() for r in np.ascontiguousarray(b["p"])]
        memo = self.memo
        if len(memo) > 100_000:
            memo.clear()
        st_rows, pose_rows = st.tolist(), pose.tolist()
        for i in range(n):
            got = memo.get(keys[i])
            if got is None:
                got = self._row(b, i, st_rows[i], pose_rows[i], ok[i], fin[i], clipped[i])
                memo[keys[i]] = got
            states.append(got[0])
            poses.append(got[1])
        out: dict[str, list[Any]] = {"state": states, "pose": poses}
        return self._visual(b, out, frames, n) if visual else out

    def _row(
        self,
        b: dict[str, Any],
        i: int,
        row: list[float],
        prow: list[float],
        ok: bool,
        fin: bool,
        clipped: bool,
    ) -> tuple[str | None, str | None]:
        pred = self.pred
        pose = self.pose_t % tuple(prow) if fin else None
        if not ok:
            return self.unknown, pose
        if not fin:
            return None, None  # dict path
        err = "null"
        if clipped:
            p = b["p"][i]
            q = np.clip(p, pred.lo, pred.hi)
            err = json.dumps(
                "clipped to the calibrated range: "
                + ", ".join(f"{pred.names[c]} {p[c]:.2f} kPa" for c in np.flatnonzero(q != p)),
                ensure_ascii=False,
            )
        return self.state_t % tuple(row) + err + "}", pose

    def _visual(
        self, b: dict[str, Any], out: dict[str, list[Any]], frames: np.ndarray, n: int
    ) -> dict[str, list[Any]]:
        pred = self.pred
        nseg = pred.n_seg
        tfv = [frames[:, 0, :3, 3] * 1e-3, _quaternions(frames[:, 0])]
        for k in range(1, nseg):
            r = _relative(frames[:, k - 1], frames[:, k])
            tfv += [r[:, :3, 3] * 1e-3, _quaternions(r)]
        tfa = np.concatenate(tfv, axis=1)
        tfin = np.isfinite(tfa).all(axis=1).tolist()
        out["tf"] = [tuple(r) if tfin[i] else None for i, r in enumerate(tfa.tolist())]
        bbs: list[str | None] = [None] * n
        idx = b["backbone_idx"]
        bb = b.get("backbone_mm")
        if len(idx):
            x = bb.reshape(len(idx), -1) * 1e-3 * 1e6
            k = np.rint(x)
            bad = ~np.isfinite(k).all(axis=1)
            k = np.where(np.isfinite(k), k, 0.0)
            ki = k.astype(np.int64)
            ki[(k == 0) & np.signbit(k)] = _NEG0
            npts = ki.shape[1] // 3
            pt = self.pt_t.get(npts)
            if pt is None:
                pt = ",".join(['{"x":%s,"y":%s,"z":%s}'] * npts)
                self.pt_t[npts] = pt
            get = self.um.__getitem__
            for r, i in enumerate(idx.tolist()):
                bbs[i] = None if bad[r] else pt % tuple(map(get, ki[r].tolist()))
        out["backbone"] = bbs
        return out


def predict_only(
    src: str | Path,
    out: str | Path,
    arm: Any,
    *,
    source_sha256: str,
    batch: int = BATCH,
    visual_rate_hz: float | None = None,
    force: bool = False,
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
    w = LogWriter(out, force=force)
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

        cmd_idx = {int(s): i for i, s in enumerate(data.command.sample.tolist())}
        meas_idx = {int(s): i for i, s in enumerate(data.measured.sample.tolist())}
        cmd_t_mono = data.command.t_mono_ns.tolist()
        enc = _Encoder(pred)
        encode = enc.enc
        cache: dict[str, tuple[int, dict[str, Any], dict[str, list[Any]]]] = {}

        def batch_for(kind: str, row: int) -> tuple[int, dict[str, Any], dict[str, list[Any]]]:
            got = cache.get(kind)
            if got is None or not (got[0] <= row < got[0] + len(got[1]["ok"])):
                series = data.command if kind == "commanded" else data.measured
                start = (row // batch) * batch
                sl = slice(start, start + batch)
                vis = kind == "measured"
                b = pred.batch(series.values[sl], series.sample[sl], visual=vis, points=False)
                got = (start, b, enc.batch(b, vis))
                cache[kind] = got
            return got

        def slow_state(b: dict[str, Any], i: int, s: int, t_mono: int, source: str) -> bytes:
            return encode(pred.state(b, i, s, t_mono, source))

        n_written = 0
        pending: list[tuple[str, bytes, int, int | None]] = []
        push = pending.append

        def we(topic: str, data_b: bytes, t: int, pub: int | None = None) -> None:
            push((topic, data_b, t, pub))

        copy_topics = [tp for tp in topics if not tp.startswith(PREDICTION_PREFIXES)]
        head_c = '{"sample":%d,"t_mono_ns":%d,"source":"commanded",'
        head_m = '{"sample":%d,"t_mono_ns":%d,"source":"measured",'
        ts_t = '{"timestamp":{"sec":%d,"nsec":%d},'
        tf_t = enc.tf_t
        scene_head, scene_tail = enc.scene_head, enc.scene_tail
        billion = 1_000_000_000
        for m in log.iter_raw(copy_topics):
            if m.topic.startswith(PREDICTION_PREFIXES):
                continue
            if len(pending) >= 4096:
                w.write_encoded_many(pending)
                pending.clear()
            push((m.topic, m.data, m.log_time_ns, m.publish_time_ns))
            if m.topic != "/pressure/measured":
                continue
            try:
                s = _sample_of(m.data)
            except (ValueError, KeyError, TypeError, OverflowError):
                continue  # a damaged message: copied, not re-predicted
            wall = m.log_time_ns
            ci, mi = cmd_idx.get(s), meas_idx.get(s)
            if ci is None or mi is None:
                continue
            t_mono = int(cmd_t_mono[ci])
            cs, cb, ce = batch_for("commanded", ci)
            ms, mb, me = batch_for("measured", mi)
            i, j = ci - cs, mi - ms
            sec, nsec = divmod(wall, billion)
            # /prediction/state, commanded then measured
            for b, e, k, head, src_name in (
                (cb, ce, i, head_c, "commanded"),
                (mb, me, j, head_m, "measured"),
            ):
                body = e["state"][k]
                if not b["ok"][k]:
                    pred.unknown += 1
                elif b["clipped"][k]:
                    pred.clipped += 1
                if body is None:
                    if b["ok"][k] and b["clipped"][k]:
                        pred.clipped -= 1  # counted again by pred.state
                    data_b = slow_state(b, k, s, t_mono, src_name)
                else:
                    data_b = ((head % (s, t_mono)) + body).encode()
                we("/prediction/state", data_b, wall)
            ts = ts_t % (sec, nsec)
            body = ce["pose"][i]
            we(
                "/prediction/commanded/tip",
                (ts + body).encode() if body is not None else encode(pred.pose(cb, i, wall)),
                wall,
            )
            if mb["ok"][j]:
                body = me["pose"][j]
                we(
                    "/prediction/tip",
                    (ts + body).encode() if body is not None else encode(pred.pose(mb, j, wall)),
                    wall,
                )
                if j in mb["_vis"]:
                    tsv = f'{{"sec":{sec},"nsec":{nsec}}}'
                    tfv = me["tf"][j]
                    if tfv is None:
                        we("/tf", encode(pred.tf(mb, j, wall)), wall)
                    else:
                        vals: list[Any] = []
                        for q in range(pred.n_seg):
                            vals.append(tsv)
                            vals.extend(tfv[7 * q : 7 * q + 7])
                        we("/tf", (tf_t % tuple(vals)).encode(), wall)
                    pts = me["backbone"][j]
                    if pts is None:
                        scene = pred.fx.scene_update_line_strip(
                            wall, [], metadata={"source": "measured", "sample": str(s)}
                        )
                        r = mb["_vis"][j]
                        scene["entities"][0]["lines"][0]["points"] = _points(mb["backbone_mm"][r])
                        data_b = encode(scene)
                    else:
                        data_b = ((scene_head % (sec, nsec, s)) + pts + scene_tail).encode()
                    we("/prediction/backbone", data_b, wall)
            n_written += 1
        w.write_encoded_many(pending)
        pending.clear()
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
