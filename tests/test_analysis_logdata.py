"""load_run (armctl.analysis.logdata): one path for every log. Its columns are what an
independent reader gives message by message: mcap-ros2-support's CDR decoder for a format 2
run of the fake rig, orjson for the format 1 fixture; messages of the wrong shape are left
out and counted, each sample is kept once (the first), the rest is exact."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import orjson
import pytest
from _analysis_helpers import run_protocol
from _log_helpers import rewrite
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from armctl.analysis.logdata import Series, load_run
from armctl.log import topics
from armctl.log.reader import open_log
from armctl.log.writer import LogWriter

FIXTURE = Path(__file__).parent / "fixtures" / "small_sweep.mcap"
PROTOCOL = Path(__file__).parent / "fixtures" / "small_sweep.yaml"
NAN3 = [float("nan")] * 3


@pytest.fixture(scope="module")
def format2_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("run") / "run.mcap"
    assert run_protocol(PROTOCOL, out, time_scale=0.1).exit_code == 0
    assert open_log(out).format == 2
    return out


def _first_of_each(rows: list[tuple[int, int, list[float], int]]) -> Series:
    """The expected Series: sorted by sample (stable), each sample's first row."""
    rows = sorted(rows, key=lambda r: r[0])
    seen: set[int] = set()
    keep = [r for r in rows if not (r[0] in seen or seen.add(r[0]))]  # type: ignore[func-returns-value]
    return Series(
        np.array([r[0] for r in keep], dtype=np.int64),
        np.array([r[1] for r in keep], dtype=np.int64),
        np.array([r[2] for r in keep], dtype=float).reshape(len(keep), -1),
        np.array([r[3] for r in keep], dtype=np.int64),
    )


def _same(got: Series | None, want: Series) -> None:
    assert got is not None and len(want)
    assert np.array_equal(got.sample, want.sample)
    assert np.array_equal(got.t_mono_ns, want.t_mono_ns)
    assert np.array_equal(got.log_time_ns, want.log_time_ns)
    # the doubles as written (no arithmetic in between): bit for bit, NaN and -0.0 included
    assert got.values.shape == want.values.shape
    assert np.array_equal(got.values.view(np.int64), want.values.view(np.int64))


def _decoded(path: Path, topic: str) -> list[tuple[int, Any]]:
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        return [(m.log_time, d) for _s, _c, m, d in reader.iter_decoded_messages(topics=[topic])]


def test_a_format_2_run_reads_as_the_ros2_decoder_reads_it(format2_run: Path) -> None:
    data, _ = load_run(format2_run, want_segment_ends=True)
    cmd = _decoded(format2_run, "/pressure/command")
    rows = [(d.sample, d.t_mono_ns, list(d.kpa), t) for t, d in cmd if d.step_index >= 0]
    _same(data.command, _first_of_each(rows))
    assert data.final_command and [d.step_index for _, d in cmd][-1] == -1
    steps = {d.sample: d.step_index for _, d in cmd if d.step_index >= 0}
    assert data.command_step.tolist() == [steps[s] for s in data.command.sample.tolist()]
    meas = _decoded(format2_run, "/pressure/measured")
    _same(data.measured, _first_of_each([(d.sample, d.t_mono_ns, list(d.kpa), t) for t, d in meas]))
    states = [(t, d) for t, d in _decoded(format2_run, "/prediction/state") if d.source == 1]
    tips = [(d.sample, d.t_mono_ns, list(d.tip_mm) if d.ok else NAN3, t) for t, d in states]
    _same(data.predicted_tip, _first_of_each(tips))
    n_seg = len(states[0][1].end_mm) // 3
    assert sorted(data.predicted_ends) == [f"s{k + 1}_end" for k in range(n_seg)] and n_seg == 2
    for k in range(n_seg):
        ends = [(d.sample, d.t_mono_ns, list(d.end_mm[3 * k : 3 * k + 3]), t) for t, d in states]
        _same(data.predicted_ends[f"s{k + 1}_end"], _first_of_each(ends))
    marks = _decoded(format2_run, "/markers/measured")
    names = marks[0][1].names.split(",")
    assert sorted(data.markers) == sorted(names) and "tip" in names
    for i, name in enumerate(names):
        rows = [
            (d.sample, d.t_mono_ns, list(d.position_mm[3 * i : 3 * i + 3]), t) for t, d in marks
        ]
        _same(data.markers[name], _first_of_each(rows))
    assert data.n_channels == 6 and data.rate_hz == 100.0 and data.complete_run
    assert len(data.captures) == 4 and not data.notes


def _json_rows(path: Path, topic: str) -> list[tuple[int, Any]]:
    return [
        (t, orjson.loads(m.data)) for m in open_log(path).iter_raw([topic]) for t in [m.log_time_ns]
    ]


