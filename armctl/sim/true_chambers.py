"""The true arm's own chambers: curves, elongation scales, rest lengths, angles and offsets.

A true-arm file may say how each chamber of the real arm differs from the arm description it
is built on (``segments[i].chambers[j]`` of the true-arm file, docs/analysis.md). The lengths
are then the real chambers' lengths:

    l_j(p) = rest_j + scale_j [C_j(p_j) - C_j(0)] + (passive elongation from the others)

with C_j the chamber's own curve (monotone PCHIP through its table) or else the arm's
actuated curve, and the passive part from the arm's calibration. Each segment's arc
coordinates (L, u_x, u_y) follow from the real chambers' angles a_j and offsets d_j through
the same linear law the model uses, ``l_j = L - d_j (u_x cos a_j + u_y sin a_j)``, solved per
segment (three equations, three unknowns). Ballooning then acts on (L, u) (see
:mod:`armctl.sim.truearm`), and the result is turned back into the chamber lengths that the
ARM's own geometry maps to the same (L, u): so the model's forward kinematics draw the true
arm, and nothing here depends on the model's prediction terms.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.interpolate import PchipInterpolator

from armctl.errors import InputError
from armctl.sim.truearm_schema import TrueArmConfig

_MIN_SPREAD = 0.1  # |det| of the unit-offset geometry, as the model's schema asks


class TrueChambers:
    """Real chamber lengths and arc coordinates of an arm whose chambers differ from it."""

    def __init__(self, arm: Any, config: TrueArmConfig, lo: np.ndarray, where: Any) -> None:
        """``where(loc)`` -> (line, column) of a true-arm file location, for errors."""
        self.arm = arm
        n_seg = int(arm.n_segments)
        segs = config.segments or []
        acfg = arm.config.segments
        self.scale = np.ones(3 * n_seg)
        self.rest_shift = np.zeros(3 * n_seg)
        self.curves: dict[int, PchipInterpolator] = {}
        _, hi = arm.pressure_range_kpa()
        from_arc = np.empty((n_seg, 3, 3))
        for s in range(n_seg):
            seg = acfg[s]
            chambers = segs[s].chambers if s < len(segs) else []
            d = np.full(3, float(seg.chamber_offset_mm))
            ang = np.array(seg.chamber_angles_deg, dtype=float)
            for j, ch in enumerate(chambers):
                k = 3 * s + j
                loc = ("segments", s, "chambers", j)
                if ch.angle_deg is not None:
                    ang[j] = ch.angle_deg
                if ch.offset_mm is not None:
                    d[j] = ch.offset_mm
                self.scale[k] = ch.elongation_scale
                rest_arm = float(seg.rest_lengths_mm[j])
                if ch.rest_length_mm is not None:
                    self.rest_shift[k] = ch.rest_length_mm - rest_arm
                if ch.curve is not None:
                    top = ch.curve.pressure_kpa[-1]
                    if top < float(hi[k]):
                        line, col = where((*loc, "curve", "pressure_kpa"))
                        raise InputError(
                            f"the curve ends at {top:g} kPa but the arm's calibrated range goes "
                            f"to {float(hi[k]):g} kPa: the true arm must cover it",
                            line=line,
                            column=col,
                            field=f"segments[{s}].chambers[{j}].curve.pressure_kpa",
                        )
                    self.curves[k] = PchipInterpolator(
                        ch.curve.pressure_kpa, ch.curve.length_mm, extrapolate=False
                    )
                    self.rest_shift[k] = ch.curve.length_mm[0] - rest_arm
            a = np.radians(ang)
            unit = np.stack([np.ones(3), -np.cos(a), -np.sin(a)], axis=-1)
            if abs(float(np.linalg.det(unit))) < _MIN_SPREAD:
                line, col = where(("segments", s, "chambers"))
                raise InputError(
                    "the three chamber angles must be well spread around the axis",
                    line=line,
                    column=col,
                    field=f"segments[{s}].chambers",
                )
            from_arc[s] = np.stack([np.ones(3), -d * np.cos(a), -d * np.sin(a)], axis=-1)
        self.to_arc = np.linalg.inv(from_arc)
        self.arm_from_arc = np.asarray(arm.geometry.from_arc, dtype=float)
        self.lo = np.asarray(lo, dtype=float)
        self.rest_lo = np.asarray(arm.lengths_from_pressures(self.lo), dtype=float)
        self._own = [k for k in range(3 * n_seg) if k in self.curves or self.scale[k] != 1.0]
        self.n_seg = n_seg

    def lengths(self, pc: np.ndarray) -> np.ndarray:
        """The real chambers' lengths (..., n_ch) at pressures ``pc`` (within the range)."""
        base = np.asarray(self.arm.lengths_from_pressures(pc), dtype=float)
        out = base + self.rest_shift
        if not self._own:
            return out
        n = pc.shape[-1]
        own = np.asarray(self._own)
        # each changed chamber alone, the others at the range's low end: its own elongation
        alone = np.broadcast_to(self.lo, (*pc.shape[:-1], len(own), n)).copy()
        alone[..., np.arange(len(own)), own] = pc[..., own]
        la = np.asarray(self.arm.lengths_from_pressures(alone), dtype=float)
        arm_own = la[..., np.arange(len(own)), own] - self.rest_lo[own]
        for i, k in enumerate(self._own):
            curve = self.curves.get(k)
            mine = arm_own[..., i] if curve is None else curve(pc[..., k]) - curve(0.0)
            out[..., k] += self.scale[k] * mine - arm_own[..., i]
        return out

    def arc(self, lengths: np.ndarray) -> np.ndarray:
        """(..., n_seg, 3) arc coordinates [L, u_x, u_y] of the real chambers' lengths."""
        seg = lengths.reshape(*lengths.shape[:-1], self.n_seg, 3)
        return np.einsum("sij,...sj->...si", self.to_arc, seg)

    def arm_lengths(self, arc: np.ndarray) -> np.ndarray:
        """The arm's chamber lengths (..., n_ch) whose arc coordinates are ``arc``."""
        ls = np.einsum("sij,...sj->...si", self.arm_from_arc, arc)
        return ls.reshape(*ls.shape[:-2], 3 * self.n_seg)
