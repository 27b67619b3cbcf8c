"""Piecewise-constant-curvature kinematics (paper eq. 2-9, conventions of facts.md section 2).

Pure, vectorized numpy over any leading batch shape; the only Python loops run over segments.

Per segment (chambers at angles alpha_j, offset d from the centre line):

* linear, singularity-free arc coordinates from chamber lengths l = (l1, l2, l3):
  ``l_j = L - d (u_x cos alpha_j + u_y sin alpha_j)``; for the default 90/210/330 deg this is
  u_x = (l2 - l3) / (sqrt(3) d), u_y = (l2 + l3 - 2 l1) / (3 d), L = mean(l).
  theta = hypot(u_x, u_y) (eq. 9), phi = atan2(u_y, u_x) (eq. 8 with atan2), kappa = theta/L
  (eq. 7). phi points to the centre of curvature: a pressurised chamber bends away from itself.
* bending transform, exact at kappa = 0: with K = [[0,0,u_x],[0,0,u_y],[-u_x,-u_y,0]],
  R = I + a K + b K^2, p = L (b u_x, b u_y, a), a = sin(theta)/theta, b = (1-cos theta)/theta^2.
  Evaluated through the half angle h = theta/2: q = sin(h)/h (1 at h = 0), a = q cos(h),
  b = q^2/2 (= 0.5 sinc(theta/2pi)^2), cos(theta) = 1 - 2 sin(h)^2: no 1 - cos cancellation,
  no epsilon, full relative accuracy down to theta = 0. This equals eq. 2 =
  Rz(phi) Ry(theta) Rz(-phi) (no twist) wherever eq. 2 is defined.
* segment transform = bend * Trans_z(dead) (eq. 3-4); the arm = product over segments (eq. 5).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True)
class Geometry:
    """Per-segment constants, arrays of shape (n_segments, ...)."""

    offset_mm: np.ndarray  # (n,) d
    dead_mm: np.ndarray  # (n,)
    angles_rad: np.ndarray  # (n, 3)
    diff_to_u: np.ndarray  # (n, 2, 2): [u_x, u_y] = C @ [l2 - l1, l3 - l1]
    mean_corr: np.ndarray  # (n, 2): L = mean(l) + d (u_x cbar + u_y sbar)
    to_arc: np.ndarray  # (n, 3, 3): [L, u_x, u_y] = G @ l (the same map, linear)
    from_arc: np.ndarray  # (n, 3, 3): l = G^-1 @ [L, u_x, u_y]

    @property
    def n_segments(self) -> int:
        return int(self.offset_mm.shape[0])

    @classmethod
    def build(cls, offsets_mm, dead_mm, angles_deg) -> Geometry:
        d = np.asarray(offsets_mm, dtype=float)
        dead = np.asarray(dead_mm, dtype=float)
        al = np.radians(np.asarray(angles_deg, dtype=float)).reshape(-1, 3)
        c, s = np.cos(al), np.sin(al)
        # exact zeros for the symmetric default angles (cos 90 deg etc. are not exact in floats)
        c = np.where(np.abs(c) < 1e-15, 0.0, c)
        s = np.where(np.abs(s) < 1e-15, 0.0, s)
        n = d.size
        # l_j - l_1 = -d [(c_j - c_1) u_x + (s_j - s_1) u_y], j = 2, 3
        m = np.stack(
            [
                np.stack([c[:, 1] - c[:, 0], s[:, 1] - s[:, 0]], -1),
                np.stack([c[:, 2] - c[:, 0], s[:, 2] - s[:, 0]], -1),
            ],
            axis=-2,
        )
        diff_to_u = np.linalg.inv(-d[:, None, None] * m)
        cbar, sbar = c.mean(axis=1), s.mean(axis=1)
        cbar = np.where(np.abs(cbar) < 1e-15, 0.0, cbar)
        sbar = np.where(np.abs(sbar) < 1e-15, 0.0, sbar)
        mean_corr = d[:, None] * np.stack([cbar, sbar], -1)
        from_arc = np.empty((n, 3, 3))
        from_arc[:, :, 0] = 1.0
        from_arc[:, :, 1] = -d[:, None] * c
        from_arc[:, :, 2] = -d[:, None] * s
        to_arc = np.linalg.inv(from_arc)
        return cls(d, dead, al, diff_to_u, mean_corr, to_arc, from_arc)


# ------------------------------------------------------------------------------------------
# chamber lengths <-> arc parameters


def arc_coordinates(lengths: np.ndarray, geom: Geometry):
    """(L, u_x, u_y), each (..., n_seg), from chamber lengths (..., 3 n_seg).

    Differences l2 - l1, l3 - l1 are taken first, so equal lengths give exactly u = 0.
    """
    lengths = np.asarray(lengths, dtype=float)
    ls = lengths.reshape(lengths.shape[:-1] + (geom.n_segments, 3))
    l1, l2, l3 = ls[..., 0], ls[..., 1], ls[..., 2]
    d2 = l2 - l1
    d3 = l3 - l1
    cm = geom.diff_to_u
    ux = cm[:, 0, 0] * d2 + cm[:, 0, 1] * d3
    uy = cm[:, 1, 0] * d2 + cm[:, 1, 1] * d3
    mean = (l1 + l2 + l3) / 3.0
    length = mean + geom.mean_corr[:, 0] * ux + geom.mean_corr[:, 1] * uy
    return length, ux, uy


def arc_parameters(lengths: np.ndarray, geom: Geometry):
    """(kappa_per_mm, phi_rad, theta_rad, length_mm), each (..., n_seg): paper eq. 7-9."""
    length, ux, uy = arc_coordinates(lengths, geom)
    theta = np.sqrt(ux * ux + uy * uy)
    phi = np.arctan2(uy, ux)
    return theta / length, phi, theta, length


def lengths_from_arc(kappa, phi, length, geom: Geometry) -> np.ndarray:
    """Chamber lengths (..., 3 n_seg) from arc parameters (each (..., n_seg))."""
    kappa, phi, length = np.broadcast_arrays(
        np.asarray(kappa, float), np.asarray(phi, float), np.asarray(length, float)
    )
    theta = kappa * length
    ux = theta * np.cos(phi)
    uy = theta * np.sin(phi)
    arc = np.stack([length, ux, uy], axis=-1)  # (..., n_seg, 3)
    ls = np.einsum("sij,...sj->...si", geom.from_arc, arc)
    return ls.reshape(ls.shape[:-2] + (3 * geom.n_segments,))


# ------------------------------------------------------------------------------------------
# bending functions


def bend_coefficients(theta: np.ndarray):
    """(a, b, cos theta) with a = sin(theta)/theta, b = (1 - cos theta)/theta^2, exact at 0."""
    q, ch, sh = _half_angle(theta)
    return q * ch, 0.5 * q * q, 1.0 - 2.0 * sh * sh


# Taylor coefficients of A = a'(theta)/theta and B = b'(theta)/theta in powers of theta^2
def _series(offset: int, n: int = 6) -> np.ndarray:
    return np.array(
        [(-1) ** (j + 1) * (2 * j + 2) / math.factorial(2 * j + offset) for j in range(n)]
    )


_A_SERIES = _series(3)  # a'(t)/t = sum (-1)^(j+1) (2j+2) t^2j / (2j+3)!
_B_SERIES = _series(4)  # b'(t)/t = sum (-1)^(j+1) (2j+2) t^2j / (2j+4)!
_SERIES_BELOW = 0.3


def _horner(coef: np.ndarray, x: np.ndarray) -> np.ndarray:
    out = np.full_like(x, coef[-1])
    for c in coef[-2::-1]:
        out = out * x + c
    return out


def bend_derivatives(theta: np.ndarray, a: np.ndarray, b: np.ndarray):
    """A = a'(theta)/theta and B = b'(theta)/theta (smooth, finite at 0).

    Closed forms A = (cos theta - a)/theta^2, B = (a - 2 b)/theta^2 cancel badly near 0, so
    below 0.3 rad the Taylor series is used instead (both accurate to ~1e-15 relative).
    """
    t2 = theta * theta
    small = theta < _SERIES_BELOW
    if not small.any():
        cos_t = 1.0 - b * t2
        return (cos_t - a) / t2, (a - 2.0 * b) / t2
    ts = np.where(small, 1.0, theta)
    t2s = ts * ts
    cos_t = 1.0 - b * t2  # = cos(theta)
    a_closed = (cos_t - a) / t2s
    b_closed = (a - 2.0 * b) / t2s
    a_ser = _horner(_A_SERIES, t2)
    b_ser = _horner(_B_SERIES, t2)
    return np.where(small, a_ser, a_closed), np.where(small, b_ser, b_closed)


# ------------------------------------------------------------------------------------------
# forward kinematics


def segment_transforms(length, ux, uy, geom: Geometry) -> np.ndarray:
    """Homogeneous transforms bend * Trans_z(dead), shape (..., n_seg, 4, 4)."""
    t2 = np.asarray(ux * ux + uy * uy)
    q, ch = _half_angle_sq(t2)
    a = q * ch
    b = 0.5 * q * q
    cz = 1.0 - b * t2
    dead = geom.dead_mm
    m = length * b + dead * a
    shp = np.shape(length) + (4, 4)
    t = np.zeros(shp)
    bux, buy = b * ux, b * uy
    t[..., 0, 0] = 1.0 - bux * ux
    t[..., 0, 1] = -bux * uy
    t[..., 0, 2] = a * ux
    t[..., 1, 0] = t[..., 0, 1]
    t[..., 1, 1] = 1.0 - buy * uy
    t[..., 1, 2] = a * uy
    t[..., 2, 0] = -t[..., 0, 2]
    t[..., 2, 1] = -t[..., 1, 2]
    t[..., 2, 2] = cz
    t[..., 0, 3] = ux * m
    t[..., 1, 3] = uy * m
    t[..., 2, 3] = length * a + dead * cz
    t[..., 3, 3] = 1.0
    return t


def chain(transforms: np.ndarray) -> np.ndarray:
    """Cumulative products T1, T1 T2, ... over the segment axis (..., n_seg, 4, 4)."""
    out = np.empty_like(transforms)
    out[..., 0, :, :] = transforms[..., 0, :, :]
    for k in range(1, transforms.shape[-3]):
        out[..., k, :, :] = out[..., k - 1, :, :] @ transforms[..., k, :, :]
    return out


def frames_from_lengths(lengths: np.ndarray, geom: Geometry) -> np.ndarray:
    length, ux, uy = arc_coordinates(lengths, geom)
    return chain(segment_transforms(length, ux, uy, geom))


def _half_angle(theta: np.ndarray):
    """(q, cos h, sin h) at h = theta/2 with q = sin(h)/h, exactly 1 at h = 0."""
    h = 0.5 * theta
    s = np.sin(h)
    with np.errstate(invalid="ignore"):
        q = s / h  # exactly s/h; 0/0 at h == 0 is set to its limit 1 just below
    if np.ndim(q) == 0:
        q = np.float64(1.0) if h == 0.0 else q  # type: ignore[assignment]
    else:
        q[h == 0.0] = 1.0
    return q, np.cos(h), s


# sin(r)/r and cos(r) as polynomials in x = r^2, for r = theta/4 <= 1.58 (theta <= 2 pi): the
# truncation is below 2e-17 there; numpy's float64 sin/cos are scalar libm calls, these are a
# few dozen vectorized multiply-adds (about 2.5x faster) and share no branch at theta = 0.
_Q_POLY = tuple((-1) ** k / math.factorial(2 * k + 1) for k in range(11))
_C_POLY = tuple((-1) ** k / math.factorial(2 * k) for k in range(12))
_POLY_MAX_T2 = 40.0  # theta^2 bound of the polynomial path (theta <= 6.32 rad, ~2 pi)


def _terms(poly: tuple[float, ...], x_max: float) -> tuple[float, ...]:
    """The leading terms of an alternating series in x that leave out less than 1e-18 below
    x_max (the first term left out bounds the error): smaller angles, fewer terms."""
    for n in range(1, len(poly)):
        if abs(poly[n]) * x_max**n < 1e-18:
            return poly[:n]
    return poly


def _half_angle_sq(t2: np.ndarray):
    """(q, cos h) at h = theta/2 from theta^2, with q = sin(h)/h (exactly 1 at 0)."""
    t_max = float(t2.max()) if t2.size else 0.0
    if t_max > _POLY_MAX_T2:
        q, ch, _ = _half_angle(np.sqrt(t2))
        return q, ch
    x = t2 * (1.0 / 16.0)  # (theta/4)^2
    qp, cp = _terms(_Q_POLY, t_max / 16.0), _terms(_C_POLY, t_max / 16.0)
    q = np.full_like(x, qp[-1])
    for c in qp[-2::-1]:
        q *= x
        q += c
    cq = np.full_like(x, cp[-1])
    for c in cp[-2::-1]:
        cq *= x
        cq += c
    # double the angle: sin(2r)/(2r) = q cos r, cos(2r) = 1 - 2 sin(r)^2 = 1 - 2 x q^2
    ch = q * q
    ch *= x
    ch *= -2.0
    ch += 1.0
    q *= cq
    return q, ch


def _arc_row(lt: np.ndarray, k: int, geom: Geometry, exact: bool = False):
    """(L, u_x, u_y) of segment k, each (m,), from transposed chamber lengths lt (3 n_seg, m):
    :func:`arc_coordinates` on contiguous rows (``exact``: its very numbers; else the mean
    is a product by 1/3, which may differ in the last bit)."""
    l1, l2, l3 = lt[3 * k], lt[3 * k + 1], lt[3 * k + 2]
    d2 = l2 - l1
    d3 = l3 - l1
    c00, c01, c10, c11 = (float(v) for v in geom.diff_to_u[k].ravel())
    if c00 == -c01 and c10 == c11:  # symmetric chambers (the default angles)
        ux = (d2 - d3) * c00
        uy = (d2 + d3) * c10
    else:
        ux = c00 * d2 + c01 * d3
        uy = c10 * d2 + c11 * d3
    length = l1 + l2
    length += l3
    if exact:
        length /= 3.0
    else:
        length *= 1.0 / 3.0
    if geom.mean_corr[k, 0] or geom.mean_corr[k, 1]:
        length = length + geom.mean_corr[k, 0] * ux + geom.mean_corr[k, 1] * uy
    return length, ux, uy


def _bend_row(length: np.ndarray, ux: np.ndarray, uy: np.ndarray, dead: float):
    """(theta^2, a, b, cos theta, t_x, t_y, t_z) of one segment's rows (each (m,)): the
    bending functions and the end point of :func:`segment_transforms`, from theta^2."""
    t2 = ux * ux
    t2 += uy * uy
    q, ch = _half_angle_sq(t2)
    a = q * ch
    b = q * q
    b *= 0.5
    cz = b * t2
    np.subtract(1.0, cz, out=cz)  # = cos(theta), absolute accuracy ~1e-16
    m = length * b
    if dead:
        m += dead * a
    tz = length * a
    if dead:
        tz += dead * cz
    return t2, a, b, cz, ux * m, uy * m, tz


def segment_ends(lengths: np.ndarray, geom: Geometry) -> tuple[np.ndarray, np.ndarray]:
    """(arc, ends) of chamber lengths (..., 3 n_seg) without building a 4x4 frame:
    ``arc`` (4, n_seg, ...) holds L, u_x, u_y and theta^2 of each segment, ``ends``
    (..., n_seg, 3) the segment end points (after the dead sections) in the base frame.

    The closed form of :func:`segment_transforms` and :func:`chain` on contiguous rows (one
    (m,) array per coordinate): end_1 = t_1, end_k = end_(k-1) + Q_(k-1) t_k with Q_k = Q_(k-1)
    R_k, R = I + a K + b K^2 as 9 entries (its product is taken only for a third segment on).
    The same numbers as the frames' origins to rounding (~1e-13 mm)."""
    lengths = np.asarray(lengths, dtype=float)
    batch = lengths.shape[:-1]
    n = geom.n_segments
    lt = np.ascontiguousarray(lengths.reshape(-1, 3 * n).T)  # (3 n, m)
    m = lt.shape[1]
    arc = np.empty((4, n, m))
    ends = np.empty((n, 3, m))
    rot: list[Any] | None = None  # Q_(k-1) as 9 row-major entries (None: the identity)
    for k in range(n):
        length, ux, uy = _arc_row(lt, k, geom, exact=True)
        t2, a, b, cz, *t = _bend_row(length, ux, uy, float(geom.dead_mm[k]))
        if rot is None:
            ends[k] = t
        else:
            for i in range(3):
                v = rot[3 * i] * t[0]
                v += rot[3 * i + 1] * t[1]
                v += rot[3 * i + 2] * t[2]
                v += ends[k - 1, i]
                ends[k, i] = v
        if k < n - 1:  # the next segment's base rotation
            bux, buy, aux, auy = b * ux, b * uy, a * ux, a * uy
            r01 = -bux * uy
            r = [1.0 - bux * ux, r01, aux, r01, 1.0 - buy * uy, auy, -aux, -auy, cz]
            if rot is None:
                rot = r
            else:
                rot = [
                    rot[3 * i] * r[j] + rot[3 * i + 1] * r[3 + j] + rot[3 * i + 2] * r[6 + j]
                    for i in range(3)
                    for j in range(3)
                ]
        arc[0, k], arc[1, k], arc[2, k], arc[3, k] = length, ux, uy, t2
    return arc.reshape((4, n) + batch), ends.transpose(2, 0, 1).reshape(batch + (n, 3))