def _expected_format1(path: Path) -> dict[str, Series]:
    """The fixture's series decoded message by message with orjson."""
    cmd = [(t, o) for t, o in _json_rows(path, "/pressure/command") if o["step_index"] >= 0]
    meas = _json_rows(path, "/pressure/measured")
    states = [(t, o) for t, o in _json_rows(path, "/prediction/state") if o["source"] == "measured"]
    marks = _json_rows(path, "/markers/measured")
    out = {
        "command": _first_of_each([(o["sample"], o["t_mono_ns"], o["kpa"], t) for t, o in cmd]),
        "measured": _first_of_each([(o["sample"], o["t_mono_ns"], o["kpa"], t) for t, o in meas]),
        "tip": _first_of_each(
            [(o["sample"], o["t_mono_ns"], o["tip_mm"] or NAN3, t) for t, o in states]
        ),
    }
    for name in {mk["name"] for _, o in marks for mk in o["markers"]}:
        rows = [
            (o["sample"], o["t_mono_ns"], mk["position_mm"] or NAN3, t)
            for t, o in marks
            for mk in o["markers"]
            if mk["name"] == name
        ]
        out[f"marker:{name}"] = _first_of_each(rows)
    return out


def _check_format1(data: Any, want: dict[str, Series]) -> None:
    _same(data.command, want["command"])
    _same(data.measured, want["measured"])
    _same(data.predicted_tip, want["tip"])
    marks = {k.split(":", 1)[1] for k in want if k.startswith("marker:")}
    assert set(data.markers) == marks and "tip" in marks
    for name in marks:
        _same(data.markers[name], want[f"marker:{name}"])


def test_the_format_1_fixture_reads_as_orjson_reads_each_message() -> None:
    data, log = load_run(FIXTURE)
    assert log.format == 1 and not data.notes and data.final_command
    _check_format1(data, _expected_format1(FIXTURE))


ODD = {  # topic, message number, edit: four messages of the wrong shape
    "/pressure/command": (5, lambda o: {**o, "kpa": o["kpa"][:2]}),
    "/pressure/measured": (7, lambda o: {**o, "sample": -3}),
    "/prediction/state": (9, lambda o: {**o, "tip_mm": ["a", 1, 2]}),
    "/markers/measured": (4, lambda o: {**o, "t_mono_ns": "soon"}),
}


def test_messages_of_the_wrong_shape_are_left_out_and_counted(tmp_path: Path) -> None:
    def change(topic: str, data: bytes, k: int) -> bytes:
        if topic in ODD and k == ODD[topic][0]:
            return json.dumps(ODD[topic][1](json.loads(data))).encode()
        return data

    odd = rewrite(FIXTURE, tmp_path / "odd.mcap", change)
    data, _ = load_run(odd)
    assert data.notes == ["4 message(s) could not be decoded or had the wrong shape; skipped"]
    clean, _ = load_run(FIXTURE)
    for name, got, full in (
        ("command", data.command, clean.command),
        ("measured", data.measured, clean.measured),
        ("tip", data.predicted_tip, clean.predicted_tip),
    ):
        # the odd sample is gone (its twin in the other source may remain), nothing else
        assert 0 <= len(full) - len(got) <= 1 and set(got.sample) <= set(full.sample), name
        keep = np.isin(full.sample, got.sample)
        _same(got, Series(*(getattr(full, f)[keep] for f in Series.__dataclass_fields__)))
    assert len(data.command) == len(clean.command) - 1
    assert len(data.markers["tip"]) == len(clean.markers["tip"]) - 1


def test_binary_records_out_of_order_twice_and_out_of_range(tmp_path: Path) -> None:
    lay = topics.pressure_command(2)
    p = tmp_path / "odd2.mcap"
    w = LogWriter(p)
    w.register_layout("/pressure/command", lay)
    w.metadata("run", {"rate_hz": "100.0", "n_channels": "2"})
    rows = [  # sample, step_index, kpa (written in this order)
        (2, 0, [2.0, -0.0]),
        (0, 0, [0.0, 0.5]),
        (1, 0, [1.0, float("nan")]),
        (1, 0, [9.0, 9.0]),  # the second of sample 1: left out
        (2**63 + 5, 0, [7.0, 7.0]),  # beyond int64: left out, counted
        (3, -1, [0.0, 0.0]),  # the safe-state zeros
    ]
    for i, (s, si, kpa) in enumerate(rows):
        w.write_encoded("/pressure/command", lay.pack(sample=s, t_mono_ns=10 * s % 997,
                        step_index=si, kpa=kpa), 1000 + i)  # fmt: skip
    w.close({"exit_code": "0"})
    data, _ = load_run(p, want_state=False, want_markers=False)
    assert data.command.sample.tolist() == [0, 1, 2] and data.final_command
    assert data.command.log_time_ns.tolist() == [1001, 1002, 1000]
    want = np.array([[0.0, 0.5], [1.0, np.nan], [2.0, -0.0]])
    assert np.array_equal(data.command.values.view(np.int64), want.view(np.int64))
    assert data.notes == ["1 message(s) could not be decoded or had the wrong shape; skipped"]
    assert data.n_channels == 2 and len(data.measured) == 0


def test_a_cut_format_2_run_gives_what_it_holds(format2_run: Path, tmp_path: Path) -> None:
    full, _ = load_run(format2_run)
    cut = tmp_path / "cut.mcap"
    raw = format2_run.read_bytes()
    cut.write_bytes(raw[: len(raw) * 3 // 4])
    data, log = load_run(cut)
    assert data.truncated and not log.indexed
    assert 0 < len(data.command) <= len(full.command)
    keep = np.isin(full.command.sample, data.command.sample)
    _same(
        data.command, Series(*(getattr(full.command, f)[keep] for f in Series.__dataclass_fields__))
    )
