"""Fit the whole arm model to measured marker positions (``armctl calibrate``, docs/analysis.md).

Robust least squares (``scipy.optimize.least_squares``, soft-L1 loss) over every marker
sample of every capture: the residual of a sample is the model's marker point at the
capture's pressures minus the measured point, for every segment-end marker and the tip. The
model is :class:`armctl.model.Arm` itself, built from the parameters, so what is fitted is
exactly what the written arm file predicts.

Parameters, per segment (bounds and weak priors from the base arm):

* rest lengths of the three chambers;
* each chamber's actuated curve at the base arm's knots, as non-negative steps (so the table
  stays increasing) and its passive curve (the other chambers' length change);
* the chamber angles (a twisted or uneven segment);
* the ballooning d(p) / d at the knots, as non-negative steps from 1, and its length loss
  lambda(p) (the fraction of the segment's mean elongation lost), non-negative steps from 0;
* the segment-end marker's offset in the segment's end frame;
* with ``gravity``: the arm's sag coefficient, signed along the base arm's sag direction
  (default -z; the file written has it positive with the direction flipped when negative).

The chamber offset d is never fitted: a common scale of d and of the chambers' length
differences leaves every marker where it is, so markers cannot tell it (the report says so).
The dead lengths are the base arm's too (the last one is the tip marker's offset along z).

After a first fit, a parameter the data cannot determine (no data moves it, or the
posterior SD is more than half its prior SD) is held at the base arm's value and the fit is
repeated; each remaining parameter gets an SD from the Jacobian at the solution, scaled by
the residual variance.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import Any

import numpy as np

from armctl.analysis.identify_data import Captures
from armctl.errors import InputError
from armctl.model import plain
from armctl.model.arm import Arm
from armctl.model.calibration import Curve
from armctl.model.plain import chamber_curves

NOISE_MM = 0.5  # the data's assumed per-axis SD, balancing priors against data
F_SCALE_MM = 1.0  # soft-L1: residuals beyond ~1 mm count less than quadratically
PRIOR = {  # prior SD per kind of parameter
    "rest": 5.0,
    "step": 15.0,
    "passive": 5.0,
    "angle": 10.0,
    "balloon": 0.3,
    "loss": 0.03,
    "marker": 10.0,
    "gravity": 1e-3,
}
TR_SOLVER = "lsmr"  # iterative trust-region steps: half the time of the SVD, the same fit
HELD_RATIO = 0.5  # posterior SD above this fraction of the prior SD: not determined
# smoothness prior: SD of the change of a curve's slope from one knot interval to the next,
# relative for the actuated curves (of log slope: the built-in curves' slopes grow by a
# factor 1.2-2.1 per 10 kPa, SD 1 in log: weak), absolute for the passive ones; it only
# decides the shape between knots the data leave open (a level only a held-out group has)
SMOOTH_SD = {"step": 1.0, "passive": 0.2}  # step: of log(slope); passive: mm/kPa


@dataclass
class Param:
    name: str
    kind: str
    segment: int  # 0-based; -1 for the arm-wide gravity
    index: tuple[int, ...]  # where it goes (see ParamSpace.spec)
    base: float
    lo: float
    hi: float


@dataclass
class FitResult:
    arm: Arm
    spec: Any
    values: np.ndarray  # every parameter (held ones at the base value)
    sd: np.ndarray  # NaN for held parameters
    held: list[str]
    held_reasons: dict[str, str]
    names: list[str]
    rms_mm: float
    n_samples: int
    nfev: int
    seconds: float
    notes: list[str] = field(default_factory=list)


class ParamSpace:
    """The parameters of a base arm and the arm spec they make."""

    def __init__(self, base: Arm, gravity: bool, balloon_levels: Any = ()) -> None:
        """``balloon_levels``: pressures (kPa) added to the ballooning table's knots (where
        the data are dense: the swelling can rise steeply between the curves' knots)."""
        self.base = base
        self.params: list[Param] = []
        self.knots: list[np.ndarray] = []
        self.bknots: list[np.ndarray] = []
        self.base_curves: list[list[tuple[np.ndarray, np.ndarray]]] = []
        spec = base.spec
        for k, seg in enumerate(spec.segments):
            curves = chamber_curves(seg)
            acts = [Curve(c.actuated.pressure_kpa, c.actuated.length_mm) for c in curves]
            hi = min(a.hi for a in acts)
            knots = np.unique(np.concatenate([a.x[a.x <= hi] for a in acts]))
            self.knots.append(knots)
            pas = []
            for c, a in zip(curves, acts, strict=True):
                pv = (
                    Curve(c.passive.pressure_kpa, c.passive.length_mm)(knots)
                    if c.passive is not None
                    else np.full(knots.size, 1.0)
                )
                pas.append((a(knots), pv))
            self.base_curves.append(pas)
            s = f"s{k + 1}"
            for j in range(3):
                self._add(f"{s}.rest_c{j + 1}_mm", "rest", k, (j,), seg.rest_lengths_mm[j], 1.0)
            for j in range(3):
                av = pas[j][0]
                for i in range(1, knots.size):
                    self._add(
                        f"{s}.c{j + 1}.actuated_step_{knots[i]:g}kPa_mm",
                        "step",
                        k,
                        (j, i),
                        float(av[i] - av[i - 1]),
                        1e-3,
                    )
            for j in range(3):
                pv = pas[j][1]
                for i in range(1, knots.size):
                    self._add(
                        f"{s}.c{j + 1}.passive_{knots[i]:g}kPa_mm",
                        "passive",
                        k,
                        (j, i),
                        float(pv[i] - pv[0]),
                        -np.inf,
                    )
            for j in range(3):
                self._add(
                    f"{s}.angle_c{j + 1}_deg", "angle", k, (j,), seg.chamber_angles_deg[j], -np.inf
                )
            extra = np.asarray(list(balloon_levels), dtype=float)
            bk = np.unique(np.concatenate([knots, extra[(extra > 0) & (extra < hi)]]))
            self.bknots.append(bk)
            bv = (
                Curve(seg.ballooning.pressure_kpa, seg.ballooning.offset_mm)(bk)
                / seg.chamber_offset_mm
                if seg.ballooning is not None
                else np.ones(bk.size)
            )
            for i in range(1, bk.size):
                self._add(
                    f"{s}.ballooning_step_{bk[i]:g}kPa",
                    "balloon",
                    k,
                    (i,),
                    float(max(bv[i] - bv[i - 1], 0.0)),
                    0.0,
                )
            bl = seg.ballooning
            lv = (
                Curve(bl.pressure_kpa, bl.length_loss)(bk)
                if bl is not None and bl.length_loss is not None
                else np.zeros(bk.size)
            )
            top = 0.9 / (bk.size - 1)  # bounded steps: lambda stays below 0.9 (lengths > 0)
            for i in range(1, bk.size):
                self._add(
                    f"{s}.length_loss_step_{bk[i]:g}kPa",
                    "loss",
                    k,
                    (i,),
                    min(float(max(lv[i] - lv[i - 1], 0.0)), top),
                    0.0,
                    top,
                )
            off = seg.marker_offset_mm or [0.0, 0.0, 0.0]
            for j, ax in enumerate("xyz"):
                self._add(f"{s}.marker_{ax}_mm", "marker", k, (j,), off[j], -np.inf)
        self.gravity = gravity
        sag = getattr(spec, "gravity_sag", None)
        self.sag_dir = list(sag.direction) if sag is not None else [0.0, 0.0, -1.0]
        self.sag_base = float(sag.per_mm2) if sag is not None else 0.0
        if gravity:
            # signed along the base arm's direction (default -z): negative sags the other way
            self._add("gravity_per_mm2", "gravity", -1, (), self.sag_base, -np.inf)

    def _add(
        self, name: str, kind: str, seg: int, index: tuple, base: float, lo: float,
        hi: float = np.inf,
    ) -> None:
        self.params.append(Param(name, kind, seg, index, float(base), lo, hi))

    @property
    def names(self) -> list[str]:
        return [p.name for p in self.params]

    def step_pairs(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(a, b, h_a, h_b): neighbouring actuated steps of every chamber and their knot
        intervals (the log-slope smoothness prior compares a / h_a with b / h_b)."""
        at = {(p.kind, p.segment, p.index): i for i, p in enumerate(self.params)}
        a, b, ha, hb = [], [], [], []
        for k, kn in enumerate(self.knots):
            h = np.diff(kn)
            for j in range(3):
                for i in range(2, kn.size):
                    a.append(at[("step", k, (j, i))])
                    b.append(at[("step", k, (j, i - 1))])
                    ha.append(h[i - 1])
                    hb.append(h[i - 2])
        return np.array(a, int), np.array(b, int), np.array(ha), np.array(hb)

    def smoothness(self) -> np.ndarray:
        """Rows S with S @ values = the change of slope between neighbouring knot intervals
        of every chamber's passive curve, divided by its prior SD."""
        at = {(p.kind, p.segment, p.index): i for i, p in enumerate(self.params)}
        rows = []
        for k, kn in enumerate(self.knots):
            h = np.diff(kn)
            for kind in ("passive",):
                for j in range(3):
                    for i in range(2, kn.size):
                        r = np.zeros(len(self.params))
                        a, b = at[(kind, k, (j, i))], at[(kind, k, (j, i - 1))]
                        if kind == "step":  # slope_i = step_i / h_i
                            r[a] += 1.0 / h[i - 1]
                            r[b] -= 1.0 / h[i - 2]
                        else:  # slope_i = (v_i - v_{i-1}) / h_i, v_0 = 0
                            r[a] += 1.0 / h[i - 1]
                            r[b] -= 1.0 / h[i - 1] + 1.0 / h[i - 2]
                            if i >= 3:
                                r[at[(kind, k, (j, i - 2))]] += 1.0 / h[i - 2]
                        rows.append(r / SMOOTH_SD[kind])
        return np.array(rows).reshape(-1, len(self.params))

    def base_values(self) -> np.ndarray:
        return np.array([p.base for p in self.params])

    def prior_sd(self) -> np.ndarray:
        return np.array([PRIOR[p.kind] for p in self.params])

    def spec(self, values: np.ndarray) -> Any:
        """A plain arm spec (what :class:`Arm` reads) with these parameter values."""
        base = self.base.spec
        n = len(base.segments)
        rest = [list(map(float, s.rest_lengths_mm)) for s in base.segments]
        steps = [np.zeros((3, self.knots[k].size)) for k in range(n)]
        passive = [np.zeros((3, self.knots[k].size)) for k in range(n)]
        angles = [list(map(float, s.chamber_angles_deg)) for s in base.segments]
        balloon = [np.zeros(self.bknots[k].size) for k in range(n)]
        loss = [np.zeros(self.bknots[k].size) for k in range(n)]
        marker = [[0.0, 0.0, 0.0] for _ in range(n)]
        sag = self.sag_base
        for p, v in zip(self.params, values, strict=True):
            k, ix = p.segment, p.index
            if p.kind == "rest":
                rest[k][ix[0]] = float(v)
            elif p.kind == "step":
                steps[k][ix] = v
            elif p.kind == "passive":
                passive[k][ix] = v
            elif p.kind == "angle":
                angles[k][ix[0]] = float(v)
            elif p.kind == "balloon":
                balloon[k][ix[0]] = v
            elif p.kind == "loss":
                loss[k][ix[0]] = v
            elif p.kind == "marker":
                marker[k][ix[0]] = float(v)
            else:
                sag = float(v)
        segs = []
        for k, s in enumerate(base.segments):
            kn = [float(x) for x in self.knots[k]]
            per = []
            for j in range(3):
                a0 = float(self.base_curves[k][j][0][0])
                p0 = float(self.base_curves[k][j][1][0])
                act = a0 + np.cumsum(steps[k][j])
                per.append(
                    SimpleNamespace(
                        actuated=SimpleNamespace(pressure_kpa=kn, length_mm=act.tolist()),
                        passive=SimpleNamespace(
                            pressure_kpa=kn, length_mm=(p0 + passive[k][j]).tolist()
                        ),
                    )
                )
            d = float(s.chamber_offset_mm)
            ratio = 1.0 + np.cumsum(balloon[k])
            lam = np.cumsum(loss[k])
            ball = None
            if np.any(ratio != 1.0) or np.any(lam != 0.0):
                bk = [float(x) for x in self.bknots[k]]
                ball = SimpleNamespace(
                    pressure_kpa=bk,
                    offset_mm=(d * ratio).tolist(),
                    length_loss=lam.tolist() if np.any(lam != 0.0) else None,
                )
            segs.append(
                SimpleNamespace(
                    name=s.name,
                    chamber_offset_mm=d,
                    chamber_angles_deg=angles[k],
                    rest_lengths_mm=rest[k],
                    dead_length_mm=float(s.dead_length_mm),
                    calibration=None,
                    chamber_calibration=per,
                    ballooning=ball,
                    marker_offset_mm=marker[k] if any(marker[k]) else None,
                )
            )
        gs = (
            SimpleNamespace(per_mm2=sag, direction=self.sag_dir)
            if (self.gravity and sag != 0) or (not self.gravity and self.sag_base > 0)
            else None
        )
        return _Spec(base.name, getattr(base, "description", None), segs, gs)


class _Spec(SimpleNamespace):
    def __init__(self, name: str, description: Any, segments: list, gravity_sag: Any) -> None:
        super().__init__(
            name=name, description=description, segments=segments, gravity_sag=gravity_sag
        )

    def segment_names(self) -> list[str]:
        return plain.segment_names(self.segments)

    def chamber_names(self) -> list[str]:
        return plain.chamber_names(len(self.segments))


def predict_markers(arm: Arm, pressures_kpa: np.ndarray) -> np.ndarray:
    """(c, n_seg, 3) the arm's predicted marker points at each capture's pressures."""
    return np.asarray(arm.forward_pressures(np.atleast_2d(pressures_kpa)).marker_points_mm)


def fit(
    caps: Captures,
    space: ParamSpace,
    *,
    start: np.ndarray | None = None,
    free: np.ndarray | None = None,
    hold: bool = True,
    max_nfev: int = 60,
) -> FitResult:
    """Fit the free parameters (all but the held ones) to the captures' marker samples."""
    from scipy.optimize import least_squares  # lazy: scipy (~0.3 s), only for a fit

    t0 = time.perf_counter()
    base = space.base_values()
    prior = space.prior_sd()
    values = base.copy() if start is None else np.array(start, dtype=float)
    lo = np.array([p.lo for p in space.params])
    hi = np.array([p.hi for p in space.params])
    ok = np.isfinite(caps.samples_mm).all(axis=-1)  # (N, n_seg)
    meas = caps.samples_mm[ok]
    which = caps.sample_capture[:, None] * 0 + np.arange(ok.shape[1])  # marker of each
    rows = (caps.sample_capture[:, None].repeat(ok.shape[1], 1))[ok]
    mk = which[ok]
    p = caps.pressures_kpa
    nfev = [0]
    smooth = NOISE_MM * space.smoothness()
    sa, sb, ha, hb = space.step_pairs()
    cache: dict = {}
    # where a failed trial step's markers are put: far from every measured one
    caps_far = np.full(caps.samples_mm.shape[1:], 1e4)

    def residual(x: np.ndarray, idx: np.ndarray) -> np.ndarray:
        v = values.copy()
        v[idx] = x
        nfev[0] += 1
        try:
            pred = predict_markers(Arm(space.spec(v), "fit", curve_cache=cache), p)
        except InputError:  # a trial step far out (a chamber length <= 0): a cost to refuse
            pred = np.broadcast_to(caps_far, (p.shape[0],) + caps_far.shape)
        r = (pred[rows, mk] - meas).ravel()
        logs = NOISE_MM * (np.log(v[sa] / ha) - np.log(v[sb] / hb)) / SMOOTH_SD["step"]
        return np.concatenate([r, NOISE_MM * (x - base[idx]) / prior[idx], smooth @ v, logs])

    def run(idx: np.ndarray, x0: np.ndarray):
        x0 = np.clip(x0, lo[idx], hi[idx])
        x0 = np.where(x0 <= lo[idx], lo[idx] + 1e-9, x0)
        x0 = np.where(x0 >= hi[idx], hi[idx] - 1e-9, x0)
        return least_squares(
            residual,
            x0,
            args=(idx,),
            bounds=(lo[idx], hi[idx]),
            loss="soft_l1",
            f_scale=F_SCALE_MM,
            x_scale=prior[idx],
            max_nfev=max_nfev,
            xtol=1e-5,
            ftol=1e-6,
            tr_solver=TR_SOLVER,
        )

    n_data = meas.size
    free_mask = np.ones(base.size, bool) if free is None else np.array(free, bool)
    reasons: dict[str, str] = {}
    idx = np.flatnonzero(free_mask)
    sol = run(idx, values[idx])
    values[idx] = sol.x
    if hold:
        jd = sol.jac[:n_data]
        moved = np.linalg.norm(jd, axis=0) > 1e-9
        post = _posterior_sd(jd, sol.fun[:n_data], prior[idx])
        for j, i in enumerate(idx):
            if not moved[j]:
                reasons[space.params[i].name] = "no data exercises it"
            elif post[j] > HELD_RATIO * prior[i]:
                reasons[space.params[i].name] = (
                    f"not determined (SD {post[j]:.3g} against a prior SD of {prior[i]:g})"
                )
        held = np.array([space.params[i].name in reasons for i in idx])
        if held.any():
            free_mask[idx[held]] = False
            values[idx[held]] = base[idx[held]]
            idx = np.flatnonzero(free_mask)
            sol = run(idx, values[idx])
            values[idx] = sol.x
    jd = sol.jac[:n_data]
    post = _posterior_sd(jd, sol.fun[:n_data], prior[idx])
    sd = np.full(base.size, np.nan)
    sd[idx] = post
    spec = space.spec(values)
    arm = Arm(spec, "fit")
    pred = predict_markers(arm, p)
    res = np.linalg.norm(pred[rows, mk] - meas, axis=-1)
    return FitResult(
        arm=arm,
        spec=spec,
        values=values,
        sd=sd,
        held=[n for n in space.names if n in reasons],
        held_reasons=reasons,
        names=space.names,
        rms_mm=float(np.sqrt(np.mean(res**2))) if res.size else float("nan"),
        n_samples=int(ok.sum()),
        nfev=nfev[0],
        seconds=time.perf_counter() - t0,
    )


def _posterior_sd(jd: np.ndarray, r: np.ndarray, prior: np.ndarray) -> np.ndarray:
    """SD of each parameter: (J^T J / s^2 + prior^-2)^-1 with s^2 the residual variance."""
    dof = max(r.size - jd.shape[1], 1)
    s2 = max(float(r @ r) / dof, 1e-12)
    info = jd.T @ jd / s2 + np.diag((NOISE_MM / prior) ** 2 / NOISE_MM**2)
    try:
        cov = np.linalg.inv(info)
    except np.linalg.LinAlgError:
        cov = np.linalg.pinv(info)
    return np.sqrt(np.clip(np.diag(cov), 0.0, None))


# ------------------------------------------------------------------------------ validation
def folds(groups: list[str], k: int = 5) -> np.ndarray:
    """Fold of each capture (c,): whole groups go to one fold (round robin over the sorted
    group names), so no group is ever split."""
    names = sorted(set(groups))
    k = max(1, min(k, len(names)))
    of = {g: i % k for i, g in enumerate(names)}
    return np.array([of[g] for g in groups])


def tip_errors(arm: Arm, caps: Captures) -> np.ndarray:
    """(c,) distance of each capture's predicted tip from its mean measured tip (mm)."""
    mean = caps.mean_markers()[:, -1]
    pred = predict_markers(arm, caps.pressures_kpa)[:, -1]
    return np.linalg.norm(pred - mean, axis=-1)


def group_stats(errors: np.ndarray, groups: list[str]) -> dict[str, dict[str, Any]]:
    out: dict[str, dict[str, Any]] = {}
    g = np.array(groups)
    for name in dict.fromkeys(groups):
        e = errors[g == name]
        e = e[np.isfinite(e)]
        out[name] = {
            "mean_mm": float(e.mean()) if e.size else None,
            "p95_mm": float(np.percentile(e, 95)) if e.size else None,
            "max_mm": float(e.max()) if e.size else None,
            "n": int(e.size),
        }
    return out
