"""Independent oracles for the arm model tests (nothing here imports armctl.model.kinematics).

* ``ode_tip``: integrates the Cosserat-style backbone p' = R e3, R' = R [u]x with
  u = kappa (-sin phi, cos phi, 0) along each bending section (scipy solve_ivp, rtol 1e-12),
  then the straight dead section, segment after segment.
* ``expm_frames``: the matrix exponential of each section's twist (scipy.linalg.expm).
* ``arc_from_lengths``: paper eq. 7-9 written out literally (with atan2).
"""

from __future__ import annotations

import math
import os
import subprocess
import sys

import numpy as np
from scipy.integrate import solve_ivp
from scipy.linalg import expm

ALPHA = np.radians([90.0, 210.0, 330.0])


def arc_from_lengths(l1: float, l2: float, l3: float, d: float):
    """(kappa, phi, theta, L) from paper eq. 7-9 (atan2 for eq. 8)."""
    s = math.sqrt(max(l1 * l1 + l2 * l2 + l3 * l3 - l1 * l2 - l1 * l3 - l2 * l3, 0.0))
    kappa = 2.0 * s / ((l1 + l2 + l3) * d)
    theta = 2.0 * s / (3.0 * d)
    phi = math.atan2(l2 + l3 - 2.0 * l1, math.sqrt(3.0) * (l2 - l3))
    return kappa, phi, theta, (l1 + l2 + l3) / 3.0


def lengths_for(kappa: float, phi: float, length: float, d: float) -> np.ndarray:
    """facts.md: l_j = L (1 - kappa d cos(alpha_j - phi))."""
    return length * (1.0 - kappa * d * np.cos(ALPHA - phi))


def _hat(u):
    return np.array([[0.0, -u[2], u[1]], [u[2], 0.0, -u[0]], [-u[1], u[0], 0.0]])


def ode_tip(segments, rtol: float = 1e-12) -> tuple[np.ndarray, list[np.ndarray]]:
    """segments: [(kappa, phi, L, dead), ...] -> (tip (3,), [end frame 4x4 per segment])."""
    p = np.zeros(3)
    r = np.eye(3)
    frames = []
    for kappa, phi, length, dead in segments:
        u = kappa * np.array([-math.sin(phi), math.cos(phi), 0.0])
        uh = _hat(u)

        def rhs(_s, y, uh=uh):
            rr = y[3:].reshape(3, 3)
            return np.concatenate([rr[:, 2], (rr @ uh).ravel()])

        sol = solve_ivp(
            rhs,
            (0.0, length),
            np.concatenate([p, r.ravel()]),
            method="DOP853",
            rtol=rtol,
            atol=1e-13,
        )
        y = sol.y[:, -1]
        p, r = y[:3], y[3:].reshape(3, 3)
        p = p + dead * r[:, 2]
        t = np.eye(4)
        t[:3, :3], t[:3, 3] = r, p
        frames.append(t)
    return p, frames


def expm_frames(segments) -> list[np.ndarray]:
    """End frames by expm of the twist [[u^, e3], [0, 0]] * L, then Trans_z(dead)."""
    t = np.eye(4)
    out = []
    for kappa, phi, length, dead in segments:
        u = kappa * np.array([-math.sin(phi), math.cos(phi), 0.0])
        xi = np.zeros((4, 4))
        xi[:3, :3] = _hat(u)
        xi[2, 3] = 1.0
        dz = np.eye(4)
        dz[2, 3] = dead
        t = t @ expm(xi * length) @ dz
        out.append(t.copy())
    return out


def eq2(phi: float, theta: float, kappa: float) -> np.ndarray:
    """Paper eq. 2 literally (undefined at kappa = 0)."""
    c, s = math.cos, math.sin
    r = 1.0 / kappa
    return np.array(
        [
            [
                c(phi) ** 2 * c(theta) + s(phi) ** 2,
                c(phi) * s(phi) * (c(theta) - 1),
                c(phi) * s(theta),
                r * c(phi) * (1 - c(theta)),
            ],
            [
                c(phi) * s(phi) * (c(theta) - 1),
                s(phi) ** 2 * c(theta) + c(phi) ** 2,
                s(phi) * s(theta),
                r * s(phi) * (1 - c(theta)),
            ],
            [-c(phi) * s(theta), -s(phi) * s(theta), c(theta), r * s(theta)],
            [0, 0, 0, 1],
        ]
    )


def armctl(*args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    """Run ``python -m armctl ...`` in a fresh process."""
    py = os.environ.get("ARMCTL_TEST_PYTHON", sys.executable)
    return subprocess.run(
        [py, "-m", "armctl", *args], capture_output=True, text=True, timeout=timeout
    )


def one_line_error(stderr: str) -> str:
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, stderr
    assert "Traceback" not in stderr
    return lines[0]


TWO_SEG_YAML = """\
name: test-arm
segments:
  - chamber_offset_mm: 10.0
    rest_lengths_mm: [80.0, 80.0, 80.0]
    dead_length_mm: 5.0
    calibration:
      actuated:
        pressure_kpa: [0, 20, 40, 60]
        length_mm: [80.0, 84.0, 92.0, 110.0]
      passive:
        pressure_kpa: [0, 20, 40, 60]
        length_mm: [80.0, 80.4, 81.2, 83.0]
  - chamber_offset_mm: 9.0
    rest_lengths_mm: [90.0, 90.0, 90.0]
    dead_length_mm: 8.0
    calibration:
      actuated:
        pressure_kpa: [0, 30, 60]
        length_mm: [90.0, 99.0, 130.0]
"""
