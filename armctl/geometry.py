"""Rigid-transform math on stacks of matrices (numpy), shared by the Foxglove builders and
the prediction messages: one implementation, so a single pose and a batch of poses give
bit-identical numbers.

    quaternions(m)      (n, >=3, >=3) rotation parts -> (n, 4) unit quaternions x, y, z, w
    relative(a, b)      (n, 4, 4) rigid transforms -> inv(a) @ b, unrolled
"""

from __future__ import annotations

import numpy as np


def quaternions(m: np.ndarray) -> np.ndarray:
    """Unit quaternions (x, y, z, w) of the rotation parts of (n, >=3, >=3) matrices, with
    one canonical sign (w >= 0). Returns (n, 4)."""
    m = np.asarray(m, dtype=float)
    m00, m01, m02 = m[:, 0, 0], m[:, 0, 1], m[:, 0, 2]
    m10, m11, m12 = m[:, 1, 0], m[:, 1, 1], m[:, 1, 2]
    m20, m21, m22 = m[:, 2, 0], m[:, 2, 1], m[:, 2, 2]
    e = ((m00, m01, m02), (m10, m11, m12), (m20, m21, m22))
    tr = m00 + m11 + m22
    out = np.empty((len(m), 4))
    c1 = tr > 0.0
    c2 = ~c1 & (m00 > m11) & (m00 > m22)
    c3 = ~c1 & ~c2 & (m11 > m22)
    c4 = ~(c1 | c2 | c3)
    with np.errstate(all="ignore"):
        if c1.all():  # every rotation below 180 degrees (an arm's): no row selection
            s = np.sqrt(tr + 1.0) * 2.0
            out[:, 3] = 0.25 * s
            out[:, 0] = (m21 - m12) / s
            out[:, 1] = (m02 - m20) / s
            out[:, 2] = (m10 - m01) / s
        elif c1.any():
            i = c1
            s = np.sqrt(tr[i] + 1.0) * 2.0
            out[i, 3] = 0.25 * s
            out[i, 0] = (m21[i] - m12[i]) / s
            out[i, 1] = (m02[i] - m20[i]) / s
            out[i, 2] = (m10[i] - m01[i]) / s
        # otherwise from the largest diagonal element k: one formula with the axes renamed
        # (a < b the other two, (p, q) = (k + 1, k + 2) mod 3 the cyclic pair)
        for k, a, b, i in ((0, 1, 2, c2), (1, 0, 2, c3), (2, 0, 1, c4)):
            if i.any():
                p, q = (k + 1) % 3, (k + 2) % 3
                s = np.sqrt(1.0 + e[k][k][i] - e[a][a][i] - e[b][b][i]) * 2.0
                out[i, 3] = (e[q][p][i] - e[p][q][i]) / s
                out[i, k] = 0.25 * s
                out[i, a] = (e[k][a][i] + e[a][k][i]) / s
                out[i, b] = (e[k][b][i] + e[b][k][i]) / s
        x, y, z, w = out[:, 0], out[:, 1], out[:, 2], out[:, 3]
        n = np.sqrt(x * x + y * y + z * z + w * w)
        n = np.where(w < 0.0, -n, n)
        return out / n[:, None]


def relative(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """inv(a) @ b for (n, 4, 4) stacks of rigid transforms: R = Ra^T Rb, t = Ra^T (tb - ta)."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    r = np.zeros(a.shape)
    d = [b[:, i, 3] - a[:, i, 3] for i in range(3)]
    for i in range(3):
        for j in range(3):
            r[:, i, j] = a[:, 0, i] * b[:, 0, j] + a[:, 1, i] * b[:, 1, j] + a[:, 2, i] * b[:, 2, j]
        r[:, i, 3] = a[:, 0, i] * d[0] + a[:, 1, i] * d[1] + a[:, 2, i] * d[2]
    r[:, 3, 3] = 1.0
    return r
