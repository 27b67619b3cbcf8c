"""The simulated "true" arm that the fake rig's marker tracker sees.

Built on the model's kinematics (``armctl.model``) plus what the model leaves out: radial
ballooning that grows with pressure (the paper's explanation of its 80 kPa error), optional
gravity sag and marker noise like the paper's stereo error. Parameters live in
``armctl/data/true_arm.yaml`` (documented there); every function is vectorized over leading
batch dimensions.

Ballooning works in chamber-length space, so it reuses the model's forward kinematics: raising
the effective chamber offset d by a factor (1 + g) is the same as shrinking each chamber's
deviation from the segment's mean length by 1 / (1 + g) (the arc parameters depend on the
lengths only through (l_j - L) / d).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator

from armctl.errors import InputError

DEFAULT_TRUE_ARM = Path(__file__).resolve().parents[1] / "data" / "true_arm.yaml"


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class Ballooning(_Strict):
    gradual_per_kpa: float = Field(0.0, ge=0, description="offset growth per kPa (gradual)")
    onset_kpa: float = Field(77.0, description="pressure of the steep rise's midpoint")
    width_kpa: float = Field(1.5, gt=0, description="width of the steep rise")
    steep_gain: float = Field(0.0, ge=0, description="offset growth of the steep part")
    length_loss: float = Field(0.0, ge=0, le=1, description="elongation lost at full rise")


class GravitySag(_Strict):
    per_mm2: float = Field(0.0, ge=0, description="sag (mm) per squared lever arm (mm^2)")
    direction: list[float] = Field(default_factory=lambda: [0.0, 0.0, -1.0])

    @field_validator("direction")
    @classmethod
    def _unit(cls, v: list[float]) -> list[float]:
        if len(v) != 3:
            raise ValueError("expected 3 values")
        n = float(np.linalg.norm(v))
        if not np.isfinite(n) or n == 0:
            raise ValueError("must be a non-zero vector")
        return [float(x) / n for x in v]


class TrackerConfig(_Strict):
    rate_hz: float = Field(50.0, gt=0, le=1000)
    marker_offset_mm: list[float] = Field(
        default_factory=lambda: [0.0, 0.0, 0.0],
        description="where each marker sits in its segment-end frame (mm)",
    )
    noise_sd_mm: float = Field(0.40, ge=0)
    seed: int | None = 1
    lose_tip_after_s: float | None = Field(
        None, ge=0, description="fault injection: the tip marker is not seen from this time on"
    )


class TrueArmConfig(_Strict):
    arm: str | None = None
    ballooning: Ballooning = Field(default_factory=Ballooning)
    gravity_sag: GravitySag = Field(default_factory=GravitySag)
    tracker: TrackerConfig = Field(default_factory=TrackerConfig)


def marker_names(n_segments: int) -> list[str]:
    """Marker names: the end of every segment but the last, then the tip (the last end)."""
    return [f"s{i + 1}_end" for i in range(n_segments - 1)] + ["tip"]


@dataclass
class TrueArm:
    """The physical arm: ``positions(p_kpa)`` gives noiseless marker positions (mm)."""

    arm: Any  # armctl.model.Arm the true arm is built on
    config: TrueArmConfig
    source: str = "built-in"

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

    def steep(self, p_kpa: np.ndarray) -> np.ndarray:
        """The steep part s(p) in 0..1: a logistic step at ``onset_kpa``."""
        b = self.config.ballooning
        p = np.asarray(p_kpa, dtype=float)
        return 1.0 / (1.0 + np.exp(-(p - b.onset_kpa) / b.width_kpa))

    def offset_growth(self, p_kpa: np.ndarray) -> np.ndarray:
        """g(p): the effective chamber offset is d * (1 + g(p))."""
        b = self.config.ballooning
        p = np.asarray(p_kpa, dtype=float)
        return b.gradual_per_kpa * p + b.steep_gain * self.steep(p)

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
        lm = np.asarray(self.arm.lengths_from_pressures(pc), dtype=float)
        seg = lm.reshape(*lm.shape[:-1], self.n_segments, 3)
        mean = seg.mean(axis=-1, keepdims=True)
        pmax = pc.reshape(*pc.shape[:-1], self.n_segments, 3).max(axis=-1)[..., None]
        cfg = self.config.ballooning
        rest = self._rest_mean[:, None]
        new_mean = rest + (mean - rest) * (1.0 - cfg.length_loss * self.steep(pmax))
        dev = (seg - mean) / (1.0 + self.offset_growth(pmax))
        out = (new_mean + dev).reshape(lm.shape)
        if bad.any():
            out = np.where(bad[..., None], np.nan, out)
        return out

    def positions(self, p_kpa: np.ndarray) -> np.ndarray:
        """Noiseless marker positions (..., n_markers, 3) mm (order: ``self.names``)."""
        lt = self.lengths(p_kpa)
        bad = ~np.isfinite(lt).all(axis=-1)
        fw = self.arm.forward_lengths(np.where(bad[..., None], self._rest_fill(lt), lt))
        frames = np.asarray(fw.frames, dtype=float)
        pos = frames[..., :, :3, 3].copy()
        pos[..., -1, :] = np.asarray(fw.tip_mm, dtype=float)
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
    """Load a true-arm file (None -> the built-in ``armctl/data/true_arm.yaml``)."""
    from armctl.model import load_arm
    from armctl.yamlio import load_model

    p = Path(path) if path is not None else DEFAULT_TRUE_ARM
    cfg = load_model(p, TrueArmConfig)
    arm_path: Path | None = None
    if cfg.arm is not None:
        arm_path = Path(cfg.arm)
        if not arm_path.is_absolute():
            arm_path = p.parent / arm_path
    arm = load_arm(arm_path)
    return TrueArm(arm=arm, config=cfg, source="built-in" if path is None else str(path))
