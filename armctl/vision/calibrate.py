"""Stereo calibration from board views: OpenCV's estimates, then one joint refinement.

1. ChArUco corners in every view of each camera (:func:`armctl.vision.board.detect_board`).
2. ``cv2.calibrateCamera`` per camera (k1 k2 p1 p2; k3 fixed at 0 unless asked for), then
   ``cv2.stereoCalibrate`` with those intrinsics fixed for the pose of camera 1.
3. A bundle adjustment with ``scipy.optimize.least_squares``: both cameras' intrinsics and
   distortion, the pose of camera 1 and the board's pose in every view, minimising the
   reprojection error of every detected corner in both cameras (robust soft-L1 loss).
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from armctl.errors import InputError
from armctl.vision.board import BoardSpec, detect_board
from armctl.vision.stereo_file import CameraCal, StereoFile, ViewResult
from armctl.vision.triangulate import Stereo

MIN_CORNERS = 6


@dataclass
class Detection:
    ids: np.ndarray
    px: np.ndarray
    n_markers: int = 0

    @property
    def ok(self) -> bool:
        return len(self.ids) >= MIN_CORNERS


@dataclass
class ViewPair:
    name: str
    det: list[Detection]  # one per camera
    size: tuple[int, int] = (0, 0)
    extra: dict = field(default_factory=dict)
    sha256: str = ""  # of both images' pixels (view_digest): which views a calibration saw


def view_digest(imgs: Sequence[np.ndarray]) -> str:
    """SHA-256 of a view pair's decoded pixels (shape, type and bytes of each image): the
    same view read from PNG, TIFF or a log's frame files has the same digest."""
    h = hashlib.sha256()
    for im in imgs:
        a = np.ascontiguousarray(im)
        h.update(f"{a.shape}|{a.dtype.str}|".encode())
        h.update(memoryview(a).cast("B"))
    return h.hexdigest()


def detect_views(
    spec: BoardSpec, pairs: Sequence[tuple[str, Sequence[np.ndarray]]]
) -> list[ViewPair]:
    """Detect the board in each (name, [image cam0, image cam1])."""
    out = []
    for name, imgs in pairs:
        dets = [Detection(*detect_board(spec, im)) for im in imgs]
        h, w = imgs[0].shape[:2]
        out.append(ViewPair(name, dets, (w, h), sha256=view_digest(imgs)))
    return out