def _tips_block(
    lt: np.ndarray, geom: Geometry, scales: Any = None, tip_offset: Any = None, sag: Any = None
) -> np.ndarray:
    """Tips (3, m) from transposed chamber lengths lt (3 n_seg, m), row-contiguous.

    The same formulas as :func:`segment_transforms` and :func:`chain`, with the fewest
    array operations: no matrices, the chain folded from the tip down. ``scales``: per
    segment None or (m,) factors on the arc coordinates u (ballooning, armctl.model.terms);
    ``tip_offset``: a point (3,) in the last segment's end frame (the tip marker); ``sag``:
    (c, g) moves the tip along the unit vector g by c r^2, r its distance from the axis g.
    """
    n = geom.n_segments
    seg = []
    for k in range(n):
        length, ux, uy = _arc_row(lt, k, geom)
        if scales is not None and scales[k] is not None:
            ux = ux * scales[k]
            uy = uy * scales[k]
        _, a, b, cz, tx, ty, tz = _bend_row(length, ux, uy, float(geom.dead_mm[k]))
        seg.append((ux, uy, a, b, cz, tx, ty, tz))
    if tip_offset is None:
        ux, uy, a, b, cz, vx, vy, vz = seg[-1]
        first = n - 2
    else:  # start from the marker in the last end frame: v_n = offset
        ox, oy, oz = (float(v) for v in tip_offset)
        shape = np.shape(seg[-1][0])
        vx, vy, vz = np.full(shape, ox), np.full(shape, oy), np.full(shape, oz)
        first = n - 1
    # v_k = t_k + R_k v_{k+1}, with R v = v + a K v + b K^2 v
    for k in range(first, -1, -1):
        ux, uy, a, b, cz, tx, ty, tz = seg[k]
        w = ux * vx
        w += uy * vy
        g = a * vz
        g -= b * w
        vx += tx
        vx += ux * g
        vy += ty
        vy += uy * g
        vz *= cz
        vz += tz
        vz -= a * w
    out = np.empty((3,) + np.shape(vx))
    if sag is not None:
        c, (gx, gy, gz) = sag[0], (float(v) for v in sag[1])
        al = vx * gx + vy * gy + vz * gz
        ax, ay, az = vx - al * gx, vy - al * gy, vz - al * gz
        r2 = ax * ax
        r2 += ay * ay
        r2 += az * az
        r2 *= c
        vx += r2 * gx
        vy += r2 * gy
        vz += r2 * gz
    out[0], out[1], out[2] = vx, vy, vz
    return out


