"""The model's terms beyond the paper's PCC (all optional in the arm file; docs/model.md).

* **Ballooning**, per segment: an effective chamber offset d(p), a monotone PCHIP table
  against the segment's highest chamber pressure p = max_j p_j. The chambers' lengths fix
  d * u (u = theta (cos phi, sin phi), the arc coordinates of :mod:`armctl.model.kinematics`),
  so the segment bends by u = u_0 d / d(p), with u_0 the arc coordinates at the nominal d.
  Optionally (``length_loss``, a second monotone table on the same knots) the swelling also
  costs the segment a fraction lambda(p) of its mean elongation: every chamber of the segment
  is shortened by lambda(p) (L_0 - L_rest), so L = L_rest + (1 - lambda(p)) (L_0 - L_rest)
  and u is unchanged (a common change of the three lengths does not bend).
* **Marker offsets**: the position of each segment-end marker in its segment-end frame (after
  the dead section); the last segment's is the tip point the model predicts.
* **Gravity sag** (arm-wide): each marker point moves along a unit direction g (base frame) by
  c r^2, r = |x - (x . g) g| its distance from the base's axis along g.

An arm without any of them never enters this module's code paths (``ModelTerms.active`` is
False), so it predicts exactly as the paper's model.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from armctl.model.calibration import Curve, CurveBank


def _bank(curve: Curve, cache: dict | None, kind: str = "balloon") -> CurveBank:
    if cache is None:
        return CurveBank([curve], [0], False)
    key = (kind, curve.x.tobytes(), curve.y.tobytes())
    bank = cache.get(key)
    if bank is None:
        bank = cache[key] = CurveBank([curve], [0], False)
    return bank


class ModelTerms:
    """The extra terms of one arm, ready for the vectorized kernels."""

    def __init__(self, spec: Any, cache: dict | None = None) -> None:
        """``cache``: see :class:`armctl.model.calibration.ArmCalibration`."""
        segs = spec.segments
        self.n_segments = len(segs)
        self.balloon_segments = [k for k, s in enumerate(segs) if s.ballooning is not None]
        self.balloon_curves = [
            Curve(segs[k].ballooning.pressure_kpa, segs[k].ballooning.offset_mm)
            for k in self.balloon_segments
        ]
        # one bank per segment, evaluated on 1-D arrays of p_max (contiguous, fast)
        self.balloon_banks = [_bank(c, cache) for c in self.balloon_curves]
        self.offset0 = np.array([float(s.chamber_offset_mm) for s in segs])
        # the ballooning's length loss lambda(p_max), per segment that has one
        self.loss_segments = [
            k for k in self.balloon_segments if segs[k].ballooning.length_loss is not None
        ]
        self.loss_curves = [
            Curve(segs[k].ballooning.pressure_kpa, segs[k].ballooning.length_loss)
            for k in self.loss_segments
        ]
        self.loss_banks = [_bank(c, cache, "loss") for c in self.loss_curves]
        self.rest_mean = np.array([float(np.mean(s.rest_lengths_mm)) for s in segs])
        off = [s.marker_offset_mm for s in segs]
        self.has_markers = any(o is not None for o in off)
        self.marker_mm = np.array([o if o is not None else [0.0, 0.0, 0.0] for o in off], float)
        sag = getattr(spec, "gravity_sag", None)
        self.sag_per_mm2 = float(sag.per_mm2) if sag is not None else 0.0
        self.sag_dir = np.array(sag.direction if sag is not None else [0.0, 0.0, -1.0], float)
        self.has_sag = sag is not None and self.sag_per_mm2 != 0.0
        self.active = bool(self.balloon_segments) or self.has_markers or self.has_sag

    # -- ballooning -----------------------------------------------------------------------
    def scales(self, p: np.ndarray, derivative: bool = True):
        """(scale d / d(p), d scale / d p_max, the argmax chamber), each (..., n_b), of the
        ballooning segments (argmax: the first maximum, as in the single path)."""
        ss, ds, js = [], [], []
        for i, k in enumerate(self.balloon_segments):
            trio = p[..., 3 * k : 3 * k + 3]
            j = np.argmax(trio, axis=-1)
            pm = np.take_along_axis(trio, j[..., None], -1)[..., 0]
            dv, ddv = self.balloon_banks[i].eval(pm, derivative=True)
            sc = self.offset0[k] / dv
            ss.append(sc)
            ds.append(-sc * ddv / dv)
            js.append(j)
        return np.stack(ss, -1), np.stack(ds, -1), np.stack(js, -1)

    def scale_rows(self, p: np.ndarray) -> list[np.ndarray | None]:
        """Per segment: the bending scale d / d(p) (...,), or None (no ballooning)."""
        out: list[np.ndarray | None] = [None] * self.n_segments
        for i, k in enumerate(self.balloon_segments):
            pm = np.maximum(p[..., 3 * k], p[..., 3 * k + 1])
            np.maximum(pm, p[..., 3 * k + 2], out=pm)
            out[k] = self.offset0[k] / self.balloon_banks[i].eval(pm)
        return out

    def shorten(self, lengths: np.ndarray, p: np.ndarray) -> np.ndarray:
        """The lengths (..., n_ch) with each loss segment's mean elongation cut by lambda(p),
        IN PLACE (the caller's fresh array from the calibration; returned)."""
        for i, k in enumerate(self.loss_segments):
            a, b, c = 3 * k, 3 * k + 1, 3 * k + 2
            pm = np.maximum(p[..., a], p[..., b])
            np.maximum(pm, p[..., c], out=pm)
            cut = lengths[..., a] + lengths[..., b]
            cut += lengths[..., c]
            cut *= 1.0 / 3.0
            cut -= self.rest_mean[k]
            cut *= self.loss_banks[i].eval(pm)
            lengths[..., a] -= cut
            lengths[..., b] -= cut
            lengths[..., c] -= cut
        return lengths

    def shorten_block(self, lengths: np.ndarray, block: np.ndarray, p: np.ndarray):
        """(shortened lengths, their d l / d p blocks (..., n_seg, 3, 3)) from the
        superposition's: d cut / d p_k = lambda d mean / d p_k + lambda' (mean - rest) [k is
        the argmax chamber]."""
        if not self.loss_segments:
            return lengths, block
        out = np.array(lengths, dtype=float)
        blk = np.array(block, dtype=float)
        for i, k in enumerate(self.loss_segments):
            sl = slice(3 * k, 3 * k + 3)
            trio = p[..., sl]
            j = np.argmax(trio, axis=-1)
            pm = np.take_along_axis(trio, j[..., None], -1)[..., 0]
            lam, dlam = self.loss_banks[i].eval(pm, derivative=True)
            excess = lengths[..., sl].mean(axis=-1) - self.rest_mean[k]
            out[..., sl] -= (lam * excess)[..., None]
            dcut = lam[..., None] * block[..., k, :, :].mean(axis=-2)  # (..., 3) over p_k
            dcut += (dlam * excess)[..., None] * (np.arange(3) == j[..., None])
            blk[..., k, :, :] -= dcut[..., None, :]
        return out, blk

    # -- markers and sag ------------------------------------------------------------------
    def markers(self, frames: np.ndarray) -> np.ndarray:
        """Marker points (..., n_seg, 3) from segment end frames (..., n_seg, 4, 4)."""
        pos = frames[..., :3, 3] + np.einsum(
            "...ij,...j->...i", frames[..., :3, :3], self.marker_mm
        )
        return self.sag(pos)

    def sag(self, pos: np.ndarray) -> np.ndarray:
        if not self.has_sag:
            return pos
        g = self.sag_dir
        across = pos - (pos @ g)[..., None] * g
        r2 = np.einsum("...i,...i->...", across, across)
        return pos + (self.sag_per_mm2 * r2)[..., None] * g

    def sag_jacobian(self, pos_before: np.ndarray, jac: np.ndarray) -> np.ndarray:
        """d(sagged point)/dq from d(point)/dq (..., 3, n) at the unsagged point."""
        if not self.has_sag:
            return jac
        g = self.sag_dir
        across = pos_before - (pos_before @ g)[..., None] * g
        row = np.einsum("...i,...in->...n", across, jac)  # across . d point
        return jac + 2.0 * self.sag_per_mm2 * g[:, None] * row[..., None, :]
