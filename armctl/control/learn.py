"""What the loop learns, kept: an arm file corrected by the observed (pressure, tip) pairs.

Every iteration of a closed loop observes one pair: the mean measured pressures and the mean
measured tip. :func:`fit_geometry` fits, per segment, the dead length (the rigid section after
the bend: a tip marker beyond the end cap or a longer end piece looks like one) and the chamber
offset d (how far a pressure difference bends the segment: ballooning raises it) to those
pairs by Levenberg-Marquardt with a finite-difference Jacobian, regularised towards the
current values (one session sees only a few nearby points: the prior keeps what the data
cannot tell apart where it was). :func:`learn_arm` writes the corrected arm file (atomically,
validated by loading it back), so the next open-loop prediction starts closer.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from armctl.analysis.calibration_fit import write_arm_yaml
from armctl.model import Arm
from armctl.model.schema import ArmConfig

#: prior scale per parameter kind: a change of this size costs as much as 1 mm of residual
PRIOR_MM = {"dead_length_mm": 3.0, "chamber_offset_mm": 1.0}


def _params(arm: Any) -> tuple[list[tuple[int, str]], np.ndarray]:
    keys = [(i, k) for i in range(arm.n_segments) for k in PRIOR_MM]
    vals = [getattr(arm.config.segments[i], k) for i, k in keys]
    return keys, np.asarray(vals, dtype=float)


def arm_with(arm: Any, keys: list[tuple[int, str]], values: np.ndarray) -> Any:
    """A copy of ``arm`` with the given segment parameters replaced."""
    cfg = arm.config.model_dump(mode="json")
    for (i, k), v in zip(keys, values, strict=True):
        cfg["segments"][i][k] = float(v)
    return Arm(ArmConfig.model_validate(cfg), arm.source, arm.source_text)


def fit_geometry(
    arm: Any, pressures_kpa: np.ndarray, tips_mm: np.ndarray, iterations: int = 12
) -> tuple[Any, dict[str, Any]]:
    """(fitted Arm, report) for observations (n, n_ch) kPa -> (n, 3) mm."""
    lo, hi = arm.pressure_range_kpa()
    p = np.clip(np.asarray(pressures_kpa, dtype=float), lo, hi)
    y = np.asarray(tips_mm, dtype=float)
    keys, theta0 = _params(arm)
    scale = np.array([PRIOR_MM[k] for _, k in keys])
    floor = np.array([1e-3 if k == "dead_length_mm" else 1.0 for _, k in keys])

    def residual(theta: np.ndarray) -> np.ndarray:
        tips = arm_with(arm, keys, theta).tips_from_pressures(p)
        return np.concatenate([(tips - y).ravel(), (theta - theta0) / scale])

    theta = theta0.copy()
    r = residual(theta)
    rms0 = float(np.sqrt(np.mean(r[: y.size] ** 2 * 3)))
    mu = 1e-3
    for _ in range(iterations):
        jac = np.empty((r.size, theta.size))
        for j in range(theta.size):
            h = 1e-4 * max(1.0, abs(theta[j]))
            t2 = theta.copy()
            t2[j] += h
            jac[:, j] = (residual(t2) - r) / h
        a = jac.T @ jac
        g = jac.T @ r
        step = -np.linalg.solve(a + mu * np.diag(np.diag(a) + 1e-12), g)
        cand = np.maximum(theta + step, floor)
        rc = residual(cand)
        if rc @ rc < r @ r:
            theta, r, mu = cand, rc, mu * 0.3
            if np.max(np.abs(step)) < 1e-6:
                break
        else:
            mu *= 10.0
    rms1 = float(np.sqrt(np.mean(r[: y.size] ** 2 * 3)))
    changes = {
        f"segments[{i}].{k}": {"from": float(a), "to": round(float(b), 4)}
        for (i, k), a, b in zip(keys, theta0, theta, strict=True)
    }
    fitted = arm_with(arm, keys, np.round(theta, 4))
    return fitted, {
        "observations": int(len(y)),
        "rms_before_mm": rms0,
        "rms_after_mm": rms1,
        "changes": changes,
    }


def learn_arm(
    arm: Any,
    observations: list[tuple[np.ndarray, np.ndarray]],
    path: str | Path,
    force: bool = False,
) -> dict[str, Any]:
    """Fit ``observations`` [(pressures, tip), ...] and write the corrected arm file."""
    p = np.array([o[0] for o in observations])
    y = np.array([o[1] for o in observations])
    fitted, report = fit_geometry(arm, p, y)
    header = (
        f"{arm.config.name}, corrected by armctl goto --learn from {report['observations']} "
        f"observed (pressure, tip) pairs\n(tip rms {report['rms_before_mm']:.3f} mm before, "
        f"{report['rms_after_mm']:.3f} mm after); base arm: {arm.source}"
    )
    write_arm_yaml(path, fitted.config.model_dump(mode="json"), header, force=force)
    report["path"] = str(path)
    return report
