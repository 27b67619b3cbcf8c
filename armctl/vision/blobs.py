"""Round-marker detection with sub-pixel centres, and the marker file that describes them.

A marker file (YAML, all optional)::

    diameter_mm: 6.0        # bead diameter
    color: dark             # dark | bright | [r, g, b] (0-255): the marker's colour
    threshold: 40           # grey levels between marker and local background
    min_area_px: 6
    max_area_px: 20000
    min_roundness: 0.75     # smallest minor/major axis ratio (two touching markers fail it)

Detection: the image (grey, or the distance to the marker colour for colour frames) is
compared with a heavily blurred copy (the local background, so vignetting and gradients do
not matter); connected regions past ``threshold`` of plausible area and roundness are blobs;
each centre is the contrast-weighted centroid over a window around the region (sub-pixel).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator

from armctl.yamlio import load_model


class MarkerFile(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    diameter_mm: float = Field(6.0, gt=0, le=100)
    color: str | tuple[int, int, int] = "dark"
    threshold: float = Field(40.0, gt=0, le=255)
    min_area_px: float = Field(6.0, ge=1)
    max_area_px: float = Field(20000.0, gt=1)
    min_roundness: float = Field(0.75, ge=0, le=1)

    @field_validator("color")
    @classmethod
    def _color(cls, v: str | tuple[int, int, int]) -> str | tuple[int, int, int]:
        if isinstance(v, str) and v not in ("dark", "bright"):
            raise ValueError("expected dark, bright or [r, g, b]")
        if not isinstance(v, str) and not all(0 <= c <= 255 for c in v):
            raise ValueError("colour components must be 0..255")
        return v


def load_marker_file(path: str | Path | None) -> MarkerFile:
    if path is None:
        return MarkerFile()
    return load_model(path, MarkerFile)


@dataclass
class Blobs:
    px: np.ndarray  # (n, 2) sub-pixel centres
    radius_px: np.ndarray  # (n,)


def _signal(img: np.ndarray, mf: MarkerFile) -> np.ndarray:
    """uint8 image where markers are brighter than their surroundings."""
    import cv2  # lazy: cv2 (~0.2 s), only when blobs are detected

    if img.ndim == 3 and not isinstance(mf.color, str):
        bgr = np.asarray(mf.color[::-1], dtype=np.float32)
        dist = np.linalg.norm(img.astype(np.float32) - bgr, axis=2)
        return (255.0 - np.minimum(dist, 255.0)).astype(np.uint8)  # near the colour: bright
    g = img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    if g.dtype != np.uint8:
        g = cv2.convertScaleAbs(g, alpha=255.0 / max(float(g.max()), 1.0))
    bright = mf.color == "bright" or (
        not isinstance(mf.color, str) and np.dot(mf.color, (0.299, 0.587, 0.114)) > 128
    )
    return g if bright else cv2.bitwise_not(g)


def _scale(width: int) -> int:
    """Candidates are searched at 1/f of the resolution (markers are >= ~10 px across)."""
    return 4 if width >= 1200 else 2 if width >= 600 else 1


def detect_blobs(img: np.ndarray, mf: MarkerFile = MarkerFile()) -> Blobs:
    """Round markers in one frame (any count, unordered).

    Candidates: regions above a coarse local background in a 1/f-scale copy (cheap); each
    is then measured at full resolution in a window around it: local background as a plane
    through the window's border, contrast-weighted centroid above a floor (sub-pixel),
    area and roundness (minor/major axis from the second moments) checked. A window with a
    second region in it (two markers touching or overlapping) is left out, not guessed."""
    import cv2  # lazy: cv2 (~0.2 s), only when blobs are detected

    g = _signal(img, mf)
    h, w = g.shape
    f = _scale(w)
    small = cv2.resize(g, (w // f, h // f), interpolation=cv2.INTER_AREA) if f > 1 else g
    sh, sw = small.shape
    k = max(1, 8 // f)
    coarse = cv2.resize(small, (max(sw // k, 1), max(sh // k, 1)), interpolation=cv2.INTER_AREA)
    bg = cv2.resize(cv2.medianBlur(coarse, 5), (sw, sh), interpolation=cv2.INTER_LINEAR)
    level = cv2.add(bg, np.full_like(bg, max(1, int(mf.threshold * 0.3))))
    mask = cv2.compare(small, level, cv2.CMP_GT)
    n, _, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    pts, rad = [], []
    pad = f + 3
    for i in range(1, n):
        x, y, bw, bh, _area = (int(v) for v in stats[i])
        x0, y0 = x * f - pad, y * f - pad
        x1, y1 = (x + bw) * f + pad, (y + bh) * f + pad
        if x0 < 0 or y0 < 0 or x1 > w or y1 > h:
            continue  # cut by the image edge: the centre would be biased
        found = _measure(g[y0:y1, x0:x1].astype(np.float32), x0, y0, mf)
        if found is not None:
            pts.append(found[:2])
            rad.append(found[2])
    return Blobs(np.array(pts, dtype=float).reshape(-1, 2), np.array(rad, dtype=float))


def _measure(
    patch: np.ndarray, x0: int, y0: int, mf: MarkerFile
) -> tuple[float, float, float] | None:
    """(x, y, radius) px of the one marker in a window, or None."""
    import cv2  # lazy: cv2 (~0.2 s), only when blobs are detected

    ph, pw = patch.shape
    yy, xx = np.mgrid[0:ph, 0:pw].astype(np.float32)
    ring = np.ones(patch.shape, dtype=bool)
    ring[2:-2, 2:-2] = False
    A = np.c_[np.ones(ring.sum()), xx[ring], yy[ring]]
    coef, *_ = np.linalg.lstsq(A, patch[ring], rcond=None)
    c = patch - (coef[0] + coef[1] * xx + coef[2] * yy)
    peak = float(c.max())
    if peak < mf.threshold:
        return None
    inside = (c > 0.5 * peak).astype(np.uint8)
    m, labels, st, _ = cv2.connectedComponentsWithStats(inside, connectivity=8)
    big = [j for j in range(1, m) if st[j, cv2.CC_STAT_AREA] >= mf.min_area_px]
    if len(big) != 1:
        return None  # nothing, or two markers in one window
    j = big[0]
    area = float(st[j, cv2.CC_STAT_AREA])
    if not (mf.min_area_px <= area <= mf.max_area_px):
        return None
    # weights above a floor: the background's noise does not pull the centre
    wgt = np.clip(c - 0.25 * peak, 0, None)
    tot = float(wgt.sum())
    cx, cy = float((wgt * xx).sum() / tot), float((wgt * yy).sum() / tot)
    dx, dy = xx - cx, yy - cy
    sxx, syy, sxy = (wgt * dx * dx).sum(), (wgt * dy * dy).sum(), (wgt * dx * dy).sum()
    ev = np.linalg.eigvalsh(np.array([[sxx, sxy], [sxy, syy]]))
    if ev[0] <= 0 or np.sqrt(ev[0] / ev[1]) < mf.min_roundness:
        return None  # not round: two markers overlapping, or a marker cut by something
    return cx + x0, cy + y0, float(np.sqrt(area / np.pi))
