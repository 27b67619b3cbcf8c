"""Pressure -> chamber length calibration: monotone PCHIP curves, superposition, inverse.

Model (documented in docs/model.md and the built-in arm file). Per segment there are two
identified curves, both tables of (pressure_kpa, length_mm) starting at 0 kPa:

* ``actuated`` A(p): length of a chamber against its own pressure (strictly increasing),
* ``passive``  P(p): length of each *other* chamber of the segment against the pressure of
  the pressurised one (the paper pressurises one chamber and measures all three).

When several chambers of a segment are pressurised, the elongations superpose linearly:

    l_j = rest_j + [A(p_j) - A(0)] + sum_{k != j} [P(p_k) - P(0)]

Curves are interpolated with monotone piecewise-cubic Hermite interpolation (PCHIP,
Fritsch-Carlson with the Fritsch-Butland/Brodlie weighted harmonic mean slopes, the same
choice as scipy.interpolate.PchipInterpolator), so a monotone table gives a monotone, C1 curve
with no overshoot. Nothing is ever extrapolated: a pressure outside a chamber's table is an
:class:`~armctl.errors.OutOfRangeError` naming the chamber and the range.

The evaluator here is our own (not scipy) so one call over all chambers is a handful of numpy
operations: every curve's intervals are stored in one bank, shifted apart along the pressure
axis, and located with a single ``searchsorted``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from armctl.errors import InputError, OutOfRangeError
from armctl.model.plain import chamber_curves


def pchip_slopes(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Knot derivatives of the monotone PCHIP interpolant through (x, y)."""
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    h = np.diff(x)
    m = np.diff(y) / h
    n = x.size
    d = np.zeros(n)
    if n == 2:
        d[:] = m[0]
        return d
    # interior: weighted harmonic mean where the neighbouring slopes agree in sign, else 0
    m0, m1 = m[:-1], m[1:]
    h0, h1 = h[:-1], h[1:]
    w1 = 2.0 * h1 + h0
    w2 = h1 + 2.0 * h0
    same = (np.sign(m0) * np.sign(m1)) > 0
    with np.errstate(divide="ignore", invalid="ignore"):
        hm = (w1 + w2) / (w1 / m0 + w2 / m1)
    d[1:-1] = np.where(same, hm, 0.0)
    d[0] = _edge_slope(h[0], h[1], m[0], m[1])
    d[-1] = _edge_slope(h[-1], h[-2], m[-1], m[-2])
    return d


def _edge_slope(h0: float, h1: float, m0: float, m1: float) -> float:
    """One-sided three-point end slope, shape-preserving (as in scipy's PCHIP)."""
    d = ((2.0 * h0 + h1) * m0 - h0 * m1) / (h0 + h1)
    if np.sign(d) != np.sign(m0):
        return 0.0
    if np.sign(m0) != np.sign(m1) and abs(d) > abs(3.0 * m0):
        return 3.0 * m0
    return float(d)


def chamber_array(
    values: Any, names: Sequence[str], what: str, field: str, error: type[InputError]
) -> np.ndarray:
    """``values`` as floats with one entry per chamber (``names``, segment-major) on the last
    axis, or ``error`` naming ``what`` they are (``"pressures"``) and the shape they have."""
    a = np.asarray(values, dtype=float)
    if a.ndim == 0 or a.shape[-1] != len(names):
        raise error(
            f"expected {len(names)} {what} (segment-major {','.join(names)}), got shape {a.shape}",
            field=field,
        )
    return a


class _Knots:
    """What a curve on knots ``x`` (ascending) shares: its domain [lo, hi]."""

    x: np.ndarray

    @property
    def lo(self) -> float:
        return float(self.x[0])

    @property
    def hi(self) -> float:
        return float(self.x[-1])


