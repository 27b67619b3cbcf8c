"""Shared helpers of the experiment scripts: fake-rig runs, output folder, markdown tables."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
PROTOCOLS = ROOT / "protocols"
DEFAULT_OUT = HERE / "out"

# The paper's numbers (shared/reference/facts.md section 1, paper.md section III).
PAPER = {
    "single_segment_size_mm": (10.0, 10.0, 8.0),
    "two_segment_diameter_mm": 40.0,
    "two_segment_hollow_mm": 28.0,
    "len80_s1_mm": 117.2,
    "elong80_s1_pct": 53.95,
    "len80_s2_mm": 174.0,
    "elong80_s2_pct": 95.51,
    "fig6_below_mm_to_70": 5.8,
    "fig6_low_pressure_mm": 2.8,
    "fig6_max_sd_to_70": (60.0, 0.59),
    "fig6_80_mean_mm": 39.5,
    "fig6_80_sd_mm": 3.32,
}


def parser(doc: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=doc.strip().splitlines()[0])
    p.add_argument("--out", type=Path, default=DEFAULT_OUT, help="output folder")
    p.add_argument("--quick", action="store_true", help="reduced run (tests)")
    p.add_argument("--time-scale", type=float, default=None, help="protocol time scale")
    return p


def setup_path() -> None:
    if str(ROOT) not in sys.path:
        sys.path.insert(0, str(ROOT))


def reduced_protocol(src: Path, out_dir: Path, replace: dict[str, str]) -> Path:
    """A copy of a protocol with some text replaced (fewer levels or repetitions)."""
    text = src.read_text()
    for a, b in replace.items():
        if a not in text:
            raise SystemExit(f"{src.name}: cannot reduce, {a!r} not found")
        text = text.replace(a, b)
    dst = out_dir / f"{src.stem}-quick.yaml"
    dst.write_text(text)
    return dst


def run_fake(protocol: Path, out: Path, time_scale: float, **kw: Any) -> Any:
    """``armctl run PROTOCOL --time-scale T`` on the fake rig with the fake tracker."""
    setup_path()
    from armctl.runner.execute import execute_protocol

    out.unlink(missing_ok=True)  # experiment outputs are regenerated on every run
    t = time.perf_counter()
    res = execute_protocol(
        protocol, out=out, time_scale=time_scale, tracker="fake", install_signals=False, **kw
    )
    if res.exit_code != 0:
        raise SystemExit(f"run of {protocol.name} failed: {res.reason}")
    print(
        f"ran {protocol.name} on the fake rig: {res.samples} samples in "
        f"{time.perf_counter() - t:.1f} s -> {out}"
    )
    return res


def sample_sd(values: list[float | None]) -> float | None:
    """Sample SD (ddof=1) of the values given (None left out); None (undefined) for fewer
    than two, as ``armctl analyze`` reports an n = 1 group's ``sd_mm``."""
    import numpy as np

    v = [float(x) for x in values if x is not None]
    return float(np.std(v, ddof=1)) if len(v) > 1 else None


def fmt_mm(v: float | None, spec: str = ".2f") -> str:
    """A figure for a text line; '-' where it is undefined (None: an SD of one trial)."""
    return "-" if v is None else format(v, spec)


def md_table(header: list[str], rows: list[list[Any]]) -> str:
    """A markdown table; floats to two decimals, None (undefined, e.g. an SD of n = 1) as
    '-'."""

    def fmt(v: Any) -> str:
        if v is None:
            return "-"
        return f"{v:.2f}" if isinstance(v, float) else str(v)

    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(fmt(v) for v in r) + " |" for r in rows]
    return "\n".join(lines) + "\n"
