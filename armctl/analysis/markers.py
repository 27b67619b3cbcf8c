"""Marker CSV files (a real tracker's export, ProAnalyst style) and their clock alignment.

CSV format (UTF-8, comma separated, one marker position per row)::

    # lines starting with '#' are comments; blank lines are ignored
    time_s,marker,x_mm,y_mm,z_mm
    0.000,s1_end,0.12,-0.40,91.8
    0.000,tip,0.31,-1.22,196.0
    0.033,tip,0.30,-1.20,196.1

* The header row is required; the five columns may come in any order, extra columns (e.g. a
  frame number) are ignored. Marker names are free text; analysis looks for ``tip`` (and
  ``s1_end``, ``s2_end`` ... for segment ends, as the fake tracker writes them).
* Rows with the same ``time_s`` form one frame (one ``armctl/msg/Markers`` message, its
  markers named in the order they first appear in the file; a marker a frame leaves out is
  not seen in it). Marker names may not contain commas.
* Positions are in the arm's base frame, mm. An empty x/y/z cell means "marker not seen".

Clock alignment: CSV time t (s) maps to the run's host monotonic clock as
``t_mono = t_ref + (t + offset_s) * 1e9`` where ``t_ref`` is the first capture mark of the log
(``--align capture``, the default: start the tracker's clock at the first capture, e.g. a
flash or a sync pulse) or the log's first command sample (``--align start``), and ``offset_s``
is ``--offset-s`` (default 0). Each frame is assigned the command sample nearest in time;
frames outside the log's sample range are dropped and counted.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from armctl.analysis.csv_table import CsvTable
from armctl.analysis.logdata import TOPIC_MARKERS, load_run
from armctl.digest import sha256_file
from armctl.errors import InputError
from armctl.log.cdr import Layout
from armctl.log.topics import markers
from armctl.log.writer import LogWriter
from armctl.outputs import check_new_log, open_output

REQUIRED = ("time_s", "marker", "x_mm", "y_mm", "z_mm")


@dataclass
class MarkerTable:
    time_s: np.ndarray  # (n,) per row
    names: list[str]  # (n,)
    position_mm: np.ndarray  # (n, 3), NaN where not seen
    path: str

    def frames(self) -> list[tuple[float, list[tuple[str, np.ndarray]]]]:
        """Rows grouped by time (sorted): [(time_s, [(name, pos), ...]), ...]."""
        order = np.argsort(self.time_s, kind="stable")
        out: list[tuple[float, list[tuple[str, np.ndarray]]]] = []
        for i in order:
            t = float(self.time_s[i])
            if not out or out[-1][0] != t:
                out.append((t, []))
            out[-1][1].append((self.names[i], self.position_mm[i]))
        return out


def read_marker_csv(path: str | Path) -> MarkerTable:
    """Parse a marker CSV (format in the module doc). InputError names file, line and field."""
    table = CsvTable(path, REQUIRED)
    times: list[float] = []
    names: list[str] = []
    pos: list[list[float]] = []
    seen: dict[tuple[float, str], int] = {}
    for row in table:
        t = row.number("time_s")
        name = row.cell("marker")
        if not name:
            raise row.error("empty marker name", "marker")
        if "," in name:
            raise row.error(f"marker name {name!r} contains a comma", "marker")
        first = seen.setdefault((t, name), row.line)
        if first != row.line:
            raise row.error(
                f"marker {name!r} at time_s {t:g} again (first on line {first}): one position "
                "per marker and frame",
                "marker",
            )
        xyz = [row.number(c, allow_empty=True) for c in REQUIRED[2:]]
        times.append(t)
        names.append(name)
        pos.append(xyz)
    if table.header is None:
        raise InputError("no header row (expected time_s,marker,x_mm,y_mm,z_mm)", file=str(path))
    if not times:
        raise InputError("no marker rows after the header", file=str(path))
    return MarkerTable(
        np.array(times), names, np.array(pos, dtype=float).reshape(-1, 3), str(table.path)
    )


def write_marker_csv(
    path: str | Path, rows: list[tuple[float, str, np.ndarray]], force: bool = False
) -> None:
    """Write rows (time_s, marker, xyz mm) in the documented format."""
    with open_output(path, force=force, text=True) as f:
        w = csv.writer(f)
        w.writerow(REQUIRED)
        for t, name, xyz in rows:
            w.writerow([f"{t:.6f}", name, *("" if not np.isfinite(v) else f"{v:.4f}" for v in xyz)])


def align(
    frame_times_s: np.ndarray,
    ref_mono_ns: int,
    offset_s: float,
    cmd_samples: np.ndarray,
    cmd_mono_ns: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Map CSV frame times to (t_mono_ns, nearest sample, inside-the-log mask)."""
    t = ref_mono_ns + np.round((np.asarray(frame_times_s) + offset_s) * 1e9).astype(np.int64)
    order = np.argsort(cmd_mono_ns, kind="stable")
    cm, cs = np.asarray(cmd_mono_ns, dtype=np.int64)[order], np.asarray(cmd_samples)[order]
    if len(cm) == 0:
        return t, np.zeros(len(t), dtype=np.int64), np.zeros(len(t), dtype=bool)
    i = np.clip(np.searchsorted(cm, t), 1, max(1, len(cm) - 1))
    if len(cm) == 1:
        nearest = np.zeros(len(t), dtype=np.int64)
    else:
        left, right = cm[i - 1], cm[i]
        nearest = np.where(np.abs(t - left) <= np.abs(right - t), i - 1, i)
    period = int(np.median(np.diff(cm))) if len(cm) > 1 else 0
    inside = (t >= cm[0] - period // 2) & (t <= cm[-1] + period // 2)
    return t, cs[nearest].astype(np.int64), inside


def import_markers(
    log_path: str | Path,
    csv_path: str | Path,
    out: str | Path,
    *,
    align_to: str = "capture",
    offset_s: float = 0.0,
    source: str = "csv",
    force: bool = False,
) -> dict:
    """Write ``out``: the log with the CSV's frames as ``/markers/measured`` (see the module
    doc for the clock rule). The input log is only read. An existing ``/markers/measured``
    is replaced (its message count is reported)."""
    if align_to not in ("capture", "start"):
        raise InputError(f"must be capture or start, got {align_to!r}", field="--align")
    if not math.isfinite(offset_s):
        raise InputError("must be finite", field="--offset-s")
    src, dst = check_new_log(out, log_path, "--out", force=force)
    table = read_marker_csv(csv_path)
    data, log = load_run(src, want_state=False, want_markers=False, want_measured=False)
    cmd = data.command
    if len(cmd) == 0:
        raise InputError("the log has no pressure samples to align markers to", file=str(src))
    if align_to == "capture":
        if not data.captures:
            raise InputError(
                "the log has no capture mark to align to; use --align start (and --offset-s)",
                file=str(src),
                field="--align",
            )
        ref = int(data.captures[0]["t_mono_ns"])
    else:
        ref = int(cmd.t_mono_ns[0])
    frames = table.frames()
    times = np.array([f[0] for f in frames])
    t_mono, samples, inside = align(times, ref, offset_s, cmd.sample, cmd.t_mono_ns)
    wall_offset = int(np.median(cmd.log_time_ns - cmd.t_mono_ns))
    order = list(dict.fromkeys(table.names))
    at = {n: i for i, n in enumerate(order)}
    layout = markers(order, source)  # names: non-empty, free of commas (read_marker_csv)
    msgs = []
    for (_, rows), tm, s, ok in zip(frames, t_mono, samples, inside, strict=True):
        if not ok:
            continue
        pos = np.full((len(order), 3), np.nan)
        for n, p in rows:
            if np.isfinite(p).all():
                pos[at[n]] = p
        rec = layout.pack(
            sample=int(s), t_mono_ns=int(tm), position_mm=pos.reshape(-1), residual_px=np.nan
        )
        msgs.append((int(tm) + wall_offset, rec))
    dropped = int((~inside).sum())
    replaced = replace_markers(
        log,
        data,
        dst,
        msgs,
        layout,
        force=force,
        tracker_meta={
            "tracker": "import",
            "csv": str(Path(csv_path).name),
            "align": align_to,
            "offset_s": f"{offset_s:g}",
        },
        attachments=[(f"markers/{Path(csv_path).name}", Path(csv_path).read_bytes(), "text/csv")],
        record=(
            "import_markers",
            {
                "source_path": str(src.resolve()),
                "source_sha256": sha256_file(src),
                "csv": str(Path(csv_path).resolve()),
                "align": align_to,
                "offset_s": f"{offset_s:g}",
                "reference_mono_ns": str(ref),
                "frames": str(len(msgs)),
                "frames_dropped": str(dropped),
            },
        ),
        what="import-markers",
    )
    names = sorted({n for _, rows in frames for n, _ in rows})
    return {
        "ok": True,
        "log": str(src),
        "csv": str(csv_path),
        "out": str(dst),
        "align": align_to,
        "offset_s": offset_s,
        "reference_mono_ns": ref,
        "frames": len(msgs),
        "frames_dropped_outside_log": dropped,
        "markers": names,
        "replaced_marker_messages": replaced,
        "source_truncated": data.truncated,
    }


def replace_markers(
    log,  # noqa: ANN001 - armctl.log.reader.Log (the input, only read)
    data,  # noqa: ANN001 - its armctl.analysis.logdata.RunData
    dst: str | Path,
    msgs: list[tuple[int, bytes]],
    layout: Layout,
    *,
    tracker_meta: dict[str, str],
    attachments: list[tuple[str, bytes, str]],
    record: tuple[str, dict[str, str]],
    what: str,
    extra: dict[str, tuple[str, list[tuple[int, bytes]]]] | None = None,
    force: bool = False,
) -> int:
    """Write ``dst``: a copy of ``log`` whose ``/markers/measured`` is ``msgs`` (log time ns,
    ``armctl/msg/Markers`` CDR messages of ``layout``), merged in time order; returns how
    many marker messages the input had (replaced). ``extra`` {topic: (schema name, msgs)}
    replaces further JSON topics the same way. Shared by ``import-markers`` and ``track``."""
    extra = extra or {}
    stream = [(t, TOPIC_MARKERS, d) for t, d in msgs]
    stream += [(t, tp, d) for tp, (_, ms) in extra.items() for t, d in ms]
    stream.sort(key=lambda m: m[0])
    replaced_topics = {TOPIC_MARKERS, *extra}
    topics = log.topics()
    replaced = topics[TOPIC_MARKERS].count if TOPIC_MARKERS in topics else 0
    w = LogWriter(dst, force=force)
    try:
        for tp in topics:
            if tp in replaced_topics:
                continue
            w.copy_channel(log, tp)
        w.register_layout(TOPIC_MARKERS, layout, metadata=tracker_meta)
        for tp, (schema_name, _) in extra.items():
            w.register(tp, schema_name)
        for a in log.attachments():
            w.attach(a.name, a.data or b"", a.media_type, a.log_time_ns)
        for name, blob, media in attachments:
            w.attach(name, blob, media)
        for name, rec in data.metadata.items():
            if name != "run_status":
                w.metadata(name, rec)
        w.metadata(*record)
        i = 0
        for m in log.iter_raw():
            if m.topic in replaced_topics:
                continue
            while i < len(stream) and stream[i][0] <= m.log_time_ns:
                w.write_encoded(stream[i][1], stream[i][2], stream[i][0])
                i += 1
            w.write_encoded(m.topic, m.data, m.log_time_ns, m.publish_time_ns)
        for lt, tp, d in stream[i:]:
            w.write_encoded(tp, d, lt)
    except BaseException:
        w.close({"exit_code": "1", "reason": f"{what} failed"})
        raise
    status = data.metadata.get("run_status") or {"exit_code": "0", "reason": "done"}
    w.close(dict(status))
    return replaced
