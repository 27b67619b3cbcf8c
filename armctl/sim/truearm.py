"""The simulated "true" arm that the fake rig's marker tracker sees.

Built on the model's kinematics (``armctl.model``) plus what the model leaves out: radial
ballooning that grows with pressure (the paper's explanation of its 80 kPa error; a logistic
law or a tabulated one), optional gravity sag, marker offsets and marker noise like the
paper's stereo error. A true-arm file may also say how the real chambers differ from the arm
description it is built on (their own curves, elongation scales, rest lengths, angles and
offsets: :mod:`armctl.sim.true_chambers`), so the fake rig can stand for arms the model was not
written for. The format: :mod:`armctl.sim.truearm_schema`, documented in
``armctl/data/true_arm.yaml`` and docs/analysis.md; every function is vectorized over leading
batch dimensions.

Ballooning works in chamber-length space, so it reuses the model's forward kinematics: raising
the effective chamber offset d by a factor (1 + g) is the same as shrinking each chamber's
deviation from the segment's mean length by 1 / (1 + g) (the arc parameters depend on the
lengths only through (l_j - L) / d). With chambers of their own the same is done on the arc
coordinates (u / (1 + g)), which are then drawn by the arm's geometry.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from armctl.errors import InputError
from armctl.model import load_arm
from armctl.sim.true_chambers import TrueChambers
from armctl.sim.truearm_schema import (
    Ballooning,
    BallooningTable,
    ChamberCurve,
    GravitySag,
    TrackerConfig,
    TrueArmConfig,
    TrueChamber,
    TrueSegment,
)
from armctl.yamlio import locate, parse_yaml, read_yaml_file, validate_data

__all__ = [
    "DEFAULT_TRUE_ARM",
    "Ballooning",
    "BallooningTable",
    "ChamberCurve",
    "GravitySag",
    "TrackerConfig",
    "TrueArm",
    "TrueArmConfig",
    "TrueChamber",
    "TrueSegment",
    "load_true_arm",
    "marker_names",
]

DEFAULT_TRUE_ARM = Path(__file__).resolve().parents[1] / "data" / "true_arm.yaml"

Where = Callable[[tuple[Any, ...]], tuple[Any, Any]]


def marker_names(n_segments: int) -> list[str]:
    """Marker names: the end of every segment but the last, then the tip (the last end)."""
    return [f"s{i + 1}_end" for i in range(n_segments - 1)] + ["tip"]


def _nowhere(loc: tuple[Any, ...]) -> tuple[None, None]:
    return None, None


@dataclass
class TrueArm:
    """The physical arm: ``positions(p_kpa)`` gives noiseless marker positions (mm)."""

    arm: Any  # armctl.model.Arm the true arm is built on
    config: TrueArmConfig
    source: str = "built-in"
    where: Where = _nowhere  # (line, column) of a location of the true-arm file, for errors

    def __post_init__(self) -> None:
        self.n_segments = int(self.arm.n_segments)
        self.n_chambers = int(self.arm.n_chambers)
        self.names = marker_names(self.n_segments)
        lo, hi = self.arm.pressure_range_kpa()
        self._lo = np.asarray(lo, dtype=float)
        self._hi = np.asarray(hi, dtype=float)
        zero = np.clip(np.zeros(self.n_chambers), self._lo, self._hi)
        rest = np.asarray(self.arm.lengths_from_pressures(zero), dtype=float)
        self._rest_mean = rest.reshape(self.n_segments, 3).mean(axis=1)
        self._check_against_arm()
        self.chambers: TrueChambers | None = None
        if self.config.changes_chambers:
            self.chambers = TrueChambers(self.arm, self.config, zero, self.where)
            self._rest_arc = self.chambers.arc(self.chambers.lengths(zero))
        self._offsets = self._marker_offsets()

    def _check_against_arm(self) -> None:
        segs = self.config.segments
        if segs is not None and len(segs) != self.n_segments:
            line, col = self.where(("segments",))
            raise InputError(
                f"{len(segs)} segment(s) given, but the arm has {self.n_segments}",
                line=line,
                column=col,
                field="segments",
            )
        for name in self.config.tracker.marker_offsets_mm:
            if name not in self.names:
                line, col = self.where(("tracker", "marker_offsets_mm", name))
                raise InputError(
                    f"no marker {name!r} on this arm (markers: {', '.join(self.names)})",
                    line=line,
                    column=col,
                    field=f"tracker.marker_offsets_mm.{name}",
                )

    def _marker_offsets(self) -> np.ndarray | None:
        """(n_markers, 3) per-marker offsets when ``marker_offsets_mm`` names any, else None."""
        per = self.config.tracker.marker_offsets_mm
        if not per:
            return None
        default = self.config.tracker.marker_offset_mm
        return np.array([per.get(n, default) for n in self.names], dtype=float)

    def steep(self, p_kpa: np.ndarray) -> np.ndarray:
        """The steep part s(p) in 0..1: a logistic step at ``onset_kpa``."""
        b = self.config.ballooning
        p = np.asarray(p_kpa, dtype=float)
        return 1.0 / (1.0 + np.exp(-(p - b.onset_kpa) / b.width_kpa))

    def offset_growth(self, p_kpa: np.ndarray) -> np.ndarray:
        """g(p): the effective chamber offset is d * (1 + g(p))."""
        b = self.config.ballooning
        p = np.asarray(p_kpa, dtype=float)
        if b.table is not None:
            return np.interp(p, b.table.pressure_kpa, b.table.offset_growth)
        return b.gradual_per_kpa * p + b.steep_gain * self.steep(p)

    def length_loss(self, p_kpa: np.ndarray) -> np.ndarray:
        """The fraction of the segment's mean elongation lost to ballooning at ``p_kpa``."""
        b = self.config.ballooning
        p = np.asarray(p_kpa, dtype=float)
        if b.table is not None:
            if b.table.length_loss is None:
                return np.zeros_like(p)
            return np.interp(p, b.table.pressure_kpa, b.table.length_loss)
        return b.length_loss * self.steep(p)

    def lengths(self, p_kpa: np.ndarray) -> np.ndarray:
        """Effective chamber lengths (..., n_ch) mm after ballooning, fed to the PCC model.

        Pressures are clipped into the arm's calibrated range (a real arm does not stop at a
        table's edge; measured pressures wobble around 0 kPa). NaN pressures give NaN.
        """
        p = np.asarray(p_kpa, dtype=float)
        if p.shape[-1] != self.n_chambers:
            raise InputError(f"expected {self.n_chambers} pressures, got {p.shape[-1]}")
        bad = ~np.isfinite(p).all(axis=-1)
        pc = np.clip(np.where(np.isfinite(p), p, 0.0), self._lo, self._hi)
        pmax = pc.reshape(*pc.shape[:-1], self.n_segments, 3).max(axis=-1)[..., None]
        if self.chambers is not None:
            out = self._chamber_lengths(pc, pmax)
        else:
            lm = np.asarray(self.arm.lengths_from_pressures(pc), dtype=float)
            seg = lm.reshape(*lm.shape[:-1], self.n_segments, 3)
            mean = seg.mean(axis=-1, keepdims=True)
            rest = self._rest_mean[:, None]
            new_mean = rest + (mean - rest) * (1.0 - self.length_loss(pmax))
            dev = (seg - mean) / (1.0 + self.offset_growth(pmax))
            out = (new_mean + dev).reshape(lm.shape)
        if bad.any():
            out = np.where(bad[..., None], np.nan, out)
        return out

    def _chamber_lengths(self, pc: np.ndarray, pmax: np.ndarray) -> np.ndarray:
        """Ballooning on the real chambers' arc coordinates, drawn by the arm's geometry."""
        ch = self.chambers
        assert ch is not None
        arc = ch.arc(ch.lengths(pc))  # (..., n_seg, 3): L, u_x, u_y
        rest_l = self._rest_arc[..., 0]
        grow = 1.0 + self.offset_growth(pmax[..., 0])
        out = np.empty_like(arc)
        out[..., 0] = rest_l + (arc[..., 0] - rest_l) * (1.0 - self.length_loss(pmax[..., 0]))
        out[..., 1] = arc[..., 1] / grow
        out[..., 2] = arc[..., 2] / grow
        return ch.arm_lengths(out)

    def positions(self, p_kpa: np.ndarray) -> np.ndarray:
        """Noiseless marker positions (..., n_markers, 3) mm (order: ``self.names``)."""
        lt = self.lengths(p_kpa)
        bad = ~np.isfinite(lt).all(axis=-1)
        fw = self.arm.forward_lengths(np.where(bad[..., None], self._rest_fill(lt), lt))
        frames = np.asarray(fw.frames, dtype=float)
        pos = frames[..., :, :3, 3].copy()
        pos[..., -1, :] = np.asarray(fw.tip_mm, dtype=float)
        if self._offsets is not None:
            pos = pos + np.einsum("...mij,mj->...mi", frames[..., :, :3, :3], self._offsets)
        else:
            off = np.asarray(self.config.tracker.marker_offset_mm, dtype=float)
            if off.any():
                pos = pos + np.einsum("...ij,j->...i", frames[..., :, :3, :3], off)
        sag = self.config.gravity_sag
        if sag.per_mm2 > 0:
            g = np.asarray(sag.direction)
            along = pos @ g
            across = pos - along[..., None] * g
            r2 = np.einsum("...i,...i->...", across, across)
            pos = pos + (sag.per_mm2 * r2)[..., None] * g
        if bad.any():
            pos = np.where(bad[..., None, None], np.nan, pos)
        return pos

    def _rest_fill(self, lt: np.ndarray) -> np.ndarray:
        rest = np.repeat(self._rest_mean, 3)
        return np.broadcast_to(rest, lt.shape)

    def measure(self, p_kpa: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
        """Marker positions as a tracker measures them: positions plus Gaussian noise."""
        pos = self.positions(p_kpa)
        sd = self.config.tracker.noise_sd_mm
        if sd > 0:
            rng = rng if rng is not None else np.random.default_rng(self.config.tracker.seed)
            pos = pos + rng.normal(0.0, sd, size=pos.shape)
        return pos


def load_true_arm(path: str | Path | None = None) -> TrueArm:
    """Load a true-arm file (None -> the built-in ``armctl/data/true_arm.yaml``). Every problem
    is an InputError naming the file, line and field."""
    p = Path(path) if path is not None else DEFAULT_TRUE_ARM
    file = str(p)
    data, marks = parse_yaml(read_yaml_file(p, "true-arm file"), file=file)
    if data is None:
        raise InputError("file is empty", file=file, line=1)
    if not isinstance(data, dict):
        raise InputError("expected a mapping at the top level", file=file, line=1, column=1)
    cfg = validate_data(data, marks, TrueArmConfig, file=file)
    arm_path: Path | None = None
    if cfg.arm is not None:
        arm_path = Path(cfg.arm)
        if not arm_path.is_absolute():
            arm_path = p.parent / arm_path
    arm = load_arm(arm_path)

    def where(loc: tuple[Any, ...]) -> tuple[Any, Any]:
        return locate(loc, marks)

    try:
        return TrueArm(
            arm=arm, config=cfg, source="built-in" if path is None else str(path), where=where
        )
    except InputError as e:
        if e.file is None:
            e.file = file
        raise
