"""The rig file: what regulator sits on each channel and how the board drives and reads it.

A rig file (YAML, unknown keys rejected, errors name file:line:column and field) lists one
entry per channel in segment-major chamber order, each optionally overriding ``defaults``::

    name: paper-rig
    defaults: {part: ITV0030-2BL, dac_bits: 12, monitor: {present: true, v_min: 1.0, v_max: 5.0}}
    channels: [{name: s1c1}, {name: s1c2}, ...]
    board: {baud: 115200, watchdog_ms: 500, banner_timeout_s: 3.0}
    sim: {tau_s: 0.15, noise_kpa: 0.2}
    default_max_slew_kpa_s: 100   # for protocols without limits.max_slew_kpa_s

``load_rig(None)`` returns the built-in rig (six ITV0030-2BL, 0-5 V input, 12-bit DAC,
1-5 V monitor read by a 12-bit ADC). Every field is documented in docs/hardware.md.
"""

from __future__ import annotations

import re
from importlib import resources
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, PrivateAttr, model_validator

from armctl.errors import InputError
from armctl.yamlio import loads_model, parse_yaml, read_yaml_file, validate_data

RegulatorModel = Literal["ITV0010", "ITV0030", "ITV0050"]
InputSignal = Literal["0-5V", "0-10V"]

#: Set-pressure range per regulator model (kPa), facts.md §3. Below the minimum the
#: regulator vents its output to 0 kPa.
REGULATOR_RANGES_KPA: dict[str, tuple[float, float]] = {
    "ITV0010": (0.0, 100.0),
    "ITV0030": (1.0, 500.0),
    "ITV0050": (1.0, 900.0),
}
_INPUT_V = {"0-5V": 5.0, "0-10V": 10.0}
_INPUT_DIGIT = {"2": "0-5V", "3": "0-10V"}
_PART_RE = re.compile(r"^(ITV00[135]0)-(\d)")

BUILTIN_RIG = "default_rig.yaml"


def _part_model(part: str | None) -> str | None:
    m = _PART_RE.match((part or "").upper())
    return m.group(1) if m else None


def _part_signal(part: str | None) -> str | None:
    m = _PART_RE.match((part or "").upper())
    return _INPUT_DIGIT.get(m.group(2)) if m else None


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class MonitorConfig(_Strict):
    """The regulator's analogue monitor output (1-5 V for 0-100 % F.S.) and the ADC reading it."""

    present: bool = True
    v_min: float = Field(1.0, ge=0.0, description="monitor voltage at 0 kPa")
    v_max: float = Field(5.0, gt=0.0, description="monitor voltage at full scale")
    adc_bits: int = Field(12, ge=8, le=24)
    adc_vref_v: float = Field(5.5, gt=0.0, description="ADC full-scale voltage")

    @model_validator(mode="after")
    def _check(self) -> MonitorConfig:
        if self.v_max <= self.v_min:
            raise ValueError("v_max must be above v_min")
        if self.v_max > self.adc_vref_v:
            raise ValueError("v_max must not exceed adc_vref_v (the ADC would clip full scale)")
        return self


class ChannelConfig(_Strict):
    """One channel. In the file every field is optional (taken from ``defaults``, then from
    ``part``); after loading every field is resolved."""

    name: str | None = None
    part: str | None = Field(None, description="SMC part number, e.g. ITV0030-2BL")
    model: RegulatorModel | None = None
    input_signal: InputSignal | None = None
    dac_bits: int | None = Field(None, ge=8, le=16)
    monitor: MonitorConfig | None = None

    @model_validator(mode="after")
    def _part(self) -> ChannelConfig:
        if self.part is None:
            return self
        m = _PART_RE.match(self.part.upper())
        if not m:
            raise ValueError(
                f"part {self.part!r} is not an ITV0010/ITV0030/ITV0050 part number "
                "(e.g. ITV0030-2BL)"
            )
        model, digit = m.group(1), m.group(2)
        if self.model is not None and self.model != model:
            raise ValueError(f"model {self.model} contradicts part {self.part}")
        sig = _INPUT_DIGIT.get(digit)
        if sig is None:
            raise ValueError(
                f"part {self.part}: input code {digit} is not a voltage input "
                "(2 = 0-5 V, 3 = 0-10 V are supported)"
            )
        if self.input_signal is not None and self.input_signal != sig:
            raise ValueError(f"input_signal {self.input_signal} contradicts part {self.part}")
        return self

    # -- resolved values ---------------------------------------------------------------
    @property
    def resolved_model(self) -> str:
        return self.model or _part_model(self.part) or "ITV0030"

    @property
    def max_kpa(self) -> float:
        """Top of the regulator's set range (kPa): the most the channel may be commanded."""
        return REGULATOR_RANGES_KPA[self.resolved_model][1]

    @property
    def min_kpa(self) -> float:
        """Lowest settable pressure (kPa); a smaller nonzero command vents the output."""
        return REGULATOR_RANGES_KPA[self.resolved_model][0]

    @property
    def input_v(self) -> float:
        return _INPUT_V[self.input_signal or "0-5V"]

    @property
    def dac_max_code(self) -> int:
        return (1 << (self.dac_bits or 12)) - 1

    @property
    def dac_step_kpa(self) -> float:
        return self.max_kpa / self.dac_max_code

    @property
    def has_monitor(self) -> bool:
        return self.monitor is None or self.monitor.present


