"""The arm: a validated description plus its calibration and kinematics, ready to predict.

from armctl.model import load_arm
arm = load_arm()                       # built-in paper arm (armctl/data/default_arm.yaml)
fwd = arm.forward_pressures([40, 0, 0, 0, 50, 0])
fwd.tip_mm, fwd.frames, fwd.theta_rad, ...
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from armctl.errors import InputError, OutOfRangeError
from armctl.model import kinematics as kin
from armctl.model.calibration import ArmCalibration, chamber_array
from armctl.model.checks import MAX_LENGTH_MM
from armctl.model.plain import ArmView
from armctl.model.single import SingleArm
from armctl.model.terms import ModelTerms

if TYPE_CHECKING:
    # lazy: pydantic (~0.15 s); the built-in arm is used without it
    from armctl.model.schema import ArmConfig

BUILTIN = "built-in"


@dataclass(frozen=True)
class Forward:
    """Forward kinematics of a batch (leading dims ``...``)."""

    tip_mm: np.ndarray  # (..., 3)
    # (..., n_seg, 4, 4) end frame of each segment (after its dead section); None when asked
    # for without frames (forward_*(..., frames=False): the points and arcs only)
    frames: np.ndarray | None
    kappa_per_mm: np.ndarray  # (..., n_seg)
    phi_rad: np.ndarray  # (..., n_seg)
    theta_rad: np.ndarray  # (..., n_seg)
    length_mm: np.ndarray  # (..., n_seg) arc length of the bending section
    chamber_lengths_mm: np.ndarray  # (..., n_ch)
    pressures_kpa: np.ndarray | None = None  # (..., n_ch) when computed from pressures
    # (..., n_seg, 3) the segment-end markers (marker offsets, gravity sag) when the arm has
    # such terms; None: the markers are the segment ends (the paper's model)
    markers_mm: np.ndarray | None = None
    segment_ends_mm: np.ndarray | None = None  # (..., n_seg, 3) when there are no frames

    @property
    def ends_mm(self) -> np.ndarray:
        """End point of each segment (..., n_seg, 3)."""
        if self.frames is None:
            assert self.segment_ends_mm is not None
            return self.segment_ends_mm
        return self.frames[..., :3, 3]

    @property
    def marker_points_mm(self) -> np.ndarray:
        """Where each segment-end marker is predicted (..., n_seg, 3); the last is the tip."""
        return self.ends_mm if self.markers_mm is None else self.markers_mm


class Arm:
    """A loaded arm. Every array argument has the chambers (segment-major) on the last axis."""

    def __init__(
        self,
        config: ArmConfig | ArmView,
        source: str = BUILTIN,
        source_text: str = "",
        curve_cache: dict | None = None,
    ) -> None:
        # ``spec``: what the model reads (a validated ArmConfig, or the built-in arm's plain
        # view, validated into ``config`` on first use: see armctl.model.plain)
        self.spec = config
        self._config = None if isinstance(config, ArmView) else config
        self._raw: dict[str, Any] | None = None
        self.source = source
        self.source_text = source_text
        self.n_segments = len(config.segments)
        self.n_chambers = 3 * self.n_segments
        self.chamber_names = config.chamber_names()
        self.segment_names = config.segment_names()
        self.geometry = kin.Geometry.build(
            [s.chamber_offset_mm for s in config.segments],
            [s.dead_length_mm for s in config.segments],
            [s.chamber_angles_deg for s in config.segments],
        )
        self.calibration = ArmCalibration(config, curve_cache)
        self.terms = ModelTerms(config, curve_cache)  # ballooning, markers, sag (often none)
        self._ik_table = None
        self._single = None

    @property
    def config(self) -> ArmConfig:
        """The validated description (the built-in arm's is validated here, once)."""
        if self._config is None:
            # lazy: pydantic (~0.15 s); the built-in arm is used without it
            from armctl.model.schema import ArmConfig
            from armctl.yamlio import validate_data

            self._config = validate_data(self._raw, {}, ArmConfig, file=_BUILTIN_NAME)
        return self._config

    def __repr__(self) -> str:
        return f"Arm({self.spec.name!r}, segments={self.n_segments}, source={self.source!r})"

    # -- ranges and checks -------------------------------------------------------------
    def pressure_range_kpa(self) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi), each (n_chambers,): the calibrated pressure range per chamber."""
        return self.calibration.lo.copy(), self.calibration.hi.copy()

    def check_pressures(self, p_kpa, field: str = "pressures_kpa") -> np.ndarray:
        return self.calibration.check_pressures(p_kpa, field=field)

    def check_lengths(self, l_mm, field: str = "lengths_mm") -> np.ndarray:
        lengths = chamber_array(l_mm, self.chamber_names, "chamber lengths", field, InputError)
        bad = ~(np.isfinite(lengths) & (lengths > 0) & (lengths <= MAX_LENGTH_MM))
        if bad.any():
            idx = np.argwhere(bad)[0]
            raise InputError(
                f"{self.chamber_names[int(idx[-1])]} length {lengths[tuple(idx)]:g} mm must be a "
                f"positive finite number up to {MAX_LENGTH_MM:g} mm",
                field=field,
            )
        return lengths

    # -- one configuration in plain floats (the runner predicts every sample) ----------
    @property
    def single(self):
        """The pure-float model of this arm (:class:`armctl.model.single.SingleArm`)."""
        if getattr(self, "_single", None) is None:
            self._single = SingleArm(self)
        return self._single

    def _one(self, values):
        """values as a list of floats if it is ONE configuration, else None."""
        if isinstance(values, np.ndarray):
            if values.shape != (self.n_chambers,):
                return None
            return values.tolist()
        if isinstance(values, (list, tuple)) and len(values) == self.n_chambers:
            try:
                return [float(v) for v in values]
            except (TypeError, ValueError):
                return None
        return None

    def _one_pressures(self, p_kpa):
        """ONE valid configuration of pressures as floats, else None (the array path then
        validates and raises the same errors)."""
        one = self._one(p_kpa)
        if one is None:
            return None
        lo, hi = self.single.lo, self.single.hi
        for i, v in enumerate(one):
            if not (lo[i] <= v <= hi[i]):  # also false for NaN
                return None
        return one

    def _one_lengths(self, l_mm):
        one = self._one(l_mm)
        if one is None:
            return None
        for v in one:
            if not (0.0 < v <= MAX_LENGTH_MM):  # also false for NaN: the array path says why
                return None
        return one

    def _forward_one(self, lengths: list[float], pressures: list[float] | None) -> Forward:
        sa = self.single
        scales = sa.scales(pressures) if pressures is not None and sa.has_balloon else None
        tip, frames, kappa, phi, theta, length, markers = sa.forward(lengths, scales)
        if not all(v > 0 for v in length):
            raise InputError("chamber lengths give a non-positive arc length", field="lengths_mm")
        return Forward(
            tip_mm=np.array(tip),
            frames=np.array(frames),
            kappa_per_mm=np.array(kappa),
            phi_rad=np.array(phi),
            theta_rad=np.array(theta),
            length_mm=np.array(length),
            chamber_lengths_mm=np.array(lengths),
            pressures_kpa=None if pressures is None else np.array(pressures),
            markers_mm=None if markers is None else np.array(markers),
        )

    # -- calibration -------------------------------------------------------------------
    def lengths_from_pressures(self, p_kpa) -> np.ndarray:
        """Chamber lengths (mm) from pressures (kPa); OutOfRangeError outside the table."""
        one = self._one_pressures(p_kpa)
        if one is not None:
            return np.array(self.single.lengths(one))
        return self.calibration.lengths(p_kpa)

    def _pressure_lengths(self, p: np.ndarray) -> np.ndarray:
        """The lengths the kinematics take at checked pressures: the calibration's, less
        the ballooning's length loss if any (armctl.model.terms; not part of
        :meth:`lengths_from_pressures`, which stays the superposition its inverse inverts)."""
        lengths = self.calibration.lengths(p, check=False)
        if self.terms.loss_segments:
            return self.terms.shorten(lengths, p)
        return lengths

    def pressures_from_lengths(self, l_mm) -> np.ndarray:
        """Inverse of :meth:`lengths_from_pressures` (superposition model, Newton per
        segment); OutOfRangeError when a chamber would need a pressure outside its table."""
        return self.calibration.pressures(self.check_lengths(l_mm))

    # -- kinematics --------------------------------------------------------------------
    def forward_lengths(self, l_mm, *, frames: bool = True, _pressures=None) -> Forward:
        """Forward kinematics from chamber lengths (mm), any batch shape (..., n_ch).
        ``frames=False``: no 4x4 frames (``Forward.frames`` None) where the arm's model needs
        none (no marker or sag terms): the tip, segment ends and arcs in closed form, the
        fast path for big batches (:meth:`frames_from_lengths` gives frames of some rows)."""
        one = self._one_lengths(l_mm)
        if one is not None:
            return self._forward_one(one, None)
        lengths = self.check_lengths(l_mm)
        if not frames and not self.terms.active:
            return self._forward_points(lengths, _pressures)
        length, ux, uy = kin.arc_coordinates(lengths, self.geometry)
        if np.any(length <= 0):
            raise InputError("chamber lengths give a non-positive arc length", field="lengths_mm")
        if _pressures is not None and self.terms.balloon_segments:
            for k, sc in enumerate(self.terms.scale_rows(_pressures)):
                if sc is not None:
                    ux[..., k] *= sc
                    uy[..., k] *= sc
        theta = np.sqrt(ux * ux + uy * uy)
        ends = kin.chain(kin.segment_transforms(length, ux, uy, self.geometry))
        markers = self.terms.markers(ends) if self.terms.active else None
        return Forward(
            tip_mm=ends[..., -1, :3, 3].copy() if markers is None else markers[..., -1, :],
            frames=ends,
            kappa_per_mm=theta / length,
            phi_rad=np.arctan2(uy, ux),
            theta_rad=theta,
            length_mm=length,
            chamber_lengths_mm=lengths,
            pressures_kpa=_pressures,
            markers_mm=markers,
        )

    def _forward_points(self, lengths: np.ndarray, pressures: np.ndarray | None) -> Forward:
        """:meth:`forward_lengths` without frames (an arm without model terms)."""
        arc, ends = kin.segment_ends(lengths, self.geometry)
        length, ux, uy, t2 = arc
        if np.any(length <= 0):
            raise InputError("chamber lengths give a non-positive arc length", field="lengths_mm")
        theta = np.sqrt(t2)
        order = tuple(range(1, length.ndim)) + (0,)  # (n_seg, ...) -> (..., n_seg)
        return Forward(
            tip_mm=ends[..., -1, :],
            frames=None,
            kappa_per_mm=(theta / length).transpose(order),
            phi_rad=np.arctan2(uy, ux).transpose(order),
            theta_rad=theta.transpose(order),
            length_mm=length.transpose(order),
            chamber_lengths_mm=lengths,
            pressures_kpa=pressures,
            segment_ends_mm=ends,
        )

    def frames_from_lengths(self, l_mm, *, _pressures=None) -> np.ndarray:
        """The segment end frames (..., n_seg, 4, 4) of chamber lengths, as
        ``forward_lengths(l_mm, _pressures=...).frames`` (the pressures: for ballooning)."""
        lengths = self.check_lengths(l_mm)
        if self.terms.active:
            frames = self.forward_lengths(lengths, _pressures=_pressures).frames
            assert frames is not None
            return frames
        length, ux, uy = kin.arc_coordinates(lengths, self.geometry)
        return kin.chain(kin.segment_transforms(length, ux, uy, self.geometry))

    def forward_pressures(self, p_kpa, *, frames: bool = True) -> Forward:
        """Forward kinematics from pressures (kPa) through the calibration (``frames``: see
        :meth:`forward_lengths`)."""
        one = self._one_pressures(p_kpa)
        if one is not None:
            return self._forward_one(self.single.effective_lengths(one), one)
        p = self.check_pressures(p_kpa)
        return self.forward_lengths(self._pressure_lengths(p), frames=frames, _pressures=p)

    def tips_from_lengths(self, l_mm) -> np.ndarray:
        """Tip positions only (..., 3): the fast path for big batches."""
        one = self._one_lengths(l_mm)
        if one is not None:
            return np.array(self.single.forward(one)[0])
        lengths = self.check_lengths(l_mm)
        if not self.terms.active:
            return kin.tips_from_lengths(lengths, self.geometry)
        return self._tips(lengths, None)

    def _tips(self, lengths: np.ndarray, p: np.ndarray | None, block: int = 4096) -> np.ndarray:
        """Tips with the model's terms (ballooning from ``p`` when given, marker, sag)."""
        t = self.terms
        scales = t.scale_rows(p) if p is not None and t.balloon_segments else None
        off = t.marker_mm[-1] if t.has_markers else None
        sag = (t.sag_per_mm2, t.sag_dir) if t.has_sag else None
        return kin.tips_from_lengths(lengths, self.geometry, block, scales, off, sag)

    def tips_from_pressures(self, p_kpa, block: int = 4096) -> np.ndarray:
        """Tip positions only (..., 3) from pressures, in cache-sized blocks."""
        one = self._one_pressures(p_kpa)
        if one is not None:
            return np.array(self.single.tip_pressures(one))
        p = self.check_pressures(p_kpa)
        flat = p.reshape(-1, self.n_chambers)
        active = self.terms.active
        if flat.shape[0] <= block:
            lengths = self._pressure_lengths(flat)
            if active:
                return self._tips(lengths, flat).reshape(p.shape[:-1] + (3,))
            return kin.tips_from_lengths(lengths, self.geometry).reshape(p.shape[:-1] + (3,))
        out = np.empty((flat.shape[0], 3))
        for s in range(0, flat.shape[0], block):
            part = flat[s : s + block]
            lengths = self._pressure_lengths(part)
            if active:
                out[s : s + block] = self._tips(lengths, part, block)
            else:
                out[s : s + block] = kin.tips_from_lengths(lengths, self.geometry, block=block)
        return out.reshape(p.shape[:-1] + (3,))

    def jacobian_lengths(self, l_mm) -> tuple[np.ndarray, np.ndarray]:
        """(tip (..., 3), d tip/d lengths (..., 3, n_ch)), analytic."""
        one = self._one_lengths(l_mm)
        if one is not None:
            tip, jac = self.single.tip_and_jacobian(one)
            return np.array(tip), np.array(jac)
        lengths = self.check_lengths(l_mm)
        if not self.terms.active:
            return kin.tip_jacobian_lengths(lengths, self.geometry)
        length, ux, uy = kin.arc_coordinates(lengths, self.geometry)
        tip, ja = kin.tip_jacobian_arc(length, ux, uy, self.geometry, self._tip_offset())
        jl = ja @ self.geometry.to_arc
        jac = np.swapaxes(jl, -3, -2).reshape(lengths.shape[:-1] + (3, self.n_chambers))
        return self.terms.sag(tip), self.terms.sag_jacobian(tip, jac)

    def _tip_offset(self) -> np.ndarray | None:
        return self.terms.marker_mm[-1] if self.terms.has_markers else None

    def jacobian_pressures(self, p_kpa, check: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """(tip (..., 3), d tip/d pressures (..., 3, n_ch)) through the calibration."""
        one = self._one_pressures(p_kpa)
        if one is not None:
            tip, jac = self.single.tip_and_jacobian_pressures(one)
            return np.array(tip), np.array(jac)
        lengths, block = self.calibration.lengths_and_jacobian(p_kpa, check=check)
        if self.terms.loss_segments:
            lengths, block = self.terms.shorten_block(lengths, block, np.asarray(p_kpa, float))
        if not self.terms.active:
            tip, jl = kin.tip_jacobian_lengths(lengths, self.geometry)
            shp = jl.shape[:-1] + (self.n_segments, 3)
            jp = np.einsum("...isk,...skj->...isj", jl.reshape(shp), block)
            return tip, jp.reshape(jl.shape)
        return self._jacobian_terms(np.asarray(p_kpa, dtype=float), lengths, block)

    def _jacobian_terms(self, p: np.ndarray, lengths: np.ndarray, block: np.ndarray):
        """d tip / d p with ballooning (u = s(p_max) u_0(l)), the tip marker and sag."""
        g, t = self.geometry, self.terms
        length, ux0, uy0 = kin.arc_coordinates(lengths, g)
        sc = np.ones(length.shape)
        dsc = np.zeros(length.shape)
        jmax = np.zeros(length.shape, dtype=np.intp)
        if t.balloon_segments:
            s, ds, j = t.scales(p)
            idx = t.balloon_segments
            sc[..., idx], dsc[..., idx], jmax[..., idx] = s, ds, j
        tip, ja = kin.tip_jacobian_arc(length, ux0 * sc, uy0 * sc, g, self._tip_offset())
        # d arc / d l = diag(1, s, s) G
        scaled = g.to_arc * np.stack([np.ones_like(sc), sc, sc], axis=-1)[..., None]
        jl = ja @ scaled  # (..., n, 3, 3)
        jp = jl @ block
        extra = (ja[..., :, 1] * ux0[..., None] + ja[..., :, 2] * uy0[..., None]) * dsc[
            ..., None
        ]  # (..., n, 3): d tip / d p_max through the scale
        onehot = np.arange(3) == jmax[..., None]  # (..., n, 3)
        jp = jp + extra[..., :, None] * onehot[..., None, :]
        jac = np.swapaxes(jp, -3, -2).reshape(p.shape[:-1] + (3, self.n_chambers))
        return t.sag(tip), t.sag_jacobian(tip, jac)

    def backbone_mm(self, l_mm, points_per_segment: int = 16, frames=None) -> np.ndarray:
        """Backbone polyline (..., 1 + n_seg (points_per_segment + 1), 3); ``frames``: the
        segment end frames of these lengths (``forward_lengths(l_mm).frames``), if known."""
        return kin.backbone_points(
            self.check_lengths(l_mm), self.geometry, points_per_segment, frames=frames
        )

    # -- inverse kinematics ------------------------------------------------------------
    def reach(self, target_mm, **kwargs):
        """Pressures for a tip target; see :func:`armctl.model.ik.solve`."""
        # lazy: IK (~20 ms), only for reach; armctl predict starts without it
        from armctl.model.ik import solve

        return solve(self, target_mm, **kwargs)

    # -- reporting ---------------------------------------------------------------------
    def describe_dict(self) -> dict:
        """Geometry summary used by ``predict`` and ``arm show``."""
        lo, hi = self.pressure_range_kpa()
        segs = []
        for i, s in enumerate(self.spec.segments):
            segs.append(
                {
                    "name": self.segment_names[i],
                    "chamber_offset_mm": s.chamber_offset_mm,
                    "dead_length_mm": s.dead_length_mm,
                    "chamber_angles_deg": list(s.chamber_angles_deg),
                    "rest_lengths_mm": list(s.rest_lengths_mm),
                    "pressure_range_kpa": [float(lo[3 * i]), float(hi[3 * i])],
                    "chambers": self.chamber_names[3 * i : 3 * i + 3],
                }
            )
        return {
            "name": self.spec.name,
            "source": self.source,
            "n_segments": self.n_segments,
            "n_chambers": self.n_chambers,
            "segments": segs,
        }

    def _forward_dict(self, fwd: Forward) -> dict:
        segs = []
        for i in range(self.n_segments):
            segs.append(
                {
                    "name": self.segment_names[i],
                    "kappa_per_mm": float(fwd.kappa_per_mm[i]),
                    "phi_rad": float(fwd.phi_rad[i]),
                    "theta_rad": float(fwd.theta_rad[i]),
                    "length_mm": float(fwd.length_mm[i]),
                    "chamber_lengths_mm": fwd.chamber_lengths_mm[3 * i : 3 * i + 3].tolist(),
                    "end_mm": fwd.marker_points_mm[i].tolist(),  # its marker (model terms)
                }
            )
        out = {
            "tip_mm": fwd.tip_mm.tolist(),
            "segments": segs,
            "arm": self.describe_dict(),
        }
        if fwd.pressures_kpa is not None:
            out["pressures_kpa"] = fwd.pressures_kpa.tolist()
        out["chamber_lengths_mm"] = fwd.chamber_lengths_mm.tolist()
        return out

    def _one_configuration(self, values, what: str, field: str) -> np.ndarray:
        """``values`` as the floats of one configuration, (n_chambers,), else InputError."""
        a = np.asarray(values, dtype=float)
        if a.shape != (self.n_chambers,):
            raise InputError(f"expected {self.n_chambers} {what}, got shape {a.shape}", field=field)
        return a

    def predict_dict(self, p_kpa) -> dict:
        """The ``armctl predict --json`` object for one configuration of pressures (kPa)."""
        p = self._one_configuration(p_kpa, "pressures", "pressures_kpa")
        return self._forward_dict(self.forward_pressures(p))

    def predict_lengths_dict(self, l_mm) -> dict:
        """Like :meth:`predict_dict` from chamber lengths (mm)."""
        lengths = self._one_configuration(l_mm, "lengths", "lengths_mm")
        return self._forward_dict(self.forward_lengths(lengths))


_BUILTIN_NAME = "default_arm.yaml (built-in)"
BUILTIN_PATH = Path(__file__).resolve().parent.parent / "data" / "default_arm.yaml"


def builtin_arm_text() -> str:
    return BUILTIN_PATH.read_text(encoding="utf-8")


def load_arm(path: str | Path | None = None) -> Arm:
    """Load an arm file (None: the built-in default). Every problem is an InputError that
    names the file, line and field."""
    if path is None:
        text = builtin_arm_text()
        try:  # the shipped file is tested: parse it with libyaml (fast start-up) ...
            import yaml  # lazy: libyaml, only for the built-in arm's text

            marks: dict[Any, Any] = {}
            data = yaml.load(text, Loader=yaml.CSafeLoader)
        except (AttributeError, ImportError):  # ... or with the position-tracking loader
            # lazy: the position-tracking loader, only without libyaml
            from armctl.yamlio import parse_yaml

            data, marks = parse_yaml(text, file=_BUILTIN_NAME)
        try:  # validated by Arm.config when first asked for (pydantic is slow to import)
            arm = Arm(ArmView(data), BUILTIN, text)
        except (KeyError, TypeError, ValueError, AttributeError):  # not the shipped file
            arm = None
        if arm is None:
            # lazy: pydantic (~0.15 s); the built-in arm is used without it
            from armctl.model.schema import ArmConfig
            from armctl.yamlio import validate_data

            arm = Arm(validate_data(data, marks, ArmConfig, file=_BUILTIN_NAME), BUILTIN, text)
        arm._raw = data
        return _checked(arm, None)
    # lazy: pydantic (~0.15 s); the built-in arm is used without it
    from armctl.model.schema import ArmConfig
    from armctl.yamlio import loads_model, read_yaml_file

    p = Path(path)
    text = read_yaml_file(p, "arm file")
    cfg = loads_model(text, ArmConfig, str(p))
    return _checked(Arm(cfg, str(p), text), str(p))


def arm_from_text(text: str, source: str) -> Arm:
    """An arm from YAML text (e.g. a log attachment); ``source`` names it in errors."""
    # lazy: pydantic (~0.15 s); the built-in arm is used without it
    from armctl.model.schema import ArmConfig
    from armctl.yamlio import parse_yaml, validate_data

    data, marks = parse_yaml(text, file=source)
    if not isinstance(data, dict):
        raise InputError("expected a mapping at the top level", file=source, line=1)
    cfg = validate_data(data, marks, ArmConfig, file=source)
    return _checked(Arm(cfg, source, text), source)


def _checked(arm: Arm, file: str | None) -> Arm:
    """Consistency a schema cannot see: the rest shape must be predictable."""
    lo, _ = arm.pressure_range_kpa()
    try:
        arm.forward_pressures(lo)
    except (InputError, OutOfRangeError) as e:
        raise InputError(f"the arm is not usable at zero pressure: {e}", file=file) from None
    return arm
