"""Markers from stereo frames: match, triangulate, name (order along the arm, continuity).

:class:`MarkerTracker` turns one frame pair into named marker positions in the arm's base
frame. :func:`track_log` does it for every frame pair of a run (``/camera/<name>/frame``
paired by ``/camera/trigger``) and writes ``/markers/measured`` as the fake tracker and
``import-markers`` do (``armctl/msg/Markers`` CDR records, :func:`armctl.log.topics.markers`),
with each marker's reprojection residual (px); markers not found are NaN (not seen), never
invented.
"""

from __future__ import annotations

import base64
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from armctl.analysis.logdata import load_run, recorded_arm
from armctl.analysis.markers import replace_markers
from armctl.cameras.frame_messages import FrameInfo, read_frames
from armctl.digest import sha256_file
from armctl.errors import InputError
from armctl.log.cdr import Layout
from armctl.log.topics import markers
from armctl.log.writer import encode_message
from armctl.outputs import check_new_log
from armctl.vision.blobs import MarkerFile, detect_blobs, load_marker_file
from armctl.vision.scene import SCENE_TOPIC, annotations, marker_scene
from armctl.vision.stereo_file import load_stereo
from armctl.vision.triangulate import Stereo


def default_names(n_segments: int = 2) -> list[str]:
    """base, s1_end, ..., tip: the order along the arm from its fixed base."""
    return ["base"] + [f"s{i + 1}_end" for i in range(n_segments - 1)] + ["tip"]


@dataclass
class TrackResult:
    names: list[str]
    position_mm: np.ndarray  # (n_names, 3), NaN = not seen
    residual_px: np.ndarray  # (n_names,), NaN = not seen
    blobs_px: list[np.ndarray]  # per camera, every blob found
    matched_px: list[np.ndarray] = field(default_factory=list)  # per camera, per name (NaN)


