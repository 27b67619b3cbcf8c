"""``armctl predict``'s library part, free of typer: :func:`fast_main` runs a plain
``armctl predict --pressures ... [--arm FILE] [--json]`` without building the typer app (the
start-up of a one-shot prediction is numpy and the model, not the CLI framework). Anything
else (``--help``, unknown flags) goes through the typer command, which calls the same
:func:`predict_cmd`."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from armctl.cli.common import emit, parse_floats
from armctl.errors import InputError

_FLAGS = {"--pressures": "pressures", "--lengths": "lengths", "--arm": "arm"}


def fast_args(args: list[str]) -> dict[str, Any] | None:
    """The predict command's options from argv (``predict`` first), or None to let typer
    parse (help, unknown or repeated flags, a missing value)."""
    if not args or args[0] != "predict":
        return None
    out: dict[str, Any] = {"pressures": None, "lengths": None, "arm": None, "as_json": False}
    seen: set[str] = set()
    i = 1
    while i < len(args):
        a = args[i]
        if a == "--json" and "--json" not in seen:
            out["as_json"] = True
            seen.add(a)
            i += 1
            continue
        flag, eq, value = a.partition("=")
        if flag not in _FLAGS or flag in seen:
            return None
        if not eq:
            if i + 1 >= len(args) or args[i + 1].startswith("--"):
                return None
            value = args[i + 1]
            i += 1
        seen.add(flag)
        out[_FLAGS[flag]] = value
        i += 1
    if out["arm"] is not None:
        out["arm"] = Path(out["arm"])
    return out


def fast_main(opts: dict[str, Any]) -> None:
    obj = predict_cmd(opts["pressures"], opts["lengths"], opts["arm"])
    emit(obj, opts["as_json"], _human_predict(obj))


def _load(arm_path: Path | None):
    from armctl.model import load_arm  # lazy: start-up: loaded only when this command runs

    return load_arm(arm_path)


def _check_count(values: list[float], arm, field: str) -> None:
    if len(values) != arm.n_chambers:
        raise InputError(
            f"expected {arm.n_chambers} values (segment-major {','.join(arm.chamber_names)}), "
            f"got {len(values)}",
            field=field,
        )


def predict_cmd(
    pressures: str | None,
    lengths: str | None,
    arm_path: Path | None,
) -> dict[str, Any]:
    """The library behind ``armctl predict``: returns the JSON object."""
    if (pressures is None) == (lengths is None):
        raise InputError("give exactly one of --pressures (kPa) or --lengths (mm)",
                         field="--pressures/--lengths")
    arm = _load(arm_path)
    if pressures is not None:
        values = parse_floats(pressures, "--pressures")
        _check_count(values, arm, "--pressures")
        for i, v in enumerate(values):
            if v < 0:
                raise InputError(
                    f"{arm.chamber_names[i]} pressure {v:g} kPa is negative", field="--pressures"
                )
        try:
            return arm.predict_dict(values)
        except InputError as e:
            e.field = "--pressures"
            raise
    values = parse_floats(lengths or "", "--lengths")
    _check_count(values, arm, "--lengths")
    try:
        return arm.predict_lengths_dict(values)
    except InputError as e:
        e.field = "--lengths"
        raise


def _human_predict(obj: dict[str, Any]):
    def show(con) -> None:
        from rich.table import Table  # lazy: start-up: loaded only when this command runs

        x, y, z = obj["tip_mm"]
        con.print(f"tip_mm  x {x:.3f}  y {y:.3f}  z {z:.3f}   (arm: {obj['arm']['source']})")
        t = Table("segment", "kappa 1/mm", "phi rad", "theta rad", "L mm",
                  "chamber lengths mm", "end mm")
        for s in obj["segments"]:
            t.add_row(
                s["name"],
                f"{s['kappa_per_mm']:.6f}",
                f"{s['phi_rad']:.4f}",
                f"{s['theta_rad']:.4f}",
                f"{s['length_mm']:.3f}",
                " ".join(f"{v:.3f}" for v in s["chamber_lengths_mm"]),
                " ".join(f"{v:.3f}" for v in s["end_mm"]),
            )
        con.print(t)

    return show


