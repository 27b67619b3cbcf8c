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
    from armctl.yamlio import load_model

    return load_model(path, MarkerFile)


@dataclass
class Blobs:
    px: np.ndarray  # (n, 2) sub-pixel centres
    radius_px: np.ndarray  # (n,)


def _signal(img: np.ndarray, mf: MarkerFile) -> np.ndarray:
    """float32 image where markers are brighter than their surroundings."""
    import cv2

    if img.ndim == 3 and not isinstance(mf.color, str):
        bgr = np.asarray(mf.color[::-1], dtype=np.float32)
        dist = np.linalg.norm(img.astype(np.float32) - bgr, axis=2)
        return 255.0 - np.minimum(dist, 255.0)  # near the colour -> bright
    g = img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    if g.dtype != np.uint8:
        g = cv2.convertScaleAbs(g, alpha=255.0 / max(float(g.max()), 1.0))
    bright = mf.color == "bright" or (
        not isinstance(mf.color, str) and np.dot(mf.color, (0.299, 0.587, 0.114)) > 128
    )
    return g.astype(np.float32) if bright else 255.0 - g.astype(np.float32)


def detect_blobs(img: np.ndarray, mf: MarkerFile = MarkerFile()) -> Blobs:
    """Round markers in one frame (any count, unordered)."""
    import cv2

    s = _signal(img, mf)
    h, w = s.shape
    # candidates: above a coarse local background (1/8 scale median, back up)
    small = cv2.resize(s, (max(w // 8, 1), max(h // 8, 1)), interpolation=cv2.INTER_AREA)
    small = cv2.medianBlur(np.clip(small, 0, 255).astype(np.uint8), 5).astype(np.float32)
    bg = cv2.resize(small, (w, h), interpolation=cv2.INTER_LINEAR)
    mask = cv2.compare(s, bg + np.float32(mf.threshold * 0.5), cv2.CMP_GT)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    pts, rad = [], []
    for i in range(1, n):
        x, y, bw, bh, area = (int(v) for v in stats[i])
        if not (mf.min_area_px <= area <= mf.max_area_px):
            continue
        if bw > 3 * bh or bh > 3 * bw:
            continue
        if area < 0.5 * np.pi * (max(bw, bh) / 2) ** 2:
            continue
        pad = 3
        x0, y0, x1, y1 = x - pad, y - pad, x + bw + pad, y + bh + pad
        if x0 < 0 or y0 < 0 or x1 > w or y1 > h:
            continue  # cut by the image edge: the centre would be biased
        own = labels[y0:y1, x0:x1]
        if np.any((own != i) & (own != 0)):
            continue  # another blob touches the window
        patch = s[y0:y1, x0:x1]
        # the local background: a plane through the window's border ring
        yy, xx = np.mgrid[y0:y1, x0:x1].astype(np.float32)
        ring = np.ones(patch.shape, dtype=bool)
        ring[2:-2, 2:-2] = False
        A = np.c_[np.ones(ring.sum()), xx[ring], yy[ring]]
        coef, *_ = np.linalg.lstsq(A, patch[ring], rcond=None)
        c = patch - (coef[0] + coef[1] * xx + coef[2] * yy)
        peak = float(c.max())
        if peak < mf.threshold:
            continue
        # weights above a floor: the background's noise does not pull the centre
        wgt = np.clip(c - 0.25 * peak, 0, None)
        tot = float(wgt.sum())
        cx, cy = float((wgt * xx).sum() / tot), float((wgt * yy).sum() / tot)
        dx, dy = xx - cx, yy - cy
        cov = np.array(
            [[(wgt * dx * dx).sum(), (wgt * dx * dy).sum()], [0.0, (wgt * dy * dy).sum()]]
        )
        cov[1, 0] = cov[0, 1]
        ev = np.linalg.eigvalsh(cov)
        if ev[0] <= 0 or np.sqrt(ev[0] / ev[1]) < mf.min_roundness:
            continue  # not round: two markers overlapping, or a marker cut by something
        pts.append((cx, cy))
        rad.append(float(np.sqrt(np.count_nonzero(c > 0.5 * peak) / np.pi)))
    return Blobs(np.array(pts, dtype=float).reshape(-1, 2), np.array(rad, dtype=float))