def tips_from_lengths(
    lengths: np.ndarray,
    geom: Geometry,
    block: int = 4096,
    scales: Any = None,
    tip_offset: Any = None,
    sag: Any = None,
) -> np.ndarray:
    """Tip positions (..., 3) only: no frames built, processed in cache-sized blocks.
    ``scales`` (per segment None or an array of the batch shape) and ``tip_offset``: see
    :func:`_tips_block`."""
    lengths = np.asarray(lengths, dtype=float)
    batch = lengths.shape[:-1]
    flat = lengths.reshape(-1, lengths.shape[-1])
    nrow = flat.shape[0]
    sc = None if scales is None else [None if v is None else np.ravel(v) for v in scales]
    if nrow <= block:
        return _tips_block(np.ascontiguousarray(flat.T), geom, sc, tip_offset, sag).T.reshape(
            batch + (3,)
        )
    out = np.empty((nrow, 3))
    for s in range(0, nrow, block):
        part = None if sc is None else [None if v is None else v[s : s + block] for v in sc]
        out[s : s + block] = _tips_block(
            np.ascontiguousarray(flat[s : s + block].T), geom, part, tip_offset, sag
        ).T
    return out.reshape(batch + (3,))


def tip_jacobian_lengths(lengths: np.ndarray, geom: Geometry):
    """(tip (..., 3), d tip / d lengths (..., 3, 3 n_seg)), analytic.

    tip = P_k + Q_k (t_k + R_k v_{k+1}) where (Q_k, P_k) is the base frame of segment k and
    v_{k+1} the tip in the end frame of segment k; d tip/d q_k = Q_k (dt_k/dq + dR_k/dq v)
    for q_k = (L, u_x, u_y), then through the linear map (L, u_x, u_y) = G l.
    """
    lengths = np.asarray(lengths, dtype=float)
    length, ux, uy = arc_coordinates(lengths, geom)  # (..., n)
    tip, ja = tip_jacobian_arc(length, ux, uy, geom)
    jl = ja @ geom.to_arc  # (..., n, 3, 3): d tip / d (l1, l2, l3) of segment k
    n = geom.n_segments
    jac = np.swapaxes(jl, -3, -2).reshape(lengths.shape[:-1] + (3, 3 * n))
    return tip, jac


