"""The limits a compiled protocol is held to, and the warnings it earns.

:func:`check_drafts` checks every draft at nominal timing (docs/protocols.md has the rules):
which steps may follow a closed loop, durations of at least one sample, every commanded
pressure within ``limits.max_pressure_kpa`` and the arm's calibrated range, and every change
except venting within ``limits.max_step_kpa`` and the slew limit in force (:class:`SlewLimit`).
Nothing is clamped: a violation is an InputError naming the field that caused it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from armctl.errors import InputError
from armctl.protocol import chambers as ch
from armctl.protocol.drafts import Draft, StepInfo, n_samples
from armctl.protocol.protocol_file import ProtocolFile
from armctl.yamlio import Loc

DEFAULT_MAX_PRESSURE_KPA = 100.0
#: A commanded pressure within this fraction of its interlock limit earns a warning.
INTERLOCK_MARGIN = 0.05


def max_pressure(pf: ProtocolFile, shape: ch.ChamberShape, rig: Any) -> np.ndarray:
    """Per chamber: ``limits.max_pressure_kpa`` (default 100 kPa), within its regulator's range."""
    loc: Loc = ("limits", "max_pressure_kpa")
    try:
        pmap = ch.parse_pressure_map(pf.model.limits.max_pressure_kpa, loc, "max_pressure_kpa")
        vals = ch.resolve_pressure_map(pmap, shape, loc)
    except ch.SpecError as e:
        raise pf.error(e.message, e.loc) from None
    lim = np.full(shape.n_chambers, DEFAULT_MAX_PRESSURE_KPA)
    for c, (v, _) in vals.items():
        lim[c] = v
    reg = np.asarray(rig.max_kpa(), dtype=float)[: shape.n_chambers]
    for c in range(shape.n_chambers):
        if lim[c] <= 0:
            raise pf.error(
                f"max_pressure_kpa for {shape.name(c)} must be above 0", vals.get(c, (0, loc))[1]
            )
        if lim[c] > reg[c]:
            model = getattr(rig.channels[c], "resolved_model", "regulator")
            raise pf.error(
                f"max_pressure_kpa {lim[c]:g} kPa for {shape.name(c)} is above the range of its "
                f"regulator ({model}: {reg[c]:g} kPa, rig {getattr(rig, 'source', '?')})",
                vals.get(c, (0, loc))[1],
            )
    return lim


@dataclass(frozen=True)
class SlewLimit:
    """The slew limit in force: the protocol's ``limits.max_slew_kpa_s``, else the rig's
    ``default_max_slew_kpa_s``."""

    kpa_s: float
    source: str  # "protocol" | "rig"
    rig: str  # the rig file (or "built-in")

    def name(self) -> str:
        if self.source == "protocol":
            return f"limits.max_slew_kpa_s ({self.kpa_s:g} kPa/s)"
        return (
            f"the rig's default slew limit ({self.kpa_s:g} kPa/s, default_max_slew_kpa_s of "
            f"rig {self.rig}; the protocol sets no limits.max_slew_kpa_s)"
        )


def slew_limit(pf: ProtocolFile, rig: Any) -> SlewLimit:
    src = str(getattr(rig, "source", "?"))
    if pf.model.limits.max_slew_kpa_s is not None:
        return SlewLimit(float(pf.model.limits.max_slew_kpa_s), "protocol", src)
    v = rig.default_max_slew_kpa_s
    if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v) or v <= 0:
        raise InputError(
            f"must be a number of kPa/s above 0, got {v!r}",
            file=None if src == "built-in" else src,
            field="default_max_slew_kpa_s",
        )
    return SlewLimit(float(v), "rig", src)


@dataclass(frozen=True)
class Bounds:
    """What every draft is checked against."""

    max_kpa: np.ndarray  # limits.max_pressure_kpa per chamber
    lo: np.ndarray  # the arm's calibrated range per chamber
    hi: np.ndarray
    arm_source: str
    slew: SlewLimit


def check_drafts(
    pf: ProtocolFile,
    steps: Sequence[StepInfo],
    names: Sequence[str],
    rate: float,
    drafts: list[Draft],
    bounds: Bounds,
) -> None:
    """Check every draft (and set its ``n_nominal``); the first violation is an InputError."""
    after_goto = False  # a closed loop ends at pressures known only at run time
    for d in drafts:
        after_goto = _check_order(pf, steps, d, after_goto)
        d.n_nominal = _nominal_samples(pf, d, rate)
        _check_range(pf, names, d, steps[d.step_index].loc, bounds)
        if d.kind not in ("vent", "goto"):  # a goto is rate-limited by its controller at run time
            _check_change(pf, names, d, rate, bounds.slew)


def _check_order(pf: ProtocolFile, steps: Sequence[StepInfo], d: Draft, after_goto: bool) -> bool:
    """Only goto, path or vent after a closed loop; returns whether ``d`` leaves one open."""
    if after_goto and d.kind not in ("goto", "vent"):
        raise pf.error(
            "only goto, path or vent steps may follow a goto or path step (where a closed "
            "loop ends is known only at run time)",
            steps[d.step_index].loc,
        )
    return d.kind == "goto" or (after_goto and not (d.kind == "vent" and not d.end.any()))