def _rt(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    import cv2  # lazy: cv2 (~0.2 s), only when images are processed

    R, _ = cv2.Rodrigues(np.asarray(x[:3], dtype=float))
    return R, np.asarray(x[3:6], dtype=float)


def _rvec(R: np.ndarray) -> np.ndarray:
    import cv2  # lazy: cv2 (~0.2 s), only when images are processed

    return cv2.Rodrigues(np.asarray(R, dtype=float))[0].ravel()


N_INTR = 8  # fx fy cx cy k1 k2 p1 p2 (k3 optional)


def _intr(K: np.ndarray, D: np.ndarray, n_dist: int) -> np.ndarray:
    d = np.zeros(n_dist)
    d[: min(n_dist, len(D))] = np.ravel(D)[:n_dist]
    return np.concatenate([[K[0, 0], K[1, 1], K[0, 2], K[1, 2]], d])


def _unintr(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    K = np.array([[p[0], 0, p[2]], [0, p[1], p[3]], [0, 0, 1.0]])
    D = np.zeros(5)
    D[: len(p) - 4] = p[4:]
    return K, D


def calibrate_stereo(
    spec: BoardSpec,
    views: list[ViewPair],
    *,
    names: Sequence[str] = ("cam0", "cam1"),
    serials: Sequence[str] = ("", ""),
    min_views: int = 4,
    fit_k3: bool = False,
    refine: bool = True,
) -> tuple[StereoFile, dict]:
    """The calibration (a :class:`StereoFile` without registration) and details (views seen
    by one camera only, the refined board poses). InputError if too few views show the board
    in both cameras or the image sizes differ."""
    import cv2  # lazy: cv2 (~0.2 s), only when images are processed

    sizes = {v.size for v in views}
    if len(sizes) > 1:
        raise InputError(f"calibration images have different sizes: {sorted(sizes)}")
    if not views:
        raise InputError("no calibration images")
    w, h = views[0].size
    obj = spec.corners_mm().astype(np.float32)
    both = [v for v in views if v.det[0].ok and v.det[1].ok and _common(v).size >= MIN_CORNERS]
    missing = [v.name for v in views if v not in both]
    if len(both) < min_views:
        seen_markers = sum(d.n_markers for v in views for d in v.det)
        hint = (
            f" (no image shows this board; {seen_markers} ArUco markers of its dictionary "
            "seen: does the board file match the images?)"
            if not any(d.ok for v in views for d in v.det)
            else ""
        )
        raise InputError(
            f"too few views with the board in both cameras: {len(both)} of {len(views)}, "
            f"need at least {min_views}{hint}"
        )
    flags = 0 if fit_k3 else cv2.CALIB_FIX_K3
    n_dist = 5 if fit_k3 else 4
    Ks, Ds = [], []
    for c in range(2):
        usable = [v for v in views if v.det[c].ok]
        op = [obj[v.det[c].ids] for v in usable]
        ip = [v.det[c].px.astype(np.float32) for v in usable]
        _, K, D, _, _ = cv2.calibrateCamera(op, ip, (w, h), None, None, flags=flags)
        Ks.append(K)
        Ds.append(D.ravel())
    op, ip0, ip1 = [], [], []
    for v in both:
        common = _common(v)
        op.append(obj[common])
        ip0.append(_px(v.det[0], common).astype(np.float32))
        ip1.append(_px(v.det[1], common).astype(np.float32))
    _, K0, D0, K1, D1, R, T, _, _ = cv2.stereoCalibrate(
        op, ip0, ip1, Ks[0], Ds[0], Ks[1], Ds[1], (w, h), flags=cv2.CALIB_FIX_INTRINSIC | flags
    )
    T = T.ravel()
    # board pose per view in camera 0 (from camera 0 if it saw the board, else via camera 1)
    used = [v for v in views if v.det[0].ok or v.det[1].ok]
    poses = []
    for v in used:
        c = 0 if v.det[0].ok else 1
        K, D = (K0, D0) if c == 0 else (K1, D1)
        _, rv, tv = cv2.solvePnP(obj[v.det[c].ids], v.det[c].px, K, D, flags=cv2.SOLVEPNP_ITERATIVE)
        Rb, tb = _rt(np.concatenate([rv.ravel(), tv.ravel()]))
        if c == 1:  # x1 = R x0 + T -> x0 = R^T (x1 - T)
            Rb, tb = R.T @ Rb, R.T @ (tb - T)
        poses.append(np.concatenate([_rvec(Rb), tb]))
    x0 = np.concatenate([_intr(K0, D0, n_dist), _intr(K1, D1, n_dist), _rvec(R), T, *poses])
    ni = 4 + n_dist

    def unpack(x: np.ndarray):
        i0, i1 = x[:ni], x[ni : 2 * ni]
        Rs, Ts = _rt(x[2 * ni : 2 * ni + 6])
        return i0, i1, Rs, Ts, x[2 * ni + 6 :].reshape(-1, 6)

    def residuals(x: np.ndarray, per_view: bool = False):
        i0, i1, Rs, Ts, pv = unpack(x)
        cams = [(_unintr(i0), np.eye(3), np.zeros(3)), (_unintr(i1), Rs, Ts)]
        out = []
        for v, p in zip(used, pv, strict=True):
            Rb, tb = _rt(p)
            row = []
            for c, ((K, D), Rc, Tc) in enumerate(cams):
                d = v.det[c]
                if not d.ok:
                    row.append(None)
                    continue
                pc = obj[d.ids] @ (Rc @ Rb).T + (Rc @ tb + Tc)
                uv, _ = cv2.projectPoints(pc.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, D)
                row.append((uv.reshape(-1, 2) - d.px).ravel())
            out.append(row)
        if per_view:
            return out
        return np.concatenate([r for row in out for r in row if r is not None])

    x = x0
    if refine:
        # lazy: scipy (~0.3 s), only for the bundle adjustment
        from scipy.optimize import least_squares

        sol = least_squares(
            residuals, x0, method="trf", loss="soft_l1", f_scale=1.0, x_scale="jac", max_nfev=200
        )
        x = sol.x
    i0, i1, Rs, Ts, _ = unpack(x)
    per = residuals(x, per_view=True)
    view_results = []
    sq = [[], []]
    for v, row in zip(used, per, strict=True):
        rms = []
        for c, r in enumerate(row):
            if r is None:
                rms.append(None)
            else:
                sq[c].append(r)
                rms.append(round(float(np.sqrt(np.mean(r.reshape(-1, 2) ** 2) * 2)), 4))
        view_results.append(
            ViewResult(
                view=v.name,
                rms_px=rms,
                corners=[len(v.det[0].ids), len(v.det[1].ids)],
                sha256=v.sha256 or None,
            )
        )
    cam_rms = [float(np.sqrt(np.mean(np.concatenate(s).reshape(-1, 2) ** 2) * 2)) for s in sq]
    allr = np.concatenate([np.concatenate(s) for s in sq]).reshape(-1, 2)
    cals = []
    for c, p in enumerate((i0, i1)):
        K, D = _unintr(p)
        cals.append(
            CameraCal(
                name=names[c],
                serial=serials[c],
                K=[float(v) for v in K.ravel()],
                D=[float(v) for v in D],
                rms_px=round(cam_rms[c], 4),
            )
        )
    return StereoFile(
        image_size=[int(w), int(h)],
        board=spec,
        cameras=cals,
        R=[float(v) for v in Rs.ravel()],
        T_mm=[float(v) for v in Ts],
        baseline_mm=float(np.linalg.norm(Ts)),
        rms_px=round(float(np.sqrt(np.mean(allr**2) * 2)), 4),
        views=view_results,
        views_without_board=[v.name for v in views if v not in used],
    ), {"missing_in_one": missing, "poses": unpack(x)[4], "used": [v.name for v in used]}


def _common(v: ViewPair) -> np.ndarray:
    return np.intersect1d(v.det[0].ids, v.det[1].ids)


def _px(d: Detection, ids: np.ndarray) -> np.ndarray:
    pos = {int(i): p for i, p in zip(d.ids, d.px, strict=True)}
    return np.array([pos[int(i)] for i in ids])


def register_arm(
    sf: StereoFile, view: ViewPair, board_in_arm: np.ndarray | None = None
) -> np.ndarray:
    """``arm_from_camera0`` from a registration view: the board's pose there, composed with
    where the board sits in the arm's base frame (4x4, default identity: the board frame IS
    the arm frame)."""
    st = Stereo.from_file(sf)
    obj = sf.board.corners_mm() if sf.board else None
    common = _common(view)
    if obj is None or common.size < MIN_CORNERS:
        raise InputError(
            f"the registration view {view.name} does not show the board in both cameras"
        )
    X = st.triangulate(_px(view.det[0], common), _px(view.det[1], common))[0]
    # rigid fit board -> camera 0 (Kabsch)
    A = obj[common]
    ca, cb = A.mean(0), X.mean(0)
    U, _, Vt = np.linalg.svd((A - ca).T @ (X - cb))
    S = np.diag([1, 1, np.sign(np.linalg.det(Vt.T @ U.T))])
    Rb = Vt.T @ S @ U.T
    tb = cb - Rb @ ca
    cam_from_board = np.eye(4)
    cam_from_board[:3, :3], cam_from_board[:3, 3] = Rb, tb
    arm_from_board = np.eye(4) if board_in_arm is None else np.asarray(board_in_arm, float)
    return arm_from_board @ np.linalg.inv(cam_from_board)