def tip_jacobian_arc(length, ux, uy, geom: Geometry, tip_offset: Any = None):
    """(tip (..., 3), d tip / d (L, u_x, u_y) of each segment (..., n_seg, 3, 3)), analytic;
    ``tip_offset``: the tip point (3,) in the last segment's end frame (default its origin)."""
    length, ux, uy = (np.asarray(v, dtype=float) for v in (length, ux, uy))
    t2 = ux * ux + uy * uy
    theta = np.sqrt(t2)
    q, ch, sh = _half_angle(theta)
    a = q * ch
    b = 0.5 * q * q
    cz = 1.0 - 2.0 * sh * sh
    big_a, big_b = bend_derivatives(theta, a, b)
    dead = geom.dead_mm
    n = geom.n_segments
    m = length * b + dead * a
    batch = length.shape[:-1]
    rot = np.empty(batch + (n, 3, 3))
    bux, buy = b * ux, b * uy
    aux, auy = a * ux, a * uy
    rot[..., 0, 0] = 1.0 - bux * ux
    rot[..., 0, 1] = rot[..., 1, 0] = -bux * uy
    rot[..., 0, 2] = aux
    rot[..., 1, 1] = 1.0 - buy * uy
    rot[..., 1, 2] = auy
    rot[..., 2, 0] = -aux
    rot[..., 2, 1] = -auy
    rot[..., 2, 2] = cz
    tvec = np.empty(batch + (n, 3, 1))
    tvec[..., 0, 0] = ux * m
    tvec[..., 1, 0] = uy * m
    tvec[..., 2, 0] = length * a + dead * cz
    # backward: vn[k] = tip of segments k+1.. in the end frame of segment k (0 for the last)
    vn = np.zeros(batch + (n, 3, 1))
    if tip_offset is not None:
        vn[..., n - 1, :, 0] = tip_offset
    for k in range(n - 2, -1, -1):
        vn[..., k, :, :] = tvec[..., k + 1, :, :] + rot[..., k + 1, :, :] @ vn[..., k + 1, :, :]
    tip = tvec[..., 0, :, :] + rot[..., 0, :, :] @ vn[..., 0, :, :]
    # forward: base rotation of each segment
    qb = np.empty(batch + (n, 3, 3))
    qb[..., 0, :, :] = np.eye(3)
    for k in range(1, n):
        qb[..., k, :, :] = qb[..., k - 1, :, :] @ rot[..., k - 1, :, :]
    vx, vy, vz = vn[..., 0, 0], vn[..., 1, 0], vn[..., 2, 0]
    w = ux * vx + uy * vy
    g = length * big_b + dead * big_a  # d m / d u = g u
    e = length * big_a - dead * a  # d t_z / d u = e u
    ga = big_a * vz - big_b * w  # common factor of the dR/du v terms
    awb = a * vz - b * w
    local = np.empty(batch + (n, 3, 3))  # columns: d/dL, d/du_x, d/du_y
    local[..., 0, 0] = bux
    local[..., 1, 0] = buy
    local[..., 2, 0] = a
    # d t/d u_x + d(R v)/d u_x
    uxx, uxy, uyy = ux * ux, ux * uy, uy * uy
    local[..., 0, 1] = m + uxx * (g + ga) + awb - bux * vx
    local[..., 1, 1] = uxy * (g + ga) - buy * vx
    local[..., 2, 1] = ux * (e - big_a * w - a * vz) - a * vx
    local[..., 0, 2] = uxy * (g + ga) - bux * vy
    local[..., 1, 2] = m + uyy * (g + ga) + awb - buy * vy
    local[..., 2, 2] = uy * (e - big_a * w - a * vz) - a * vy
    return tip[..., 0], qb @ local