@dataclass
class MarkerTracker:
    stereo: Stereo
    markers: MarkerFile = field(default_factory=MarkerFile)
    names: list[str] = field(default_factory=default_names)
    max_epipolar_px: float = 2.0
    max_residual_px: float = 1.5
    gate_mm: float = 25.0  # furthest a marker may move between two frames
    base_mm: tuple[float, float, float] = (0.0, 0.0, 0.0)
    #: farthest each marker can be from the base (mm, per name; None: unknown). A marker
    #: seen farther than every other marker can reach is named by that alone.
    reach_mm: list[float] | None = None
    _last: np.ndarray | None = None

    def reset(self) -> None:
        self._last = None

    def process(self, img0: np.ndarray, img1: np.ndarray) -> TrackResult:
        b0, b1 = detect_blobs(img0, self.markers), detect_blobs(img1, self.markers)
        return self.from_blobs(b0.px, b1.px)

    def from_blobs(self, px0: np.ndarray, px1: np.ndarray) -> TrackResult:
        n = len(self.names)
        pos = np.full((n, 3), np.nan)
        res = np.full(n, np.nan)
        mpx = [np.full((n, 2), np.nan), np.full((n, 2), np.nan)]
        i0, i1 = self._match(px0, px1)
        if len(i0):
            X, r = self.stereo.triangulate(px0[i0], px1[i1])
            ok = (r <= self.max_residual_px) & (X[:, 2] > 0)
            X, r, i0, i1 = X[ok], r[ok], i0[ok], i1[ok]
            P = self.stereo.to_arm(X)
            slots = self._name(P)
            for k, s in enumerate(slots):
                if s >= 0:
                    pos[s], res[s] = P[k], r[k]
                    mpx[0][s], mpx[1][s] = px0[i0[k]], px1[i1[k]]
        seen = np.isfinite(pos).all(axis=1)
        if seen.any():
            last = self._last if self._last is not None else np.full((n, 3), np.nan)
            last[seen] = pos[seen]
            self._last = last
        return TrackResult(self.names, pos, res, [px0, px1], mpx)

    def _match(self, px0: np.ndarray, px1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Mutually best pairs under the epipolar limit; an ambiguous blob (a second
        candidate nearly as close to its line) is left out rather than guessed."""
        if len(px0) == 0 or len(px1) == 0:
            return np.zeros(0, dtype=int), np.zeros(0, dtype=int)
        d = self.stereo.epipolar_px(px0, px1)
        out0, out1 = [], []
        for a in range(len(px0)):
            b = int(np.argmin(d[a]))
            if d[a, b] > self.max_epipolar_px or int(np.argmin(d[:, b])) != a:
                continue
            row = np.sort(d[a])
            col = np.sort(d[:, b])
            if (len(row) > 1 and row[1] < self.max_epipolar_px) or (
                len(col) > 1 and col[1] < self.max_epipolar_px
            ):
                continue  # two candidates on the same line: cannot tell
            out0.append(a)
            out1.append(b)
        return np.array(out0, dtype=int), np.array(out1, dtype=int)

    def _name(self, P: np.ndarray) -> list[int]:
        """The name slot of each point (-1: unnamed). Every marker seen: by distance from
        the base (the order along the arm). Some missing: the nearest previous position of
        each name within the gate (one-to-one; the base never moves), so a marker is never
        named by a guess; without a history only the base can be named."""
        # lazy: scipy (~0.3 s), only when markers are named
        from scipy.optimize import linear_sum_assignment

        n = len(self.names)
        slots = [-1] * len(P)
        if len(P) == 0:
            return slots
        base = np.asarray(self.base_mm, dtype=float)
        dist = np.linalg.norm(P - base, axis=1)
        if len(P) == n:
            order = np.argsort(dist)
            if dist[order[0]] <= self.gate_mm:
                for s, k in enumerate(order):
                    slots[int(k)] = s
                return slots
        near = int(np.argmin(dist))
        rest = [k for k in range(len(P)) if not (k == near and dist[k] <= self.gate_mm)]
        if len(rest) == n - 1 and len(P) < n:  # only the base is hidden (e.g. behind s1_end)
            for s, k in enumerate(sorted(rest, key=lambda k: dist[k])):
                slots[k] = s + 1
            return slots
        if self.reach_mm is not None and n > 2:
            far = [k for k in rest if dist[k] > self.reach_mm[-2]]
            if len(far) == 1:  # only the tip reaches that far
                slots[far[0]] = n - 1
        ref = self._last.copy() if self._last is not None else np.full((n, 3), np.nan)
        ref[0] = base
        taken = {s for s in slots if s >= 0}
        ref[list(taken)] = np.nan
        free = [k for k in range(len(P)) if slots[k] < 0]
        known = np.isfinite(ref).all(axis=1)
        cost = np.linalg.norm(P[free][:, None, :] - ref[None, :, :], axis=2)
        cost[:, ~known] = 1e6
        rows, cols = linear_sum_assignment(cost)
        for r_, c_ in zip(rows, cols, strict=True):
            if cost[r_, c_] <= self.gate_mm:
                slots[free[r_]] = int(c_)
        return slots


def arm_reach_mm(arm: Any, margin: float = 1.1) -> list[float]:
    """Per marker (base, segment ends, tip): the farthest it can be from the base, from the
    arm's rest geometry stretched by each segment's largest elongation (plus a margin)."""
    lo, hi = arm.pressure_range_kpa()
    rest_p = np.clip(np.zeros(arm.n_chambers), lo, hi)
    rest = np.asarray(arm.lengths_from_pressures(rest_p), dtype=float).reshape(-1, 3)
    top = np.asarray(arm.lengths_from_pressures(np.asarray(hi, float)), dtype=float).reshape(-1, 3)
    frames = np.asarray(arm.forward_pressures(rest_p).frames, dtype=float)
    ends = np.vstack([np.zeros(3), frames[:, :3, 3]])
    steps = np.linalg.norm(np.diff(ends, axis=0), axis=1) * top.max(axis=1) / rest.mean(axis=1)
    return [0.0, *(np.cumsum(steps) * margin + 5.0).tolist()]


def markers_record(layout: Layout, sample: int, t_mono_ns: int, r: TrackResult) -> bytes:
    """One ``armctl/msg/Markers`` message of ``layout`` (:func:`armctl.log.topics.markers`
    of ``r.names``); a marker not seen is NaN in ``position_mm`` and ``residual_px``."""
    p = np.array(r.position_mm, dtype=float).reshape(-1, 3)
    seen = np.isfinite(p).all(axis=1)
    p[~seen] = np.nan
    res = np.where(seen, np.asarray(r.residual_px, dtype=float), np.nan)
    return layout.pack(
        sample=int(sample), t_mono_ns=int(t_mono_ns), position_mm=p.reshape(-1), residual_px=res
    )


# ----------------------------------------------------------------------------- logs


@dataclass
class FramePair:
    trigger_id: int
    sample: int
    t_mono_ns: int
    label: str
    files: list[Path | None]  # per camera (None: no frame or no file)


@dataclass
class LogFrames:
    cameras: list[str]
    serials: list[str]
    sizes: list[tuple[int, int]]
    pairs: list[FramePair]
    missing: list[str]  # frame files named in the log but not on disk


def log_frames(log: Any, cameras: list[str] | None = None) -> LogFrames:
    """The frame pairs of a run (``/camera/trigger`` -> ``/camera/<name>/frame`` files)."""
    topics = log.topics()
    names = sorted(
        t.split("/")[2] for t in topics if t.startswith("/camera/") and t.endswith("/frame")
    )
    if cameras is not None:
        absent = [c for c in cameras if c not in names]
        if absent:
            raise InputError(
                f"the log has no frames of camera {', '.join(absent)} (it has: "
                f"{', '.join(names) or 'none'})",
                file=str(log.path),
            )
        names = list(cameras)
    if len(names) < 2:
        raise InputError(
            f"the log has frames of {len(names)} camera(s), a stereo pair needs 2 "
            "(was the run made with --cameras?)",
            file=str(log.path),
        )
    names = names[:2]
    serials = [topics[f"/camera/{n}/frame"].metadata.get("serial", "") for n in names]
    base = Path(log.path).parent
    frames: dict[str, dict[int, FrameInfo]] = {n: {} for n in names}
    sizes: list[tuple[int, int]] = [(0, 0), (0, 0)]
    for i, n in enumerate(names):
        for info in read_frames(log, n):
            frames[n][info.frame_index] = info
            sizes[i] = (info.width, info.height)
    pairs: list[FramePair] = []
    missing: list[str] = []
    for _, _, trig in log.iter_messages(["/camera/trigger"]):
        files: list[Path | None] = []
        for n in names:
            fr = next((f for f in trig.get("frames", []) if f.get("camera") == n), None)
            got = (
                frames[n].get(fr["frame_index"])
                if fr and fr.get("frame_index") is not None
                else None
            )
            if got is None or not got.file:
                files.append(None)
                continue
            path = base / got.file
            if not path.is_file():
                missing.append(str(path))
                files.append(None)
                continue
            files.append(path)
        pairs.append(
            FramePair(
                int(trig.get("trigger_id", len(pairs))),
                int(trig.get("sample", 0)),
                int(trig.get("t_mark_mono_ns", 0)),
                str(trig.get("label", "")),
                files,
            )
        )
    return LogFrames(names, serials, sizes, pairs, missing)


def read_image(path: Path) -> np.ndarray | None:
    import cv2  # lazy: cv2 (~0.2 s), only when images are read

    return cv2.imread(str(path), cv2.IMREAD_UNCHANGED)


def detect_pair(files: list[Path | None], mf: MarkerFile) -> tuple[np.ndarray, np.ndarray] | str:
    """Blob centres of a frame pair read from its files, or "incomplete" / "unreadable"."""
    if any(f is None for f in files):
        return "incomplete"
    imgs = [read_image(f) for f in files if f is not None]
    if any(i is None for i in imgs):
        return "unreadable"
    return detect_blobs(imgs[0], mf).px, detect_blobs(imgs[1], mf).px


def check_cameras(sf: Any, lf: LogFrames, stereo_path: str) -> None:
    """InputError if the stereo file was made for other cameras or another image size."""
    want = [c.serial for c in sf.cameras]
    if all(want) and all(lf.serials) and want != lf.serials:
        raise InputError(
            f"made for cameras {', '.join(want)}, but the log's cameras are "
            f"{', '.join(lf.serials)} (calibrate this pair)",
            file=stereo_path,
            field="cameras",
        )
    for s in lf.sizes:
        if s != (0, 0) and list(s) != list(sf.image_size):
            raise InputError(
                f"made for {sf.image_size[0]}x{sf.image_size[1]} images, the log's frames are "
                f"{s[0]}x{s[1]}",
                file=stereo_path,
                field="image_size",
            )


def track_log(
    log_path: str | Path,
    stereo_path: str | Path,
    out: str | Path,
    *,
    marker_file: str | Path | None = None,
    names: list[str] | None = None,
    force: bool = False,
    progress: Callable[[int, int], None] | None = None,
) -> dict[str, Any]:
    """``armctl track``: write ``out`` = the log with ``/markers/measured`` from its frames
    (an existing ``out`` only with ``force``; InputError before any work otherwise).
    ``progress(done, total)`` is called after each frame pair."""
    src, dst = check_new_log(out, log_path, "-o", force=force)
    sf = load_stereo(stereo_path)
    mf = load_marker_file(marker_file)
    data, log = load_run(src, want_state=False, want_markers=False, want_measured=False)
    cams = [c.name for c in sf.cameras]
    try:
        lf = log_frames(log, cams)
    except InputError:
        lf = log_frames(log)  # other names: the serial check below decides
    check_cameras(sf, lf, str(stereo_path))
    n_seg = max(1, data.command.values.shape[1] // 3) if len(data.command) else 2
    tracker = MarkerTracker(Stereo.from_file(sf), mf, names or default_names(n_seg))
    arm = _log_arm(log)
    if arm is not None and arm.n_segments + 1 == len(tracker.names):
        tracker.reach_mm = arm_reach_mm(arm)
    cmd = data.command
    wall_offset = int(np.median(cmd.log_time_ns - cmd.t_mono_ns)) if len(cmd) else 0
    msgs: list[tuple[int, bytes]] = []
    layout = markers(tracker.names, "stereo")
    scale = _preview_scale(log, lf)
    notes: dict[str, tuple[str, list[tuple[int, bytes]]]] = {
        f"/camera/{n}/annotations": ("foxglove.ImageAnnotations", []) for n in lf.cameras
    }
    notes[SCENE_TOPIC] = ("foxglove.SceneUpdate", [])
    counts = {"pairs": len(lf.pairs), "tracked": 0, "incomplete_pairs": 0, "unreadable": 0}
    seen = dict.fromkeys(tracker.names, 0)
    res_all: list[float] = []
    none = np.zeros((0, 2))
    with ThreadPoolExecutor(2) as pool:  # reading and detection in parallel, naming in order
        detected = pool.map(lambda fp: detect_pair(fp.files, mf), lf.pairs)
        for fp, det in zip(lf.pairs, detected, strict=True):
            if isinstance(det, str):  # "incomplete" or "unreadable"
                counts[det if det == "unreadable" else "incomplete_pairs"] += 1
                r = tracker.from_blobs(none, none)
            else:
                r = tracker.from_blobs(*det)
                counts["tracked"] += 1
            for n, p, rr in zip(r.names, r.position_mm, r.residual_px, strict=True):
                if np.isfinite(p).all():
                    seen[n] += 1
                    res_all.append(float(rr))
            wall = fp.t_mono_ns + wall_offset
            msgs.append((wall, markers_record(layout, fp.sample, fp.t_mono_ns, r)))
            notes[SCENE_TOPIC][1].append((wall, encode_message(marker_scene(r, wall))))
            for i, n in enumerate(lf.cameras):
                ann = annotations(r, i, wall, scale[i])
                notes[f"/camera/{n}/annotations"][1].append((wall, encode_message(ann)))
            if progress is not None:
                progress(len(msgs), counts["pairs"])
    replaced = replace_markers(
        log,
        data,
        dst,
        msgs,
        layout,
        tracker_meta={
            "tracker": "stereo",
            "stereo": Path(stereo_path).name,
            "markers": ",".join(tracker.names),
        },
        attachments=[
            ("stereo/" + Path(stereo_path).name, Path(stereo_path).read_bytes(), "application/yaml")
        ],
        record=(
            "track",
            {
                "source_path": str(src.resolve()),
                "source_sha256": sha256_file(src),
                "stereo": str(Path(stereo_path).resolve()),
                "pairs": str(counts["pairs"]),
                "missing_files": str(len(lf.missing)),
            },
        ),
        what="track",
        extra=notes,
        force=force,
    )
    return {
        "ok": True,
        "log": str(src),
        "out": str(dst),
        "stereo": str(stereo_path),
        "cameras": lf.cameras,
        **counts,
        "missing_files": len(lf.missing),
        "missing": lf.missing[:20],
        "seen": seen,
        "not_seen": {n: counts["pairs"] - v for n, v in seen.items()},
        "residual_px_mean": float(np.mean(res_all)) if res_all else None,
        "replaced_marker_messages": replaced,
    }


def _log_arm(log: Any) -> Any:
    """The arm the run used (its ``arm/`` attachment), else the built-in one; None if
    neither can be read."""
    try:
        return recorded_arm(log)
    except Exception:  # noqa: BLE001 - naming then works without the reach rule
        return None


def _preview_scale(log: Any, lf: LogFrames) -> list[float]:
    """Per camera: preview width / frame width (annotations are drawn over the previews,
    the only images in the log); 1 without previews."""
    import cv2  # lazy: cv2 (~0.2 s), only when images are read

    out = []
    for n, (w, _) in zip(lf.cameras, lf.sizes, strict=True):
        s = 1.0
        for _, _, obj in log.iter_messages([f"/camera/{n}/preview"]):
            buf = np.frombuffer(base64.b64decode(obj.get("data", "")), dtype=np.uint8)
            img = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED) if buf.size else None
            if img is not None and w:
                s = img.shape[1] / w
            break
        out.append(s)
    return out
