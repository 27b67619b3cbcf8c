"""One configuration in plain Python floats: the per-sample path and the IK inner loop.

numpy spends about a microsecond per call on tiny arrays, so a single configuration through
the vectorized kernels costs ~100 calls. This module evaluates exactly the same formulas
(same half-angle bending functions, same PCHIP pieces, same superposition, same Jacobian)
with the ``math`` module for ONE configuration; batches always go through the vectorized
kernels in :mod:`armctl.model.kinematics` and :mod:`armctl.model.calibration`. The tests
check both paths agree to ~1e-12 over random configurations.
"""

from __future__ import annotations

import math
from bisect import bisect_right

from armctl.model.kinematics import _A_SERIES, _B_SERIES, _SERIES_BELOW


class _Piecewise:
    """A PCHIP curve (:class:`~armctl.model.calibration.Pieces`) as Python lists, values
    relative to y(0) (the elongation)."""

    __slots__ = ("c0", "c1", "c2", "c3", "x", "xs")

    def __init__(self, curve, relative: bool = True) -> None:
        self.x = [float(v) for v in curve.x]
        self.xs = self.x[1:-1]  # interior knots for bisect
        co = curve.coef
        y0 = float(curve.y[0]) if relative else 0.0
        self.c0 = [float(v) - y0 for v in co[:, 0]]
        self.c1 = [float(v) for v in co[:, 1]]
        self.c2 = [float(v) for v in co[:, 2]]
        self.c3 = [float(v) for v in co[:, 3]]

    def value_slope(self, v: float) -> tuple[float, float]:
        k = bisect_right(self.xs, v)
        t = v - self.x[k]
        c1, c2, c3 = self.c1[k], self.c2[k], self.c3[k]
        return (self.c0[k] + t * (c1 + t * (c2 + t * c3)), c1 + t * (2.0 * c2 + t * (3.0 * c3)))

    def value(self, v: float) -> float:
        k = bisect_right(self.xs, v)
        t = v - self.x[k]
        return self.c0[k] + t * (self.c1[k] + t * (self.c2[k] + t * self.c3[k]))


def _bend(theta: float) -> tuple[float, float, float]:
    h = 0.5 * theta
    s = math.sin(h)
    q = s / h if h != 0.0 else 1.0
    return q * math.cos(h), 0.5 * q * q, 1.0 - 2.0 * s * s


def _bend_derivatives(theta: float, a: float, b: float) -> tuple[float, float]:
    t2 = theta * theta
    if theta < _SERIES_BELOW:
        ra = rb = 0.0
        for ca, cb in zip(_A_SERIES[::-1], _B_SERIES[::-1], strict=True):
            ra = ra * t2 + ca
            rb = rb * t2 + cb
        return float(ra), float(rb)
    return ((1.0 - b * t2) - a) / t2, (a - 2.0 * b) / t2


def _mm3(a, b):
    """3x3 matrix product of nested sequences."""
    a0, a1, a2 = a
    b0, b1, b2 = b
    return (
        (
            a0[0] * b0[0] + a0[1] * b1[0] + a0[2] * b2[0],
            a0[0] * b0[1] + a0[1] * b1[1] + a0[2] * b2[1],
            a0[0] * b0[2] + a0[1] * b1[2] + a0[2] * b2[2],
        ),
        (
            a1[0] * b0[0] + a1[1] * b1[0] + a1[2] * b2[0],
            a1[0] * b0[1] + a1[1] * b1[1] + a1[2] * b2[1],
            a1[0] * b0[2] + a1[1] * b1[2] + a1[2] * b2[2],
        ),
        (
            a2[0] * b0[0] + a2[1] * b1[0] + a2[2] * b2[0],
            a2[0] * b0[1] + a2[1] * b1[1] + a2[2] * b2[1],
            a2[0] * b0[2] + a2[1] * b1[2] + a2[2] * b2[2],
        ),
    )


def _highest(p, k: int) -> tuple[int, float]:
    """(chamber, pressure) of segment k's highest pressure: the first maximum, as numpy's
    argmax (the batch path's choice, so both paths take the same chamber's slope)."""
    i = 3 * k
    j, pm = 0, p[i]
    if p[i + 1] > pm:
        j, pm = 1, p[i + 1]
    if p[i + 2] > pm:
        j, pm = 2, p[i + 2]
    return j, pm


