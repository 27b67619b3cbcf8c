"""What a run returns (and what ``armctl run --json`` prints)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any


@dataclass(slots=True)
class RunResult:
    exit_code: int  # 0 done, 1 fault/interlock, 2 invalid input, 129/130/143 signals
    reason: str  # "done", "interlock: ...", "backend fault: ...", "SIGINT", ...
    samples: int = 0  # samples executed (one backend exchange each)
    unconfirmed: int = 0  # samples whose exchange got no valid reply in time (serial link)
    missed: int = 0  # samples skipped because the loop was more than one period late
    lateness_p50_ns: int | None = None  # start of a sample after its deadline
    lateness_p99_ns: int | None = None
    lateness_max_ns: int | None = None
    duration_s: float = 0.0  # first deadline to the end of the last sample
    rate_hz: float = 0.0
    max_samples: int = 0  # the schedule's length (settle-holds may end earlier)
    vented: bool = False  # the backend confirmed the zero command
    captures: int = 0
    settle_timeouts: int = 0
    predictions_dropped: int = 0  # samples whose predictions the log thread skipped (backlog)
    predictions_clipped: int = 0  # measured pressures clipped to the calibrated range
    prediction_errors: int = 0
    log_path: str | None = None
    signal: str | None = None  # SIGINT / SIGTERM / SIGHUP when a signal ended the run
    error: str | None = None  # exception summary when an unexpected error ended the run
    extra: dict[str, Any] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)  # the protocol's (as in the dry run)

    @property
    def ok(self) -> bool:
        return self.exit_code == 0

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["ok"] = self.ok
        d["lateness_ns"] = {
            "p50": d.pop("lateness_p50_ns"),
            "p99": d.pop("lateness_p99_ns"),
            "max": d.pop("lateness_max_ns"),
        }
        d["out"] = d.pop("log_path")
        if d["error"] is None and not self.ok:
            d["error"] = self.reason  # the shape of armctl's JSON errors: ok, error, exit_code
        return d

    def status(self) -> dict[str, str]:
        """The log's ``run_status`` metadata (string values, as MCAP metadata requires)."""
        d = self.to_dict()
        late = d.pop("lateness_ns")
        d.pop("extra")
        d.pop("warnings")  # in the run metadata as compile_warnings
        for key, val in late.items():
            d[f"lateness_{key}_ns"] = val
        return {
            k: "" if v is None else str(v).lower() if isinstance(v, bool) else str(v)
            for k, v in d.items()
        }