class Curve(_Knots):
    """One monotone PCHIP curve y(x) on [x[0], x[-1]]; evaluation, derivative and inverse."""

    def __init__(self, x: Sequence[float], y: Sequence[float]) -> None:
        self.x = np.asarray(x, dtype=float)
        self.y = np.asarray(y, dtype=float)
        if self.x.ndim != 1 or self.x.size < 2 or self.x.shape != self.y.shape:
            raise ValueError("need matching 1-D tables of at least two points")
        if not np.all(np.diff(self.x) > 0):
            raise ValueError("x must be strictly increasing")
        self.d = pchip_slopes(self.x, self.y)
        h = np.diff(self.x)
        m = np.diff(self.y) / h
        d0, d1 = self.d[:-1], self.d[1:]
        # y = c0 + t (c1 + t (c2 + t c3)), t = x - x_k on interval k
        self.coef = np.stack(
            [self.y[:-1], d0, (3.0 * m - 2.0 * d0 - d1) / h, (d0 + d1 - 2.0 * m) / h**2], axis=-1
        )

    def on_knots(self, knots: np.ndarray) -> Pieces:
        """The same piecewise cubic re-expressed on a finer knot set (which must contain this
        curve's knots inside its span): exact Taylor shift of each piece."""
        knots = np.asarray(knots, dtype=float)
        k = np.clip(np.searchsorted(self.x, knots[:-1], side="right") - 1, 0, self.x.size - 2)
        d = knots[:-1] - self.x[k]
        c = self.coef[k]
        c0, c1, c2, c3 = c[:, 0], c[:, 1], c[:, 2], c[:, 3]
        coef = np.stack(
            [
                c0 + d * (c1 + d * (c2 + d * c3)),
                c1 + d * (2.0 * c2 + 3.0 * c3 * d),
                c2 + 3.0 * c3 * d,
                c3,
            ],
            axis=-1,
        )
        coef[d == 0.0] = c[d == 0.0]  # unchanged pieces stay bit-identical
        return Pieces(knots, coef, float(self.y[0]))

    def _interval(self, xv: np.ndarray) -> np.ndarray:
        k = np.searchsorted(self.x, xv, side="right") - 1
        return np.clip(k, 0, self.x.size - 2)

    def __call__(self, xv, nu: int = 0) -> np.ndarray:
        """Value (nu=0) or first derivative (nu=1). No range check: see :meth:`check`."""
        xv = np.asarray(xv, dtype=float)
        k = self._interval(xv)
        t = xv - self.x[k]
        c = self.coef[k]
        if nu == 0:
            return c[..., 0] + t * (c[..., 1] + t * (c[..., 2] + t * c[..., 3]))
        if nu == 1:
            return c[..., 1] + t * (2.0 * c[..., 2] + t * 3.0 * c[..., 3])
        raise ValueError("nu must be 0 or 1")

    def inverse(self, yv) -> np.ndarray:
        """x with y(x) = yv for a strictly increasing curve (yv inside [y[0], y[-1]]).

        Safeguarded Newton on the bracketing interval (bisection when Newton leaves the
        bracket); converges to a few ulp.
        """
        if not np.all(np.diff(self.y) > 0):
            raise ValueError("inverse needs a strictly increasing curve")
        yv = np.asarray(yv, dtype=float)
        k = np.clip(np.searchsorted(self.y, yv, side="right") - 1, 0, self.x.size - 2)
        a = np.zeros(yv.shape)
        b = self.x[k + 1] - self.x[k]
        c = self.coef[k]
        target = yv - c[..., 0]
        # start from the secant
        t = np.clip(target / (self.y[k + 1] - self.y[k]) * b, a, b)
        for _ in range(60):
            f = t * (c[..., 1] + t * (c[..., 2] + t * c[..., 3])) - target
            a = np.where(f < 0, t, a)
            b = np.where(f > 0, t, b)
            df = c[..., 1] + t * (2.0 * c[..., 2] + t * 3.0 * c[..., 3])
            with np.errstate(divide="ignore", invalid="ignore"):
                tn = t - f / df
            bad = ~((tn > a) & (tn < b)) | ~np.isfinite(tn)
            tn = np.where(bad, 0.5 * (a + b), tn)
            done = np.abs(tn - t) <= 4e-16 * (np.abs(self.x[k]) + np.abs(t) + 1e-300)
            t = tn
            if np.all(done | (f == 0)):
                break
        return self.x[k] + t


class Pieces(_Knots):
    """A piecewise cubic: knots ``x``, per-interval coefficients ``coef`` (t = x - x_k), and
    its value ``y0`` at the first knot (what elongations are measured from)."""

    def __init__(self, x: np.ndarray, coef: np.ndarray, y0: float) -> None:
        self.x = np.asarray(x, dtype=float)
        self.coef = np.asarray(coef, dtype=float)
        self.y = np.array([y0])


_GRIDS: dict[bytes, tuple[float, int, np.ndarray]] = {}


