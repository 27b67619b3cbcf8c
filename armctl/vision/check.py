"""Stereo-space error in the form of the paper's Table I.

The board corners of held-out views are triangulated with the calibration; every distance
between two corners of one view is compared with the board's truth. Mean, SD, max and min of
the absolute errors (mm), over all corner pairs of all views.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from armctl.errors import InputError
from armctl.vision.calibrate import MIN_CORNERS, ViewPair, _common, _px
from armctl.vision.stereo_file import StereoFile
from armctl.vision.triangulate import Stereo

#: the paper's Table I (ProAnalyst), mm
PAPER_TABLE_I = {"mean_mm": 0.6381, "sd_mm": 0.2484, "max_mm": 1.1573, "min_mm": 0.2891}


def stereo_check(sf: StereoFile, views: list[ViewPair]) -> dict[str, Any]:
    if sf.board is None:
        raise InputError("the stereo file names no board", field="board")
    st = Stereo.from_file(sf)
    obj = sf.board.corners_mm()
    errs: list[np.ndarray] = []
    used, skipped = [], []
    for v in views:
        ids = _common(v)
        if ids.size < MIN_CORNERS:
            skipped.append(v.name)
            continue
        X, _ = st.triangulate(_px(v.det[0], ids), _px(v.det[1], ids))
        iu = np.triu_indices(len(ids), 1)
        d_meas = np.linalg.norm(X[:, None] - X[None], axis=2)[iu]
        d_true = np.linalg.norm(obj[ids][:, None] - obj[ids][None], axis=2)[iu]
        errs.append(np.abs(d_meas - d_true))
        used.append(v.name)
    if not errs:
        raise InputError(f"no view shows the board in both cameras ({len(views)} views)")
    e = np.concatenate(errs)
    return {
        "ok": True,
        "mean_mm": float(e.mean()),
        "sd_mm": float(e.std(ddof=1)) if len(e) > 1 else 0.0,
        "max_mm": float(e.max()),
        "min_mm": float(e.min()),
        "n_pairs": int(len(e)),
        "n_views": len(used),
        "views_without_board": skipped,
        "paper_table_i": PAPER_TABLE_I,
    }