class SingleArm:
    """Pure-float model of one arm (built from an :class:`~armctl.model.arm.Arm`)."""

    def __init__(self, arm) -> None:
        g = arm.geometry
        cal = arm.calibration
        self.n = g.n_segments
        self.nc = 3 * self.n
        self.cm = [[[float(v) for v in row] for row in g.diff_to_u[k]] for k in range(self.n)]
        self.corr = [(float(g.mean_corr[k, 0]), float(g.mean_corr[k, 1])) for k in range(self.n)]
        self.to_arc = [[[float(v) for v in row] for row in g.to_arc[k]] for k in range(self.n)]
        self.dead = [float(v) for v in g.dead_mm]
        self.rest = [float(v) for v in cal.rest_mm]
        self.lo = [float(v) for v in cal.lo]
        self.hi = [float(v) for v in cal.hi]
        act = [_Piecewise(c) for c in cal.act_bank.curves]
        pas = [_Piecewise(c) for c in cal.pas_bank.curves]
        self.act = [act[i] for i in cal.curve_of]  # per chamber
        self.pas = [pas[i] for i in cal.curve_of]
        t = arm.terms
        self.active = t.active
        self.balloon: list[tuple[float, _Piecewise] | None] = [None] * self.n  # per segment
        for i, k in enumerate(t.balloon_segments):
            self.balloon[k] = (float(t.offset0[k]), _Piecewise(t.balloon_curves[i], False))
        self.has_balloon = bool(t.balloon_segments)
        self.loss: list[tuple[float, _Piecewise] | None] = [None] * self.n  # length loss
        for i, k in enumerate(t.loss_segments):
            self.loss[k] = (float(t.rest_mean[k]), _Piecewise(t.loss_curves[i], False))
        self.marker = [tuple(float(v) for v in row) for row in t.marker_mm]
        self.tip_offset = self.marker[-1] if t.has_markers else None
        self.sag = (t.sag_per_mm2, tuple(float(v) for v in t.sag_dir)) if t.has_sag else None

    # -- terms (armctl.model.terms) --------------------------------------------------------
    def scales(self, p, derivative: bool = False):
        """Per segment (scale d / d(p), d scale / d p_max, the argmax chamber) or None."""
        out: list = [None] * self.n
        for k, bl in enumerate(self.balloon):
            if bl is None:
                continue
            j, pm = _highest(p, k)
            d0, curve = bl
            dv, ddv = curve.value_slope(pm)
            sc = d0 / dv
            out[k] = (sc, -sc * ddv / dv, j)
        return out

    def _sag(self, x: float, y: float, z: float) -> tuple[float, float, float]:
        if self.sag is None:
            return x, y, z
        c, (gx, gy, gz) = self.sag
        al = x * gx + y * gy + z * gz
        ax, ay, az = x - al * gx, y - al * gy, z - al * gz
        s = c * (ax * ax + ay * ay + az * az)
        return x + s * gx, y + s * gy, z + s * gz

    # -- calibration -------------------------------------------------------------------
    def lengths(self, p) -> list[float]:
        out = []
        act, pas = self.act, self.pas
        for k in range(self.n):
            i = 3 * k
            p1, p2, p3 = p[i], p[i + 1], p[i + 2]
            q1, q2, q3 = pas[i].value(p1), pas[i + 1].value(p2), pas[i + 2].value(p3)
            r = self.rest
            out += [
                r[i] + act[i].value(p1) + q2 + q3,
                r[i + 1] + act[i + 1].value(p2) + q1 + q3,
                r[i + 2] + act[i + 2].value(p3) + q1 + q2,
            ]
        return out

    def effective_lengths(self, p) -> list[float]:
        """The lengths the kinematics take at pressures p: with the ballooning's length
        loss (armctl.model.terms), if any."""
        out = self.lengths(p)
        for k in range(self.n):
            if self.loss[k] is not None:
                self._shorten(out, p, k)
        return out

    def _shorten(self, out: list[float], p, k: int, block=None) -> None:
        """The ballooning's length loss on segment k's lengths (and slopes) in place."""
        loss = self.loss[k]
        assert loss is not None
        rest, curve = loss
        i = 3 * k
        j, pm = _highest(p, k)
        lam, dlam = curve.value_slope(pm)
        excess = (out[i] + out[i + 1] + out[i + 2]) / 3.0 - rest
        cut = lam * excess
        out[i] -= cut
        out[i + 1] -= cut
        out[i + 2] -= cut
        if block is not None:
            d = [lam * (block[0][c] + block[1][c] + block[2][c]) / 3.0 for c in range(3)]
            d[j] += dlam * excess
            for row in block:
                for c in range(3):
                    row[c] -= d[c]

    def lengths_and_slopes(self, p):
        """(effective lengths, per segment 3x3 d l / d p): with the length loss, if any."""
        out, blocks = [], []
        for k in range(self.n):
            a = [self.act[3 * k + j].value_slope(p[3 * k + j]) for j in range(3)]
            q = [self.pas[3 * k + j].value_slope(p[3 * k + j]) for j in range(3)]
            r = self.rest
            out += [
                r[3 * k] + a[0][0] + q[1][0] + q[2][0],
                r[3 * k + 1] + a[1][0] + q[0][0] + q[2][0],
                r[3 * k + 2] + a[2][0] + q[0][0] + q[1][0],
            ]
            blocks.append(
                [
                    [a[0][1], q[1][1], q[2][1]],
                    [q[0][1], a[1][1], q[2][1]],
                    [q[0][1], q[1][1], a[2][1]],
                ]
            )
            if self.loss[k] is not None:
                self._shorten(out, p, k, blocks[-1])
        return out, blocks

    # -- kinematics --------------------------------------------------------------------
    def _arc(self, ls, k: int) -> tuple[float, float, float]:
        l1, l2, l3 = ls[3 * k], ls[3 * k + 1], ls[3 * k + 2]
        d2, d3 = l2 - l1, l3 - l1
        cm = self.cm[k]
        ux = cm[0][0] * d2 + cm[0][1] * d3
        uy = cm[1][0] * d2 + cm[1][1] * d3
        length = (l1 + l2 + l3) / 3.0
        cx, cy = self.corr[k]
        if cx or cy:
            length = length + cx * ux + cy * uy
        return length, ux, uy

    def forward(self, ls, scales=None, markers: bool = True):
        """(tip, frames [n][4][4], kappa, phi, theta, length, markers [n][3] or None) for
        chamber lengths ls; ``scales``: :meth:`scales` of the pressures (ballooning)."""
        r00 = r11 = r22 = 1.0
        r01 = r02 = r10 = r12 = r20 = r21 = 0.0
        px = py = pz = 0.0
        frames, kap, phis, ths, lens = [], [], [], [], []
        for k in range(self.n):
            length, ux, uy = self._arc(ls, k)
            if scales is not None and scales[k] is not None:
                ux *= scales[k][0]
                uy *= scales[k][0]
            theta = math.sqrt(ux * ux + uy * uy)
            a, b, cz = _bend(theta)
            dead = self.dead[k]
            m = length * b + dead * a
            tx, ty, tz = ux * m, uy * m, length * a + dead * cz
            s00, s01, s02 = 1.0 - b * ux * ux, -b * ux * uy, a * ux
            s11, s12 = 1.0 - b * uy * uy, a * uy
            s10, s20, s21, s22 = s01, -s02, -s12, cz
            px, py, pz = (
                px + r00 * tx + r01 * ty + r02 * tz,
                py + r10 * tx + r11 * ty + r12 * tz,
                pz + r20 * tx + r21 * ty + r22 * tz,
            )
            r00, r01, r02, r10, r11, r12, r20, r21, r22 = (
                r00 * s00 + r01 * s10 + r02 * s20,
                r00 * s01 + r01 * s11 + r02 * s21,
                r00 * s02 + r01 * s12 + r02 * s22,
                r10 * s00 + r11 * s10 + r12 * s20,
                r10 * s01 + r11 * s11 + r12 * s21,
                r10 * s02 + r11 * s12 + r12 * s22,
                r20 * s00 + r21 * s10 + r22 * s20,
                r20 * s01 + r21 * s11 + r22 * s21,
                r20 * s02 + r21 * s12 + r22 * s22,
            )
            frames.append(
                [
                    [r00, r01, r02, px],
                    [r10, r11, r12, py],
                    [r20, r21, r22, pz],
                    [0.0, 0.0, 0.0, 1.0],
                ]
            )
            kap.append(theta / length)
            phis.append(math.atan2(uy, ux))
            ths.append(theta)
            lens.append(length)
        if not self.active:
            return [px, py, pz], frames, kap, phis, ths, lens, None
        if not markers:  # the tip marker only
            f, (ox, oy, oz) = frames[-1], self.marker[-1]
            tip = self._sag(
                f[0][3] + f[0][0] * ox + f[0][1] * oy + f[0][2] * oz,
                f[1][3] + f[1][0] * ox + f[1][1] * oy + f[1][2] * oz,
                f[2][3] + f[2][0] * ox + f[2][1] * oy + f[2][2] * oz,
            )
            return list(tip), frames, kap, phis, ths, lens, None
        points = []
        for f, (ox, oy, oz) in zip(frames, self.marker, strict=True):
            points.append(
                list(
                    self._sag(
                        f[0][3] + f[0][0] * ox + f[0][1] * oy + f[0][2] * oz,
                        f[1][3] + f[1][0] * ox + f[1][1] * oy + f[1][2] * oz,
                        f[2][3] + f[2][0] * ox + f[2][1] * oy + f[2][2] * oz,
                    )
                )
            )
        return list(points[-1]), frames, kap, phis, ths, lens, points

    def tip_and_jacobian(self, ls, blocks=None, scales=None):
        """(tip [3], J [3][nc]) with respect to lengths, or to pressures given the
        calibration slope blocks (and the ballooning ``scales`` of the pressures)."""
        n = self.n
        seg = []
        arcs0 = []
        for k in range(n):
            length, ux, uy = self._arc(ls, k)
            arcs0.append((ux, uy))
            if scales is not None and scales[k] is not None:
                ux *= scales[k][0]
                uy *= scales[k][0]
            theta = math.sqrt(ux * ux + uy * uy)
            a, b, cz = _bend(theta)
            big_a, big_b = _bend_derivatives(theta, a, b)
            dead = self.dead[k]
            m = length * b + dead * a
            rot = (
                (1.0 - b * ux * ux, -b * ux * uy, a * ux),
                (-b * ux * uy, 1.0 - b * uy * uy, a * uy),
                (-a * ux, -a * uy, cz),
            )
            seg.append(
                (
                    length,
                    ux,
                    uy,
                    a,
                    b,
                    big_a,
                    big_b,
                    dead,
                    m,
                    rot,
                    (ux * m, uy * m, length * a + dead * cz),
                )
            )
        # backward: vn[k] = tip of segments k+1.. in the end frame of segment k
        vn = [None] * n
        v = (0.0, 0.0, 0.0) if self.tip_offset is None else self.tip_offset
        for k in range(n - 1, -1, -1):
            vn[k] = v
            rot, t = seg[k][9], seg[k][10]
            v = (
                t[0] + rot[0][0] * v[0] + rot[0][1] * v[1] + rot[0][2] * v[2],
                t[1] + rot[1][0] * v[0] + rot[1][1] * v[1] + rot[1][2] * v[2],
                t[2] + rot[2][0] * v[0] + rot[2][1] * v[1] + rot[2][2] * v[2],
            )
        tip = list(v)
        jac = [[0.0] * self.nc for _ in range(3)]
        q = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
        for k in range(n):
            length, ux, uy, a, b, big_a, big_b, dead, m, rot, _t = seg[k]
            vx, vy, vz = vn[k]
            w = ux * vx + uy * vy
            g = length * big_b + dead * big_a
            e = length * big_a - dead * a
            gg = g + big_a * vz - big_b * w
            awb = a * vz - b * w
            ez = e - big_a * w - a * vz
            loc = (
                (b * ux, m + ux * ux * gg + awb - b * ux * vx, ux * uy * gg - b * ux * vy),
                (b * uy, ux * uy * gg - b * uy * vx, m + uy * uy * gg + awb - b * uy * vy),
                (a, ux * ez - a * vx, uy * ez - a * vy),
            )
            ta = self.to_arc[k]
            sc = None if scales is None else scales[k]
            # base-frame derivative wrt (L, ux, uy), then wrt the three chamber lengths
            qloc = _mm3(q, loc)
            if sc is None:
                dl = _mm3(qloc, ta)
            else:  # u = scale * u_0(l): d/d u_0 = scale * d/d u
                s0 = sc[0]
                dl = _mm3(tuple((r[0], r[1] * s0, r[2] * s0) for r in qloc), ta)
            if blocks is not None:
                dl = _mm3(dl, blocks[k])
            for i in range(3):
                jac[i][3 * k : 3 * k + 3] = dl[i]
            if blocks is not None and sc is not None:  # the scale's own d / d p_max
                ux0, uy0 = arcs0[k]
                c = 3 * k + sc[2]
                for i in range(3):
                    jac[i][c] += sc[1] * (qloc[i][1] * ux0 + qloc[i][2] * uy0)
            q = _mm3(q, rot)
        if self.sag is not None:
            c, g = self.sag
            al = tip[0] * g[0] + tip[1] * g[1] + tip[2] * g[2]
            across = [tip[i] - al * g[i] for i in range(3)]
            row = [sum(across[i] * jac[i][c_] for i in range(3)) for c_ in range(self.nc)]
            jac = [
                [jac[i][c_] + 2.0 * c * g[i] * row[c_] for c_ in range(self.nc)] for i in range(3)
            ]
            tip = list(self._sag(*tip))
        return tip, jac

    def tip_and_jacobian_pressures(self, p):
        ls, blocks = self.lengths_and_slopes(p)
        if self.has_balloon:
            return self.tip_and_jacobian(ls, blocks, self.scales(p))
        return self.tip_and_jacobian(ls, blocks)

    def tip_pressures(self, p) -> list[float]:
        if self.has_balloon:
            return self.forward(self.effective_lengths(p), self.scales(p), markers=False)[0]
        return self.forward(self.lengths(p), markers=False)[0]