def _cell_grid(x: np.ndarray) -> tuple[float, int, np.ndarray]:
    """(cell size, cell count, each cell's first interval) of a knot set: a function of the
    knots alone, so kept per knot set (the identification fit builds thousands of arms whose
    curves differ in values on the same knots)."""
    key = x.tobytes()
    hit = _GRIDS.get(key)
    if hit is not None:
        return hit
    h = float(np.min(np.diff(x)))
    lo, hi = float(x[0]), float(x[-1])
    ncell = int(np.ceil((hi - lo) / h)) + 1
    starts = lo + h * np.arange(ncell)
    local = np.clip(np.searchsorted(x, starts, side="right") - 1, 0, x.size - 2)
    if len(_GRIDS) > 1024:
        _GRIDS.clear()
    _GRIDS[key] = (h, ncell, local)
    return h, ncell, local


class CurveBank:
    """Many curves evaluated at once: ``eval(values)`` with values[..., i] on curve ``ids[i]``.

    All curves' intervals live in one table. The interval of a value is found in O(1): a
    per-curve uniform cell grid (cell = the curve's smallest knot spacing, so a cell holds at
    most one knot) maps the value to a candidate interval, corrected by at most one step
    each way. Values must already be inside their curve's range (see ``check_pressures``).
    """

    def __init__(
        self, curves: Sequence[Curve | Pieces], ids: Sequence[int], zero_at_origin: bool
    ) -> None:
        self.curves = list(curves)
        self.ids = np.asarray(ids, dtype=np.intp)
        x0s: list[Any] = []
        x1s: list[Any] = []
        coefs: list[Any] = []
        luts: list[Any] = []
        first = 0
        lut_start, cell_lo, cell_inv, cell_max = [], [], [], []
        for c in self.curves:
            nint = c.x.size - 1
            x0s.append(c.x[:-1])
            x1 = c.x[1:].copy()
            x1[-1] = np.inf  # the last interval is closed on the right (x == hi belongs to it)
            x1s.append(x1)
            co = c.coef.copy()
            if zero_at_origin:
                co[:, 0] -= c.y[0]  # deltas from the 0 kPa value
            coefs.append(co)
            h, ncell, local = _cell_grid(c.x)
            lut_start.append(sum(len(u) for u in luts))
            luts.append(local + first)
            cell_lo.append(c.lo)
            cell_inv.append(1.0 / h)
            cell_max.append(ncell - 1)
            first += nint
        self.x0 = np.concatenate(x0s)
        self.x1 = np.concatenate(x1s)
        coef = np.concatenate(coefs)
        self.c0, self.c1, self.c2, self.c3 = (np.ascontiguousarray(coef[:, j]) for j in range(4))
        self.lut = np.concatenate(luts).astype(np.intp)
        self.col_lut = np.asarray(lut_start, dtype=np.intp)[self.ids]
        self.col_lo = np.asarray(cell_lo)[self.ids]
        self.col_inv = np.asarray(cell_inv)[self.ids]
        self.col_max = np.asarray(cell_max, dtype=np.intp)[self.ids]
        self.lo = np.array([self.curves[i].lo for i in self.ids])
        self.hi = np.array([self.curves[i].hi for i in self.ids])

    def interval(self, v: np.ndarray) -> np.ndarray:
        cell = ((v - self.col_lo) * self.col_inv).astype(np.intp)
        np.clip(cell, 0, self.col_max, out=cell)
        # np.take: the same elements as fancy indexing, several times faster on 2-D indices
        k = np.take(self.lut, cell + self.col_lut)
        k += v >= np.take(self.x1, k)  # a knot inside the cell, or rounding just below a knot
        k -= v < np.take(self.x0, k)  # rounding just above a knot
        return k

    def eval(self, v: np.ndarray, derivative: bool = False):
        k = self.interval(v)
        return self.poly(k, v - np.take(self.x0, k), derivative)

    def poly(self, k: np.ndarray, t: np.ndarray, derivative: bool = False):
        """Value (and slope) on intervals ``k`` at offsets ``t`` from their left knots."""
        c1, c2, c3 = np.take(self.c1, k), np.take(self.c2, k), np.take(self.c3, k)
        y = np.take(self.c0, k) + t * (c1 + t * (c2 + t * c3))
        if not derivative:
            return y
        return y, c1 + t * (2.0 * c2 + t * (3.0 * c3))