def _nominal_samples(pf: ProtocolFile, d: Draft, rate: float) -> int:
    """The draft's samples at nominal timing (at least one)."""
    if d.duration_s is None:
        return 1
    n = n_samples(d.duration_s, rate, d.ceil_samples)
    if n < 1:
        raise pf.error(
            f"{d.duration_s:g} s is shorter than one sample ({1 / rate:g} s at {rate:g} Hz)",
            d.loc,
        )
    return n


def _check_range(
    pf: ProtocolFile, names: Sequence[str], d: Draft, step_loc: Loc, bounds: Bounds
) -> None:
    """Every end pressure within max_pressure_kpa and (unless 0) the calibrated range."""
    max_kpa, lo, hi = bounds.max_kpa, bounds.lo, bounds.hi
    for c in range(len(d.end)):
        v = float(d.end[c])
        vloc = d.value_locs.get(c, step_loc)
        if v > max_kpa[c] + 1e-9:
            raise pf.error(
                f"{names[c]} would be commanded {v:g} kPa, above limits.max_pressure_kpa "
                f"({max_kpa[c]:g} kPa)",
                vloc,
            )
        if v != 0.0 and (v < lo[c] - 1e-9 or v > hi[c] + 1e-9):
            raise pf.error(
                f"{names[c]} would be commanded {v:g} kPa, outside the arm's calibrated "
                f"range {lo[c]:g}..{hi[c]:g} kPa (arm {bounds.arm_source})",
                vloc,
            )


def _check_change(
    pf: ProtocolFile, names: Sequence[str], d: Draft, rate: float, slew: SlewLimit
) -> None:
    """The change per sample within max_step_kpa and the slope within the slew limit (a
    ``set`` jump up to max_step_kpa is accepted whatever the slew limit)."""
    limits = pf.model.limits
    delta = np.abs(d.end - d.start)
    step = delta / d.n_nominal
    slope = step * rate
    for c in np.flatnonzero(delta > 1e-12):
        c = int(c)
        where = d.value_locs.get(c, d.loc) if d.kind == "set" else d.loc
        if limits.max_step_kpa is not None and step[c] > limits.max_step_kpa + 1e-9:
            raise pf.error(
                f"{names[c]} changes by {step[c]:g} kPa in one sample ({d.kind} from "
                f"{d.start[c]:g} to {d.end[c]:g} kPa), above limits.max_step_kpa "
                f"({limits.max_step_kpa:g} kPa)",
                where,
            )
        if slope[c] > slew.kpa_s * (1 + 1e-9) and not (
            d.kind == "set" and limits.max_step_kpa is not None
        ):
            how = (
                f"a jump of {delta[c]:g} kPa in one sample ({1 / rate:g} s)"
                if d.kind == "set"
                else f"{delta[c]:g} kPa in {d.n_nominal / rate:g} s"
            )
            raise pf.error(
                f"{names[c]} slews at {slope[c]:g} kPa/s ({how}), above {slew.name()}",
                where,
            )


def warnings(names: Sequence[str], drafts: list[Draft], max_kpa: np.ndarray, rig: Any) -> list[str]:
    """Near the interlock, below a regulator's set range, ending pressurised."""
    out: list[str] = []
    if not drafts:
        return out
    peak = np.max(np.stack([d.end for d in drafts]), axis=0)
    for c in range(len(peak)):
        if peak[c] > 0 and peak[c] >= max_kpa[c] * (1 - INTERLOCK_MARGIN):
            out.append(
                f"{names[c]} is commanded up to {peak[c]:g} kPa, within "
                f"{INTERLOCK_MARGIN:.0%} of its interlock limit {max_kpa[c]:g} kPa: "
                "measured overshoot or noise may abort the run"
            )
    try:
        rmin = np.asarray(rig.min_kpa(), dtype=float)[: len(peak)]
    except Exception:  # noqa: BLE001 - a rig without min_kpa simply gets no such warning
        rmin = np.zeros(len(peak))
    low = set()
    for d in drafts:
        for c in np.flatnonzero((d.end > 0) & (d.end < rmin)):
            low.add(int(c))
    for c in sorted(low):
        out.append(
            f"{names[c]} is commanded between 0 and {rmin[c]:g} kPa, below its regulator's "
            "set range: the regulator vents there"
        )
    last = drafts[-1].end
    if np.any(last != 0):
        held = ", ".join(f"{names[c]}={last[c]:g}" for c in np.flatnonzero(last))
        out.append(
            f"the protocol ends pressurised ({held} kPa); the runner vents every chamber at the end"
        )
    return out


def slew_warning(slew: SlewLimit) -> list[str]:
    if slew.source == "protocol":
        return []
    return [
        f"the protocol sets no limits.max_slew_kpa_s: every command is held to the rig's "
        f"default slew limit of {slew.kpa_s:g} kPa/s (default_max_slew_kpa_s, rig {slew.rig})"
    ]