def backbone_points(
    lengths: np.ndarray, geom: Geometry, points_per_segment: int = 16, frames: Any = None
):
    """Backbone polyline (..., n_points, 3): base, each bending arc sampled uniformly in
    arc length, then the end of each dead section. n_points = 1 + n_seg (points + 1).
    ``frames``: the segment end frames of these lengths when already computed."""
    lengths = np.asarray(lengths, dtype=float)
    length, ux, uy = arc_coordinates(lengths, geom)
    if frames is None:
        frames = chain(segment_transforms(length, ux, uy, geom))
    n = geom.n_segments
    batch = lengths.shape[:-1]
    k = max(int(points_per_segment), 1)
    out = np.empty(batch + (1 + n * (k + 1), 3))
    out[..., 0, :] = 0.0
    for i in range(n):
        at = 1 + i * (k + 1)
        seg = out[..., at : at + k, :]
        _arc_points(length[..., i], ux[..., i], uy[..., i], k, seg)
        if i > 0:  # into the base frame: R local + t for every point
            base = frames[..., i - 1, None, :, :]
            lx, ly, lz = seg[..., 0].copy(), seg[..., 1].copy(), seg[..., 2].copy()
            for r in range(3):
                v = base[..., r, 0] * lx
                v += base[..., r, 1] * ly
                v += base[..., r, 2] * lz
                v += base[..., r, 3]
                seg[..., r] = v
        out[..., at + k, :] = frames[..., i, :3, 3]
    return out