def _chamber_pieces(cal: Any, cache: dict | None) -> tuple[Curve, Pieces, Pieces]:
    """(actuated curve, its pieces, the passive pieces) of one chamber's curve set."""
    key = None
    if cache is not None:
        pas = cal.passive
        key = (
            tuple(cal.actuated.pressure_kpa),
            tuple(cal.actuated.length_mm),
            None if pas is None else (tuple(pas.pressure_kpa), tuple(pas.length_mm)),
        )
        hit = cache.get(key)
        if hit is not None:
            return hit
    a = Curve(cal.actuated.pressure_kpa, cal.actuated.length_mm)
    if cal.passive is not None:
        p = Curve(cal.passive.pressure_kpa, cal.passive.length_mm)
    else:  # passive chambers keep their length
        p = Curve([0.0, a.hi], [1.0, 1.0])
    # both curves on one knot set (the union within the calibrated range), so one interval
    # lookup per chamber serves the actuated and the passive curve
    knots = np.union1d(a.x, p.x[p.x <= a.hi])
    out = (a, a.on_knots(knots), p.on_knots(knots))
    if cache is not None:
        if len(cache) > 4096:
            cache.clear()
        cache[key] = out
    return out


class ArmCalibration:
    """The pressure <-> length map of a whole arm (segment-major chambers)."""

    def __init__(self, config, curve_cache: dict | None = None) -> None:  # config: ArmConfig
        """``curve_cache``: a dict kept by a caller that builds many arms differing in a few
        curves (the identification fit): built curves are reused by their tables."""
        self.n_segments = len(config.segments)
        self.n_chambers = 3 * self.n_segments
        self.names = config.chamber_names()
        act_pieces: list[Pieces] = []
        pas_pieces: list[Pieces] = []
        ids: list[int] = []
        self.actuated: list[Curve] = []  # per chamber (segment-major)
        rest = []
        for seg in config.segments:
            built: dict[int, int] = {}  # one curve set shared by chambers is built once
            for cal in chamber_curves(seg):
                at = built.get(id(cal))
                if at is None:
                    a, ap, pp = _chamber_pieces(cal, curve_cache)
                    at = built[id(cal)] = len(act_pieces)
                    act_pieces.append(ap)
                    pas_pieces.append(pp)
                    self.actuated.append(a)
                ids.append(at)
            rest += list(seg.rest_lengths_mm)
        self.curve_of = list(ids)  # chamber -> index into self.actuated
        self.rest_mm = np.array(rest)
        self.act_bank = CurveBank(act_pieces, ids, zero_at_origin=True)
        self.pas_bank = CurveBank(pas_pieces, ids, zero_at_origin=True)
        self.lo = np.array([self.actuated[i].lo for i in ids])
        self.hi = np.array([self.actuated[i].hi for i in ids])
        self.has_passive = any(
            c.passive is not None for s in config.segments for c in chamber_curves(s)
        )

    # -- checks -------------------------------------------------------------------------
    def check_pressures(self, p: np.ndarray, field: str = "pressures_kpa") -> np.ndarray:
        p = chamber_array(p, self.names, "pressures", field, OutOfRangeError)
        bad = ~(np.isfinite(p) & (p >= self.lo) & (p <= self.hi))
        if bad.any():
            idx = np.argwhere(bad)[0]
            ch = int(idx[-1])
            where = f" (configuration {tuple(int(i) for i in idx[:-1])})" if p.ndim > 1 else ""
            v = p[tuple(idx)]
            if not np.isfinite(v):
                raise OutOfRangeError(
                    f"{self.names[ch]} pressure {v} is not a finite number{where}", field=field
                )
            raise OutOfRangeError(
                f"{self.names[ch]} pressure {v:g} kPa is outside the calibrated "
                f"range {self.lo[ch]:g}..{self.hi[ch]:g} kPa{where}; the calibration is never "
                "extrapolated",
                field=field,
            )
        return p

    # -- forward ------------------------------------------------------------------------
    def _superpose(self, da: np.ndarray, dp: np.ndarray) -> np.ndarray:
        d3 = dp.reshape(dp.shape[:-1] + (self.n_segments, 3))
        seg_sum = d3[..., 0] + d3[..., 1] + d3[..., 2]
        return self.rest_mm + da + (seg_sum[..., None] - d3).reshape(dp.shape)

    def lengths(self, p: np.ndarray, check: bool = True) -> np.ndarray:
        """Chamber lengths (mm) from pressures (kPa), shape (..., n_chambers)."""
        if check:
            p = self.check_pressures(p)
        k = self.act_bank.interval(p)
        t = p - np.take(self.act_bank.x0, k)
        return self._superpose(self.act_bank.poly(k, t), self.pas_bank.poly(k, t))

    def lengths_and_jacobian(self, p: np.ndarray, check: bool = True):
        """(lengths, dl/dp) with dl/dp of shape (..., n_segments, 3, 3) (block diagonal)."""
        if check:
            p = self.check_pressures(p)
        k = self.act_bank.interval(p)
        t = p - np.take(self.act_bank.x0, k)
        ya, dya = self.act_bank.poly(k, t, derivative=True)
        yp, dyp = self.pas_bank.poly(k, t, derivative=True)
        lengths = self._superpose(ya, yp)
        shp = p.shape[:-1] + (self.n_segments, 3)
        da = dya.reshape(shp)
        dpas = dyp.reshape(shp)
        # block[j, k] = d l_j / d p_k: A'(p_j) on the diagonal, P'(p_k) off it
        block = np.broadcast_to(dpas[..., None, :], shp + (3,)).copy()
        i = np.arange(3)
        block[..., i, i] = da
        return lengths, block

    # -- inverse ------------------------------------------------------------------------
    def pressures(self, lengths: np.ndarray, tol_mm: float = 1e-9) -> np.ndarray:
        """Pressures (kPa) that give ``lengths`` (mm) under the superposition model.

        Solves the 3x3 system of each segment by Newton's method from the uncoupled
        inverse, clamped to the calibrated range; lengths that need a pressure outside the
        range raise OutOfRangeError naming the chamber.
        """
        lengths = np.asarray(lengths, dtype=float)
        if lengths.ndim == 0 or lengths.shape[-1] != self.n_chambers:
            raise OutOfRangeError(
                f"expected {self.n_chambers} lengths, got shape {lengths.shape}",
                field="lengths_mm",
            )
        if not np.all(np.isfinite(lengths)):
            raise OutOfRangeError("lengths must be finite", field="lengths_mm")
        # uncoupled start: invert each actuated curve on the clipped elongation
        p = np.empty(lengths.shape)
        of = np.asarray(self.curve_of)
        for c, a in enumerate(self.actuated):  # the chambers sharing a curve at once
            cols = np.flatnonzero(of == c)
            y = lengths[..., cols] - self.rest_mm[cols] + a.y[0]
            p[..., cols] = a.inverse(np.clip(y, a.y[0], a.y[-1]))
        shp = lengths.shape[:-1] + (self.n_segments, 3)
        for _ in range(50):
            lp, block = self.lengths_and_jacobian(p, check=False)
            r = lp - lengths
            if np.all(np.abs(r) <= tol_mm * 0.01):
                break
            step = np.linalg.solve(block, r.reshape(shp)[..., None])[..., 0].reshape(p.shape)
            p_new = np.clip(p - step, self.lo, self.hi)
            if np.array_equal(p_new, p):
                break
            p = p_new
        lp = self.lengths(p, check=False)
        err = np.abs(lp - lengths)
        if np.any(err > tol_mm):
            idx = tuple(int(i) for i in np.argwhere(err > tol_mm)[0])
            seg = idx[-1] // 3
            sl = slice(3 * seg, 3 * seg + 3)
            ps = p[idx[:-1]][sl]
            # name the chamber of that segment whose pressure ran into a bound
            at = np.flatnonzero((ps <= self.lo[sl]) | (ps >= self.hi[sl]))
            ch = 3 * seg + (int(at[0]) if at.size else idx[-1] % 3)
            want = ", ".join(f"{v:.6g}" for v in lengths[idx[:-1]][sl])
            where = f" (configuration {idx[:-1]})" if lengths.ndim > 1 else ""
            raise OutOfRangeError(
                f"segment {seg + 1} lengths [{want}] mm would need {self.names[ch]} outside "
                f"the calibrated range {self.lo[ch]:g}..{self.hi[ch]:g} kPa{where}; the "
                "calibration is never extrapolated",
                field="lengths_mm",
            )
        return p
