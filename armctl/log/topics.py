"""The per-sample topics of a format-2 log, each defined once as a fixed-size CDR layout.

Each function returns the :class:`~armctl.log.cdr.Layout` of one message type for a given
rig or arm (fixed arrays are sized by it: ``float64[6] kpa`` for six chambers), so a run's
schemas are generated from its rig and every message of a topic has the same length. The
writer registers the layout's ``ros2msg`` text as the schema (encoding ``ros2msg``, message
encoding ``cdr``), the reader maps the records onto the layout's dtype. docs/log-format.md
describes every field; this module is the definition.

Flags that were strings in format 1 are bit masks here:

* ``channel_faults`` (one ``uint8`` per chamber): :data:`FAULT_BITS`.
"""

from __future__ import annotations

from collections.abc import Iterable

from armctl.log.cdr import Field, Layout
from armctl.log.writer import FORMAT  # noqa: F401 - the format these topics belong to

#: ``channel_faults`` bits (the board's channel flags, armctl.wire.protocol CF_*)
FAULT_BITS: dict[str, int] = {"overpressure": 0x01, "stuck": 0x02, "no_supply": 0x04, "other": 0x40}

TOPIC_COMMAND = "/pressure/command"
TOPIC_MEASURED = "/pressure/measured"


def pressure_command(n_channels: int) -> Layout:
    return Layout(
        "armctl/msg/PressureCommand",
        (
            Field("sample", "uint64", doc="sample index from the run's start"),
            Field("t_mono_ns", "int64", doc="host monotonic time of the sample, ns"),
            Field("step_index", "int32", doc="protocol step; -1 for the final safe-state zeros"),
            Field("kpa", "float64", n_channels, "commanded, kPa, chambers segment-major"),
        ),
        doc="Pressures commanded at one sample.",
    )


def pressure_measured(n_channels: int) -> Layout:
    return Layout(
        "armctl/msg/PressureMeasured",
        (
            Field("sample", "uint64", doc="sample index from the run's start"),
            Field("t_mono_ns", "int64", doc="host monotonic time of the reading, ns"),
            Field("lateness_ns", "int64", doc="sample start after its deadline, ns"),
            Field("kpa", "float64", n_channels, "measured, kPa; NaN when not reported"),
            Field(
                "channel_faults",
                "uint8",
                n_channels,
                "bits: 1 overpressure, 2 stuck, 4 no supply, 64 other (see /run/event)",
            ),
            Field("retries", "uint16", doc="retries this exchange needed (serial link)"),
            Field("confirmed", "bool", doc="false: no valid reply in time; kpa unknown"),
        ),
        doc="Pressures measured at one sample.",
    )


def fault_masks(faults: Iterable[str], n_channels: int) -> list[int]:
    """Per-channel ``channel_faults`` from fault names like ``ch3:stuck`` (1-based); a name
    that is not ``chN:<known kind>`` sets the ``other`` bit of channel N (or of every channel
    when it names none)."""
    out = [0] * n_channels
    for f in faults:
        ch, _, kind = str(f).partition(":")
        bit = FAULT_BITS.get(kind, FAULT_BITS["other"])
        if ch.startswith("ch") and ch[2:].isdigit() and 1 <= int(ch[2:]) <= n_channels:
            out[int(ch[2:]) - 1] |= bit
        else:
            out = [m | FAULT_BITS["other"] for m in out]
    return out


def fault_names(masks: Iterable[int]) -> list[str]:
    """The inverse of :func:`fault_masks` (``other`` bits as ``chN:other``)."""
    return [
        f"ch{i + 1}:{kind}"
        for i, m in enumerate(masks)
        for kind, bit in FAULT_BITS.items()
        if int(m) & bit
    ]


# -- format 1: the same columns from JSON messages (the one general orjson path) ----------
def _format1_rows(objs: list, layout: Layout, n: int, measured: bool) -> list[tuple]:
    from armctl.log import shapes

    rows = []
    for o in objs:
        try:
            s, t, kpa = shapes.sample_row(o, "kpa", n)
            if measured:
                extra: tuple = (
                    shapes.integer(o.get("lateness_ns", 0), "lateness_ns"),
                    fault_masks(o.get("faults") or [], n),
                    min(shapes.integer(o.get("retries", 0), "retries", 0), 0xFFFF),
                    bool(o.get("confirmed", True)),
                )
            else:
                extra = (shapes.integer(o.get("step_index", 0), "step_index"),)
        except (shapes.BadShape, TypeError):
            continue
        rows.append((s, t, kpa, *extra))
    return rows


def format1_table(log: object, topic: str, schema_name: str):  # noqa: ANN201 - ndarray | None
    """The columns of a format-1 (JSON) pressure topic, as :meth:`Log.table` gives a binary
    one; None for any other JSON topic. Messages of the wrong shape are left out (counted in
    the log's ``undecoded``)."""
    import numpy as np

    from armctl.log.columns import table_dtype

    measured = schema_name == "armctl.PressureMeasured"
    if schema_name not in ("armctl.PressureCommand", "armctl.PressureMeasured"):
        return None
    times, objs = log.read_json([topic])[topic]  # type: ignore[attr-defined]
    first = next((o for o in objs if isinstance(o, dict) and isinstance(o.get("kpa"), list)), None)
    n = len(first["kpa"]) if first is not None else 0
    layout = (pressure_measured if measured else pressure_command)(max(n, 1))
    keep_t = []
    rows = []
    for t, o in zip(times, objs, strict=True):
        got = _format1_rows([o], layout, n, measured)
        if got:
            keep_t.append(t)
            rows.append(got[0])
    log.undecoded += len(objs) - len(rows)  # type: ignore[attr-defined]
    out = np.zeros(len(rows), dtype=table_dtype(layout))
    if not rows:
        return out
    out["log_time_ns"] = keep_t
    out["sample"] = [r[0] for r in rows]
    out["t_mono_ns"] = [r[1] for r in rows]
    out["kpa"] = np.array([r[2] for r in rows], dtype=float).reshape(len(rows), -1)
    if measured:
        out["lateness_ns"] = [r[3] for r in rows]
        masks = np.array([r[4] for r in rows], dtype=np.uint8)
        out["channel_faults"] = masks.reshape(len(rows), -1)
        out["retries"] = [r[5] for r in rows]
        out["confirmed"] = [r[6] for r in rows]
    else:
        out["step_index"] = [r[3] for r in rows]
    return out
