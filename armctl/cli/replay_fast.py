"""``armctl replay LOG --predict-only --arm FILE``: the predict-only command, and its plain
line read without typer (:mod:`armctl.cli.fast_args`).

Predict-only is a bulk job whose start-up counts (issue 20: samples/s of the whole command):
typer builds a pydantic adapter for every option it parses, about 0.2 s, a tenth of
re-predicting a one-hour log. A plain line (LOG, ``--predict-only``, ``--arm``, ``--out``,
``--visual-rate``, ``--force``, ``--json``, ``-q``) is read here; any other replay line goes
through typer (:mod:`armctl.cli.replay_cmd`), whose predict-only branch calls
:func:`predict_only_main` too, so both give the same result and the same refusals.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from armctl.cli import collector
from armctl.cli import fast_args as fa
from armctl.cli.common import emit

_OPTIONS = {
    "--arm": ("arm", Path, None),
    "--out": ("out", Path, None),
    "--visual-rate": ("visual_rate", float, None),
}
_FLAGS = {
    "--predict-only": "predict_only",
    "--force": "force",
    "--json": "as_json",
    "-q": "quiet",
    "--quiet": "quiet",
}


def fast_args(args: list[str]) -> dict[str, Any] | None:
    """A plain ``armctl replay LOG --predict-only ...`` line's arguments, or None to let
    typer read it (every other replay line)."""
    return fa.parse(args, "replay", _OPTIONS, _FLAGS, [("log", None)], ("log", "predict_only"))


def fast_main(opts: dict[str, Any]) -> None:
    predict_only_main(
        opts["log"], opts["arm"], opts["out"], opts["visual_rate"], opts["force"], opts["as_json"]
    )


def predict_only_main(
    log: Path, arm: Path | None, out: Path | None, visual_rate: float | None, force: bool,
    as_json: bool,
) -> None:  # fmt: skip
    """Every prediction of ``log`` recomputed with ``arm`` into ``out`` (however the line
    was read)."""
    # lazy: start-up: loaded only when this command runs
    from armctl.errors import InputError
    from armctl.log.heap import keep_freed_memory
    from armctl.model import load_arm
    from armctl.outputs import check_output
    from armctl.replay.predict_only import predict_only as run_predict

    collector.settled()  # the imports done: collecting resumes (armctl.cli.collector)
    if arm is None:
        raise InputError("--predict-only needs --arm FILE (the arm to predict with)", field="--arm")
    dest = out if out is not None else log.with_name(f"{log.stem}-predicted-{Path(arm).stem}.mcap")
    if dest.resolve() == log.resolve():
        raise InputError("--out must not be the source log", field="--out")
    check_output(dest, "--out", force=force, suffix=".mcap")
    keep_freed_memory()
    # the arm file is validated on a thread while the log is read (InputError, exit 2, for
    # a bad arm file first, then for a missing or non-MCAP log; nothing written either way)
    rep = run_predict(log, dest, lambda: load_arm(arm), visual_rate_hz=visual_rate, force=force)
    emit(rep, as_json, lambda con: print_predict_only(rep, con))


def print_predict_only(rep: dict[str, Any], con: Any) -> None:
    """The human lines of a predict-only result."""
    con.print(
        f"predict-only: {rep['samples']} samples re-predicted with {rep['arm']} "
        f"({rep['samples_per_s']} samples/s)"
    )
    if rep["predictions_clipped"]:
        con.print(f"  {rep['predictions_clipped']} prediction(s) clipped to the calibrated range")
    print_skipped(rep.get("skipped") or {}, con)
    con.print(f"  log: {rep['out']}")


def print_skipped(sk: dict[str, Any], con: Any) -> None:
    """What a replay of a truncated or gappy log left out (replay and predict-only)."""
    from armctl.cli.common import styled  # lazy: rich's styles, only for these lines

    if sk.get("truncated"):
        con.print(
            styled(
                "  ",
                ("source log truncated", "yellow"),
                f" ({sk.get('error')}): replayed up to sample {sk.get('last_sample')}",
            )
        )
        if sk.get("samples_after_last"):
            con.print(
                f"  skipped: {sk['samples_after_last']} planned sample(s) after the truncation"
            )
    if sk.get("missing_samples_inside"):
        con.print(
            f"  {sk['missing_samples_inside']} sample(s) missing inside the log: the "
            "commands were interpolated across them"
        )
    for n in sk.get("notes") or []:
        if sk.get("truncated") or "safe-state" not in n:
            con.print(f"  note: {n}")