RECURRENCE_ROWS = 256  # from this many sections on, the points come from the recurrence


def _arc_points(length, ux, uy, k: int, out: np.ndarray) -> None:
    """The k points at arc fractions s = j/k (j = 1..k) of bending sections (L, u_x, u_y),
    each (...,), in their own base frame, into ``out`` (..., k, 3): L s^2 b(s theta) u and
    L s a(s theta), with a = sin(t)/t, b = (1 - cos t)/t^2 from theta^2 (no sin, cos, sqrt or
    division by theta; exact at theta = 0).

    Few sections (the runner's one sample): the bending functions at every s at once. Many
    (predict-only's batches): with g = theta / (2k), q_j = sin(j g) / (j g), c_j = cos(j g),
    the point is (u_x w, u_y w, L j q_j c_j / k) with w = L j^2 q_j^2 / (2 k^2) (sin(2 j g) =
    2 sin(j g) cos(j g), 1 - cos(2 j g) = 2 sin^2(j g)); q_1, c_1 from theta^2, the others
    from the angle-addition recurrence q_{j+1} = (j q_j c_1 + c_j q_1) / (j + 1), c_{j+1} =
    c_j c_1 - j g^2 q_j q_1: 2.3x faster on 4096 rows, a rounding error growing like j
    (about 1e-15 relative at j = 16; the two agree to 1e-12 mm, tested)."""
    t2 = ux * ux + uy * uy
    if np.size(t2) < RECURRENCE_ROWS:
        s = np.arange(1, k + 1) / k
        ts2 = np.asarray(t2)[..., None] * (s * s)  # (s theta)^2, (..., k)
        q, ch = _half_angle_sq(ts2)
        a = q * ch
        lbs = length[..., None] * s * (0.5 * q * q) * s  # (L s) b (s), b = (1 - cos) / t^2
        out[..., 0] = lbs * ux[..., None]
        out[..., 1] = lbs * uy[..., None]
        out[..., 2] = length[..., None] * s * a
        return
    q1, c1 = _half_angle_sq(np.asarray(t2 / (k * k)))  # at h = theta / (2k) = g
    g2 = t2 * (1.0 / (4 * k * k))
    qs = np.empty((k,) + np.shape(t2))  # q_j, c_j for j = 1..k (rows: contiguous writes)
    cs = np.empty_like(qs)
    qs[0], cs[0] = q1, c1
    for j in range(1, k):
        q, c = qs[j - 1], cs[j - 1]
        qs[j] = (j * q * c1 + c * q1) / (j + 1)
        cs[j] = c * c1 - j * g2 * q * q1
    jj = np.arange(1, k + 1, dtype=float).reshape((k,) + (1,) * np.ndim(t2))
    w = (length * (1.0 / (2 * k * k))) * (jj * jj) * (qs * qs)  # (k, ...)
    out[..., 0] = np.moveaxis(w * ux, 0, -1)
    out[..., 1] = np.moveaxis(w * uy, 0, -1)
    out[..., 2] = np.moveaxis(length * (jj / k) * qs * cs, 0, -1)
