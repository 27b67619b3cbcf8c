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
    own, warnings = held_out(sf, [v for v in views if v.name in used])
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
        "not_held_out": own,
        "warnings": warnings,
    }


def held_out(sf: StereoFile, views: list[ViewPair]) -> tuple[list[str], list[str]]:
    """The checked views the calibration was made from (same pixels: the digests its
    ``views`` record), and the warnings to print: the error of a calibration on its own
    views is a fit residual, not the held-out error of Table I."""
    known = {v.sha256: v.view for v in sf.views if v.sha256}
    if not known:
        if not sf.views:
            return [], []
        return [], [
            "the stereo file records no view digests (written by an older armctl): cannot "
            "tell whether these views are held out; recalibrate to record them"
        ]
    own = [v.name for v in views if v.sha256 in known]
    if not own:
        return [], []
    names = ", ".join(own[:5]) + (f" and {len(own) - 5} more" if len(own) > 5 else "")
    return own, [
        f"{len(own)} of {len(views)} checked views are the calibration's own views, not held "
        f"out ({names}): this measures the fit, not the stereo-space error; check on views "
        "taken for the check and not used to calibrate"
    ]