class BoardConfig(_Strict):
    """Serial board options (the itv0030 backend and the emulator)."""

    baud: int = Field(115200, ge=1200, le=4_000_000)
    watchdog_ms: int = Field(
        500, ge=20, le=60_000, description="board vents every channel after this much silence"
    )
    banner_timeout_s: float = Field(3.0, ge=0.0, le=60.0)
    reply_timeout_s: float = Field(0.02, gt=0.0, le=10.0)
    retries: int = Field(3, ge=0, le=20)
    link_timeout_ms: float | None = Field(
        None,
        gt=0.0,
        le=60_000.0,
        description="abort a run when no exchange succeeded for this long (below watchdog_ms)",
    )


class SimConfig(_Strict):
    """Parameters of the simulated regulators (fake backend and emulator)."""

    tau_s: float = Field(0.15, gt=0.0, le=60.0, description="first-order time constant")
    dead_band_fs: float = Field(0.002, ge=0.0, le=0.1, description="sensitivity, fraction of F.S.")
    hysteresis_fs: float = Field(0.005, ge=0.0, le=0.1, description="fraction of F.S.")
    noise_kpa: float = Field(0.2, ge=0.0, le=100.0, description="monitor noise, 1 sigma")
    fault_time_s: float = Field(1.0, gt=0.0, le=60.0, description="persistence before a fault")
    fault_tol_fs: float = Field(0.02, gt=0.0, le=1.0, description="monitor error tolerated")


#: The slew limit a protocol without ``limits.max_slew_kpa_s`` gets (kPa/s): an ITV0030
#: follows a step within about 0.1 s, so at 100 kPa/s the command moves at most 10 kPa per
#: response time and the measured pressure (what the interlock watches) keeps up with it; the
#: shipped protocols move at 50-100 kPa/s. docs/hardware.md gives the long form.
DEFAULT_MAX_SLEW_KPA_S = 100.0


class RigConfig(_Strict):
    name: str = "rig"
    default_max_slew_kpa_s: float = Field(
        DEFAULT_MAX_SLEW_KPA_S,
        strict=True,
        gt=0.0,
        allow_inf_nan=False,
        description="slew limit (kPa/s) for protocols without limits.max_slew_kpa_s",
    )
    defaults: ChannelConfig = Field(default_factory=ChannelConfig)
    channels: list[ChannelConfig] = Field(min_length=1, max_length=32)
    board: BoardConfig = Field(default_factory=BoardConfig)
    sim: SimConfig = Field(default_factory=SimConfig)

    _source: str = PrivateAttr("built-in")
    _source_text: str = PrivateAttr("")

    @model_validator(mode="after")
    def _resolve(self) -> RigConfig:
        d = self.defaults
        for ch in self.channels:
            if ch.part is None and ch.model is None:
                ch.part, ch.model = d.part, d.model
            if ch.model is None:
                ch.model = _part_model(ch.part) or "ITV0030"  # type: ignore[assignment]
            if ch.input_signal is None:
                ch.input_signal = (
                    _part_signal(ch.part) or d.input_signal or "0-5V"  # type: ignore[assignment]
                )
            if ch.dac_bits is None:
                ch.dac_bits = d.dac_bits or 12
            if ch.monitor is None:
                ch.monitor = d.monitor or MonitorConfig()
        for i, ch in enumerate(self.channels):
            if ch.name is None:
                ch.name = f"ch{i + 1}"
        return self

    @property
    def n_channels(self) -> int:
        return len(self.channels)

    @property
    def source(self) -> str:
        """The path it was loaded from, or "built-in"."""
        return self._source

    @property
    def source_text(self) -> str:
        """The YAML text (for the run log's attachment)."""
        return self._source_text

    def max_kpa(self):
        import numpy as np  # lazy: numpy; a rig file is read and checked without it

        return np.array([c.max_kpa for c in self.channels], dtype=float)

    def min_kpa(self):
        import numpy as np  # lazy: numpy; a rig file is read and checked without it

        return np.array([c.min_kpa for c in self.channels], dtype=float)


def _builtin_text() -> str:
    return resources.files("armctl.data").joinpath(BUILTIN_RIG).read_text(encoding="utf-8")


def load_rig(path: str | Path | None = None, n_channels: int | None = None) -> RigConfig:
    """Load and validate a rig file; ``None`` gives the built-in rig.

    With ``n_channels`` the channel count is checked (InputError on mismatch); the built-in
    rig is resized to it (every channel like its first) so other arms work on the fake rig.
    """
    if path is None:
        text = _builtin_text()
        data, marks = parse_yaml(text, file=BUILTIN_RIG)
        if n_channels is not None and n_channels != len(data["channels"]):
            if n_channels < 1 or n_channels > 32:
                raise InputError(f"{n_channels} channels: a rig has 1 to 32", field="channels")
            data["channels"] = [{"name": f"ch{i + 1}"} for i in range(n_channels)]
        rig = validate_data(data, marks, RigConfig, file=BUILTIN_RIG)
        rig._source, rig._source_text = "built-in", text
        return rig
    text = read_yaml_file(path, "rig file")
    rig = loads_model(text, RigConfig, str(path))
    rig._source = str(path)
    rig._source_text = text
    if n_channels is not None:
        check_channels(rig, n_channels)
    return rig


def check_channels(rig: RigConfig, n_channels: int) -> RigConfig:
    """The one rig-vs-arm check: the rig drives exactly the arm's chambers (one regulator
    per chamber). InputError naming the rig file otherwise."""
    if rig.n_channels != n_channels:
        src = getattr(rig, "source", None)
        raise InputError(
            f"the rig has {rig.n_channels} channels but the arm has {n_channels} chambers",
            file=None if src in (None, "built-in") else str(src),
            field="channels",
        )
    return rig
