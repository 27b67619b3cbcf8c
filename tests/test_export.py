"""armctl export (issue 21): round trips through independent readers (DuckDB and polars for
Parquet, scipy.io.loadmat, the csv module), compared with the log's messages as
mcap-ros2-support and orjson decode them; names, metadata, refusals."""

from __future__ import annotations

import csv
import hashlib
import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from _export_helpers import (
    demo_run,
    independent_messages,
    json_doc_keys,
    tiny_log,
    truncated_copy,
)
from _run_helpers import armctl

MATLAB_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_]{0,62}$")
CHAMBERS = ["s1c1", "s1c2", "s1c3", "s2c1", "s2c2", "s2c3"]


@pytest.fixture(scope="module")
def demo(tmp_path_factory) -> tuple[Path, dict]:
    d = tmp_path_factory.mktemp("demo")
    log = demo_run(d / "demo.mcap")
    return log, independent_messages(log)


def _t0(log: Path) -> int:
    from armctl.log.reader import open_log

    return int(open_log(log).metadata()["run"]["start_wall_ns"])


def _close(a, b) -> None:
    np.testing.assert_allclose(np.asarray(a, float), np.asarray(b, float), rtol=1e-12, atol=0,
                               equal_nan=True)  # fmt: skip


def _marker_positions(obj: dict) -> dict:
    """{marker: [x, y, z] or None} of a markers message, JSON (format 1) or CDR."""
    if "markers" in obj:
        return {m["name"]: m["position_mm"] for m in obj["markers"]}
    p = list(obj["position_mm"])
    return {n: p[3 * i : 3 * i + 3] for i, n in enumerate(obj["names"].split(","))}


def test_parquet_round_trip_duckdb(demo, tmp_path) -> None:
    import duckdb

    log, ref = demo
    out = tmp_path / "pq"
    r = armctl("export", str(log), "-o", str(out), "--json")
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    assert res["ok"] and res["format"] == "parquet" and set(res) == json_doc_keys("export")
    assert res["samples"] == len(ref["/pressure/measured"])
    t0 = _t0(log)
    pm = duckdb.sql(f"select * from '{out}/pressure_measured.parquet' order by log_time_ns")
    cols = pm.columns
    rows = pm.fetchnumpy()
    assert cols[:2] == ["log_time_ns", "t_s"] and [f"{c}_kpa" for c in CHAMBERS] == cols[5:11]
    want = ref["/pressure/measured"]
    assert rows["log_time_ns"].tolist() == [t for t, _ in want]
    _close(rows["t_s"], (np.array([t for t, _ in want]) - t0) / 1e9)
    for i, c in enumerate(CHAMBERS):
        _close(rows[f"{c}_kpa"], [m["kpa"][i] for _, m in want])
        assert rows[f"{c}_faults"].tolist() == [m["channel_faults"][i] for _, m in want]
    assert rows["sample"].tolist() == [m["sample"] for _, m in want]
    assert rows["confirmed"].tolist() == [m["confirmed"] for _, m in want]
    # every value of every binary topic, each field in its column(s)
    from armctl.export import flatten
    from armctl.export.names import identifier, table_name
    from armctl.log.reader import open_log

    lg = open_log(log)
    binary = [t for t in lg.topics() if lg.layout(t) is not None]
    assert {"/pressure/command", "/pressure/measured", "/prediction/state"} <= set(binary)
    for topic in binary:
        msgs = ref[topic]
        file = out / f"{table_name(topic)}.parquet"
        got_t = duckdb.sql(f"select * from '{file}' order by log_time_ns").fetchnumpy()
        assert got_t["log_time_ns"].tolist() == [t for t, _ in msgs], topic
        names = msgs[0][1].get("names", "").split(",") if "names" in msgs[0][1] else []
        for field, first in msgs[0][1].items():
            if isinstance(first, str):  # constant strings: text columns (names: the columns)
                if field != "names":
                    assert set(got_t[identifier(field)].tolist()) == {first}, (topic, field)
                continue
            if (
                isinstance(first, bytes)
                and len(first) > 8
                and len(first) not in (len(CHAMBERS), len(names), 3 * len(names))
            ):  # a digest (a frame's sha256): hex text
                assert got_t[identifier(field)].tolist() == [m[field].hex() for _, m in msgs]
                continue
            if isinstance(first, (list, tuple, bytes)):  # uint8[n] decodes as bytes
                doc = next(f.doc for f in lg.layout(topic).fields if f.name == field)
                cols = flatten._element_names(field, (len(first),), CHAMBERS, names, doc)
                for j, c in enumerate(cols):
                    _close(got_t[identifier(c)], [m[field][j] for _, m in msgs])
            else:
                _close(got_t[identifier(field)], [m[field] for _, m in msgs])
    # per-segment arrays by segment, never by chamber (six segment-end coordinates of a
    # two-segment arm are not six chambers): the values where the schema says they are
    st = duckdb.sql(f"select * from '{out}/prediction_state.parquet' order by log_time_ns")
    got_st, states = st.fetchnumpy(), ref["/prediction/state"]
    assert not [c for c in st.columns if c.endswith("_end_mm") or c.startswith("kappa_")]
    for seg in range(2):
        _close(got_st[f"s{seg + 1}_kappa_per_mm"], [m["kappa_per_mm"][seg] for _, m in states])
        for k, axis in enumerate("xyz"):
            want_end = [m["end_mm"][3 * seg + k] for _, m in states]
            _close(got_st[f"s{seg + 1}_end_{axis}_mm"], want_end)
    assert [f"{c}_chamber_lengths_mm" for c in CHAMBERS] == [
        c for c in st.columns if c.endswith("chamber_lengths_mm")
    ]
    # markers wide, by name (the JSON topic through Log.table's format 1 columns)
    mk = duckdb.sql(f"select * from '{out}/markers_measured.parquet' order by log_time_ns")
    got = mk.fetchnumpy()
    ms = ref["/markers/measured"]
    seen = [_marker_positions(o) for _, o in ms]
    assert {"tip", "s1_end"} <= set(seen[0])
    for name in seen[0]:
        for k, axis in enumerate("xyz"):
            want_v = [np.nan if p[name] is None else p[name][k] for p in seen]
            _close(got[f"{name}_position_{axis}_mm"], want_v)
    # steps: each ends where the next starts
    st = duckdb.sql(f"select * from '{out}/protocol_step.parquet' order by log_time_ns")
    st = st.fetchnumpy()
    steps = ref["/protocol/step"]
    assert st["label"].tolist() == [o["label"] for _, o in steps]
    assert st["end_log_time_ns"][:-1].tolist() == st["log_time_ns"][1:].tolist()
    # metadata: key-value metadata of every file
    import pyarrow.parquet as pq

    kv = pq.read_schema(out / "pressure_measured.parquet").metadata
    meta = json.loads(kv[b"armctl"])
    assert meta["source_sha256"] == hashlib.sha256(log.read_bytes()).hexdigest()
    assert kv[b"protocol"] == b"demo" and meta["metadata"]["run"]["protocol"] == "demo"
    assert meta["command_line"].startswith("armctl run")
    assert meta["tables"]["pressure_measured"]["rows"] == len(want)
    # written for old readers too (parquet_out.WRITER_OPTIONS): format 1.0, every column
    # PLAIN (RLE: the definition levels of text), no dictionary page; the demo's columns are
    # all small (under 64 KiB): uncompressed
    for name in ("pressure_measured", "protocol_step"):
        m = pq.ParquetFile(out / f"{name}.parquet").metadata
        assert m.format_version == "1.0", name
        for i in range(m.num_columns):
            col = m.row_group(0).column(i)
            assert col.compression == "UNCOMPRESSED", col.path_in_schema
            assert "PLAIN" in col.encodings and set(col.encodings) <= {"PLAIN", "RLE"}, col
            assert not col.has_dictionary_page, col.path_in_schema
    # polars (its own Parquet reader, in Rust) reads every table as DuckDB does
    import polars as pl

    for t in res["runs"][0]["tables"]:
        got = pl.read_parquet(t["file"])
        ref_t = duckdb.sql(f"select * from '{t['file']}'")
        assert got.columns == ref_t.columns and got.height == t["rows"], t["name"]
        if t["rows"]:
            for name, a in ref_t.fetchnumpy().items():
                b = got[name].to_numpy()
                if a.dtype.kind in "fiub":
                    _close(b, a)
                else:
                    assert [None if v is None else str(v) for v in b.tolist()] == [
                        None if v is None else str(v) for v in a.tolist()
                    ], (t["name"], name)


def test_parquet_big_columns_zstd_small_ones_uncompressed(tmp_path) -> None:
    import pyarrow.parquet as pq

    from armctl.export import parquet_out

    n = parquet_out.SMALL_COLUMN_BYTES // 8  # int64s: exactly the limit
    cols = {
        "big": np.arange(n, dtype=np.int64),  # 64 KiB: zstd
        "small": np.arange(n, dtype=np.int16),  # 16 KiB: stored as it is
        "text": np.array(["ramp", None, "hold"] * (n // 3) + ["vent"] * (n % 3), dtype=object),
    }
    parquet_out.write(tmp_path / "x.parquet", cols, {}, force=False)
    m = pq.ParquetFile(tmp_path / "x.parquet").metadata.row_group(0)
    got = {m.column(i).path_in_schema: m.column(i).compression for i in range(m.num_columns)}
    assert got == {"big": "ZSTD", "small": "UNCOMPRESSED", "text": "UNCOMPRESSED"}
    back = pq.read_table(tmp_path / "x.parquet")
    assert back.column("big").to_pylist() == cols["big"].tolist()
    assert back.column("text").to_pylist() == cols["text"].tolist()


def test_parquet_integer_columns_keep_their_extremes(tmp_path) -> None:
    import duckdb
    import pyarrow.parquet as pq

    from armctl.export import parquet_out

    cols = {
        "i": np.array([2**63 - 1, -(2**63), 0, 7, -1]),
        "u": np.array([2**64 - 1, 0, 5, 2**63, 1], dtype=np.uint64),
        "b": np.array([0, 255, 1, 2, 3], dtype=np.uint8),
        "k": np.array([2**31 - 1, -(2**31), 0, 1, 2], dtype=np.int32),
        "w": np.array([2**32 - 1, 0, 1, 2**31, 3], dtype=np.uint32),
        "f": np.array([0.5, np.nan, -0.0, 1e300, 2.0]),
        "t": np.array([True, False, True, True, False]),
    }
    parquet_out.write(tmp_path / "x.parquet", cols, {}, force=False)
    got = duckdb.sql(f"select * from '{tmp_path / 'x.parquet'}'").fetchnumpy()
    for k in "iubkwt":
        assert got[k].tolist() == cols[k].tolist(), k
    _close(got["f"], cols["f"])
    # format 1.0 has no unsigned 32-bit type: the column is a signed 64-bit one, every value
    # as it was
    back = pq.read_table(tmp_path / "x.parquet")
    assert str(back.schema.field("w").type) == "int64"
    assert back.column("w").to_pylist() == cols["w"].tolist()
    # flags bit-packed (PLAIN), not RLE-encoded as format 2.x writes them
    m = pq.ParquetFile(tmp_path / "x.parquet").metadata.row_group(0)
    flags = next(m.column(i) for i in range(m.num_columns) if m.column(i).path_in_schema == "t")
    assert "PLAIN" in flags.encodings and flags.physical_type == "BOOLEAN"


def test_mat_round_trip_and_matlab_names(demo, tmp_path) -> None:
    import scipy.io

    from armctl.cli.export_cmd import export_logs

    log, ref = demo
    out = tmp_path / "run.mat"
    res = export_logs([log], out, "mat", force=False)
    assert res["runs"][0]["files"] == [str(out)]
    m = scipy.io.loadmat(out, squeeze_me=True, struct_as_record=False)
    names = [k for k in m if not k.startswith("__")]
    assert "meta" in names and "pressure_command" in names
    for name in names:
        assert MATLAB_NAME.match(name), name
        if name != "meta":
            for field in m[name]._fieldnames:
                assert MATLAB_NAME.match(field), (name, field)
    pc = m["pressure_command"]
    want = ref["/pressure/command"]
    assert pc.log_time_ns.tolist() == [t for t, _ in want]
    for i, c in enumerate(CHAMBERS):
        _close(getattr(pc, f"{c}_kpa"), [o["kpa"][i] for _, o in want])
    assert pc.step_index.tolist() == [o["step_index"] for _, o in want]
    steps = m["protocol_step"]
    assert [s.rstrip() for s in steps.label] == [o["label"] for _, o in ref["/protocol/step"]]
    assert m["meta"].protocol == "demo"
    assert m["meta"].source_sha256 == hashlib.sha256(log.read_bytes()).hexdigest()


def test_csv_round_trip_and_format1_log(tmp_path) -> None:
    from armctl.cli.export_cmd import export_logs

    log = tiny_log(tmp_path / "f1.mcap", n=30)
    ref = independent_messages(log)
    out = tmp_path / "csv"
    export_logs([log], out, "csv", force=False)
    with open(out / "pressure_measured.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    want = ref["/pressure/measured"]
    assert [int(r["log_time_ns"]) for r in rows] == [t for t, _ in want]
    for i, c in enumerate(CHAMBERS):
        assert [float(r[f"{c}_kpa"]) for r in rows] == [o["kpa"][i] for _, o in want]
    with open(out / "protocol_step.csv", newline="") as f:
        steps = list(csv.DictReader(f))
    assert [s["label"] for s in steps] == [o["label"] for _, o in ref["/protocol/step"]]
    meta = json.loads((out / "meta.json").read_text())
    assert meta["log_format"] == 1 and meta["protocol"] == "demo"
    # a format 1 log's states: per-segment arrays by segment, as a format 2 log's
    fix = Path(__file__).parent / "fixtures" / "small_sweep.mcap"
    export_logs([fix], tmp_path / "f1s", "csv", force=False, topics=["/prediction/state"])
    header = (tmp_path / "f1s" / "prediction_state.csv").read_text().splitlines()[0].split(",")
    assert {"s1_end_x_mm", "s2_end_z_mm", "s2_kappa_per_mm"} <= set(header)
    assert not [h for h in header if h.endswith("_end_mm") or h.startswith("kappa_")]


def test_odd_protocol_name_and_folder_hive_layout(tmp_path) -> None:
    import duckdb

    from armctl.cli.export_cmd import export_logs

    odd = 's-motion (v2), "ä" = 1/2'
    src = tmp_path / "logs"
    src.mkdir()
    a = tiny_log(src / "2026 s-motion (v2)=x.mcap", protocol=odd, n=20)
    b = tiny_log(src / "plain.mcap", n=30)
    out = tmp_path / "lab"
    res = export_logs([a, b], out, "parquet", force=False, folder=True)
    runs = {r["run"] for r in res["runs"]}
    assert runs == {"2026_s-motion_v2_x", "plain"}
    q = duckdb.sql(
        f"select run, count(*) from read_parquet('{out}/*/pressure_measured.parquet', "
        "hive_partitioning=true) group by run order by run"
    ).fetchall()
    assert q == [("2026_s-motion_v2_x", 20), ("plain", 30)]
    import pyarrow.parquet as pq

    kv = pq.read_schema(out / "run=2026_s-motion_v2_x" / "protocol_step.parquet").metadata
    assert kv[b"protocol"].decode() == odd and json.loads(kv[b"armctl"])["protocol"] == odd
    mat = tmp_path / "odd.mat"
    export_logs([a], mat, "mat", force=False)
    import scipy.io

    assert scipy.io.loadmat(mat, squeeze_me=True, struct_as_record=False)["meta"].protocol == odd
    mats = tmp_path / "mats"
    export_logs([a, b], mats, "mat", force=False, folder=True)
    assert sorted(p.name for p in mats.iterdir()) == ["2026_s-motion_v2_x.mat", "plain.mat"]
    csvs = tmp_path / "csvs"
    export_logs([a, b], csvs, "csv", force=False, folder=True)
    meta = json.loads((csvs / "run=2026_s-motion_v2_x" / "meta.json").read_text())
    assert meta["protocol"] == odd and meta["source"] == a.name


def test_empty_topic_and_window(tmp_path) -> None:
    import duckdb
    from _log_helpers import write_sample_log

    from armctl.cli.export_cmd import export_logs

    log = tmp_path / "s.mcap"
    write_sample_log(log, 60)
    out = tmp_path / "pq"
    res = export_logs([log], out, "parquet", force=False, start=0.1, end=0.3)
    empty = duckdb.sql(f"select * from '{out}/never_written.parquet'")
    assert empty.columns == ["log_time_ns", "t_s"] and empty.fetchall() == []
    t = duckdb.sql(f"select t_s from '{out}/pressure_command.parquet'").fetchnumpy()["t_s"]
    assert len(t) and t.min() >= 0.1 and t.max() <= 0.3
    assert {x["name"]: x["rows"] for x in res["runs"][0]["tables"]}["never_written"] == 0
    csv_out = tmp_path / "csv"
    export_logs([log], csv_out, "csv", force=False, topics=["/never/written"])
    assert (csv_out / "never_written.csv").read_text() == "log_time_ns,t_s\n"


def test_truncated_log_exports_what_it_holds(demo, tmp_path) -> None:
    from armctl.log.reader import open_log

    log, ref = demo
    # cut just after the first chunk of measured pressures (where it lies in the file
    # depends on the run's timing: a fixed fraction sometimes kept none of them)
    lg = open_log(log)
    cid = lg.topics()["/pressure/measured"].channel_id
    first = next(c for c in lg.chunk_index() if cid in c.message_index_offsets)
    size = log.stat().st_size
    end = first.chunk_start_offset + first.chunk_length + 64
    assert end < size - 1000  # the summary at least is lost
    cut = truncated_copy(log, tmp_path / "cut.mcap", end / size)
    out = tmp_path / "o"
    r = armctl("export", str(cut), "-o", str(out), "--format", "csv", "--json")
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    assert res["runs"][0]["truncated"] is True
    n = res["samples"]
    assert 0 < n <= len(ref["/pressure/measured"])
    assert sum(t["rows"] for t in res["runs"][0]["tables"]) < sum(map(len, ref.values()))
    with open(out / "pressure_measured.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    full = dict(ref["/pressure/measured"])
    for r_ in rows:
        assert float(r_["s1c1_kpa"]) == pytest.approx(full[int(r_["log_time_ns"])]["kpa"][0])


def test_existing_output_unknown_topic_and_big_mat_refused(
    demo, tmp_path, monkeypatch, capsys
) -> None:
    from armctl.cli.main import main

    def cli(*args: str) -> int:  # the CLI in this process (the subprocess case is below)
        with pytest.raises(SystemExit) as e:
            main(list(args))
        return int(e.value.code or 0)

    log, _ = demo
    out = tmp_path / "o"
    assert cli("export", str(log), "-o", str(out), "--topics", "/protocol/step", "-q") == 0
    before = (out / "protocol_step.parquet").read_bytes()
    r = armctl("export", str(log), "-o", str(out), "--topics", "/protocol/step")
    assert r.returncode == 2 and "already exists" in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert (out / "protocol_step.parquet").read_bytes() == before
    assert sorted(p.name for p in out.iterdir()) == ["protocol_step.parquet"]  # nothing left
    assert cli("export", str(log), "-o", str(out), "--topics", "/protocol/step", "--force") == 0
    capsys.readouterr()
    assert cli("export", str(log), "-o", str(tmp_path / "n"), "--topics", "/no/such") == 2
    err = capsys.readouterr().err
    assert "/no/such" in err and "/pressure/measured" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "n").exists()
    from armctl.errors import InputError
    from armctl.export import mat_out
    from armctl.export.job import plan_export

    monkeypatch.setattr(mat_out, "MAX_VARIABLE_BYTES", 1000)
    with pytest.raises(InputError, match="--format parquet"):
        plan_export([log], tmp_path / "big.mat", "mat")
    assert not (tmp_path / "big.mat").exists()


@pytest.mark.parametrize(
    ("flag", "value"), [("--start", "nan"), ("--start", "inf"), ("--end", "-1"), ("--end", "nan")]
)
def test_a_window_bound_that_is_not_a_time_is_refused(demo, tmp_path, flag, value) -> None:
    # typer's path (nan, inf) and the fast line reader's (-1): one line, exit 2, nothing out
    r = armctl("export", str(demo[0]), "-o", str(tmp_path / "o"), flag, value)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and flag in r.stderr, r.stderr
    assert not (tmp_path / "o").exists()


def test_a_windows_span_stays_in_int64() -> None:
    from armctl.export.tables import Window

    t0 = 1_800_000_000_000_000_000
    assert Window(1.5, 2.5).span(t0) == (t0 + 1_499_000_000, t0 + 2_501_000_000)
    assert Window().span(t0) is None
    assert Window(None, 1e300).span(t0) == (-(2**63), 2**63 - 1)
    assert Window(1e300, None).span(t0) == (2**63 - 1, 2**63 - 1)
    lo, hi = Window(float("nan"), None).span(t0)  # what mask keeps of it: nothing
    assert lo > hi


def test_missing_pyarrow_is_one_line_and_heavy_imports_stay_out(demo, tmp_path) -> None:
    log, _ = demo
    code = (
        "import sys; sys.modules['pyarrow'] = None; from armctl.cli.main import main; "
        f"main(['export', {str(log)!r}, '-o', {str(tmp_path / 'x')!r}])"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [
        "armctl: error: --format: Parquet export needs pyarrow: pip install 'armctl[export]'"
    ]
    assert not (tmp_path / "x").exists()
    code = (
        "import sys; from armctl.cli.main import build_app; build_app(); "
        "print(sorted(m for m in ('pyarrow', 'scipy', 'duckdb') if m in sys.modules))"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0 and r.stdout.strip() == "[]", r.stderr


def test_csv_writers_agree_and_json_fast_path_is_the_general_one() -> None:
    import copy
    import csv as csvmod
    import io

    from armctl.export import csv_out, flatten

    n = 7
    s = np.empty(n, object)
    s[:] = ["a,b", None, 'q"x', "line\nbreak", "plain", "", "é"]
    cols = {
        "i": np.array([1, 2, -3, 0, 5, 6, 2**62]),
        "f": np.array([np.nan, -0.0, 1e-7, 0.1 + 0.2, 1e300, 5.0, -2.5]),
        "b": np.array([True, False] * 3 + [True]),
        "u": np.arange(n, dtype=np.uint8),
        "s": s,
    }
    py = list(csvmod.reader(io.StringIO(csv_out.table_text(cols), newline="")))
    ar = list(csvmod.reader(io.StringIO(csv_out.arrow_bytes(cols).decode(), newline="")))
    assert py[0] == ar[0] == list(cols)
    for a, b in zip(py[1:], ar[1:], strict=True):
        if a[1] or b[1]:
            assert float(a[1]) == float(b[1])
            assert np.signbit(float(a[1])) == np.signbit(float(b[1]))
        assert a[:1] + a[2:] == b[:1] + b[2:]
    assert py[1][0] == "1" and py[1][1] == "" and py[2][4] == "" and py[4][4] == "line\nbreak"

    base = {"sample": 1, "tags": {}, "pts": list(range(40)),
            "markers": [{"name": "tip", "position_mm": [1.0, 2, 3]},
                        {"name": "s1", "position_mm": [4, 5, 6]}]}  # fmt: skip

    def scene(n):
        points = [{"x": float(i), "y": 2.0 * i} for i in range(n)]
        return {"e": [{"id": "b", "l": [{"p": points, "c": {"r": 1.0}}]}], "t": {"s": 1}}

    def variants(change):
        objs = [copy.deepcopy(base) for _ in range(4)]
        change(objs)
        return objs

    cases = [
        variants(lambda o: o[1]["markers"][0].update(position_mm=None)),
        variants(lambda o: o[2].update(tags={"a": "x"})),
        variants(lambda o: o[3].update(markers=o[3]["markers"][:1])),
        variants(lambda o: o[1].update(pts=[1, 2])),
        variants(lambda o: o[1].update(sample=[1, 2])),
        variants(lambda o: o[2]["markers"][0]["position_mm"].__setitem__(0, "a")),
        variants(lambda o: o[1]["markers"][1].update(name="zz")),
        [{"a": 1}, {"a": True}, {"b": None}],
        [[1, 2], [3, 4]],
        # shapes that alternate (a protocol step's tags), lists of text kept as JSON text
        [{"a": 1, "t": {"x": 1}}, {"a": 2, "t": {"y": "q", "ch": ["s1c1"]}},
         {"a": 3, "t": {"x": 2}}, {"a": 4, "t": {"y": "r", "ch": ["s2c1", "s2c2"]}},
         {"a": 5, "t": {"y": "s", "ch": ["s1c2"]}}, {"t": {"x": 3}, "a": 6}],
        [{"c": ["a", "b"]}, {"c": [1, 2]}],  # a list of text, then of numbers
        [{"c": ["a", "b"]}, {"c": [{"x": 1}, {"x": 2}]}],  # ... then of objects
        [{"c": ["a", 1]}, {"c": {"x": 1, "y": 2}}, {"c": "ab"}],
        [{"a_b": 1, "a": {"b": 2}}, {"a_b": 3, "a": {"b": 4}}],  # two leaves, one key
        [{f"k{i}": i, "n": i} for i in range(flatten.MAX_SHAPES + 5)],  # past MAX_SHAPES
        # deep containers (a scene's entities, lines, points), each bound once in the
        # compiled shape: one that changes kind, length or goes missing below the first
        [scene(2), scene(3), scene(2), scene(1)],  # a list's length
        [scene(2), {"e": {"l": []}}, scene(2), {"e": [{"l": []}]}, scene(2)],  # a kind, a gap
        [scene(2), {"e": [{"id": "b", "l": [{"p": [{"x": 1.0}, {"x": 2.0, "y": 3.0}],
                                                "c": {"r": 1.0}}]}], "t": {"s": 1}}],
        [scene(2), {"e": [{"l": [{"p": 5}]}]}],  # a list that becomes a number: _flat
    ]  # fmt: skip
    for objs in cases:
        fast, general = flatten.from_json(objs), flatten._generic(objs, ())
        assert list(fast) == list(general)
        for k in fast:
            assert fast[k].dtype == general[k].dtype, k
            assert np.array_equal(fast[k], general[k], equal_nan=fast[k].dtype.kind == "f"), k


def test_an_empty_binary_topic_has_its_columns() -> None:
    from armctl.export import flatten

    empty = np.zeros(0, dtype=[("log_time_ns", "<i8"), ("kpa", "<f8", (6,)), ("ok", "?")])
    cols = flatten.from_structured(empty, CHAMBERS, (), {"source": "x"})
    assert list(cols) == ["log_time_ns", *[f"{c}_kpa" for c in CHAMBERS], "ok", "source"]
    assert all(len(c) == 0 for c in cols.values()) and cols["s1c1_kpa"].dtype == np.float64
    digests = np.zeros(2, dtype=[("frame_index", "<i8"), ("sha256", "u1", (32,))])
    digests["sha256"][1] = np.frombuffer(hashlib.sha256(b"x").digest(), np.uint8)
    cols = flatten.from_structured(digests, CHAMBERS)
    assert cols["sha256"].tolist() == ["00" * 32, hashlib.sha256(b"x").hexdigest()]


def test_json_topics_read_in_batches_give_the_same_columns(demo, monkeypatch) -> None:
    from armctl.export import flatten, tables
    from armctl.log.reader import open_log

    log = open_log(demo[0])
    json_topics = [t for t in log.topics() if log.layout(t) is None]
    whole = {t: tables.json_columns(log, t) for t in json_topics}
    monkeypatch.setattr(tables, "JSON_BATCH", 3)
    for t in json_topics:
        times, cols = tables.json_columns(log, t)
        assert times.tolist() == whole[t][0].tolist()
        assert list(cols) == list(whole[t][1]), t
        for k, v in cols.items():
            w = whole[t][1][k]
            assert v.dtype == w.dtype and np.array_equal(v, w, equal_nan=v.dtype.kind == "f")
    objs = [{"a": 1}, {"a": 2}, {"a": "x"}, {"b": True}, {"a": 1.5}]
    batches = [objs[:2], objs[2:3], objs[3:4], objs[4:]]
    joined = flatten.concat([(len(b), flatten.from_json(b)) for b in batches])
    once = flatten.from_json(objs)
    assert list(joined) == list(once) == ["a", "b"]
    assert joined["a"].tolist() == once["a"].tolist() == ["1", "2", "x", None, "1.5"]
    assert np.array_equal(joined["b"], once["b"], equal_nan=True)


@pytest.mark.parametrize("batch", [16384, 5])
@pytest.mark.parametrize("window", [(0.2, 0.6), "between 3D", (None, 0.5), (0.7, None)])
def test_a_window_gives_the_whole_tables_rows_in_it(demo, monkeypatch, batch, window) -> None:
    # --start/--end read only the window's chunks (Log.columns and iter_raw with a span) but
    # for the steps, and a JSON topic of at most JSON_BATCH messages (read whole: the log's
    # columns); the tables are the whole log's tables cut to the window, whatever is
    # skipped. The demo run lasts 0.9 s; batch=5: the 3D topics (9 messages) count as big,
    # and the window "between 3D" (between their first two messages, 10 Hz) holds samples
    # but none of their messages (their columns all the same)
    from armctl.export import tables
    from armctl.log.reader import open_log

    log = open_log(demo[0])
    plans = tables.plan_tables(log)
    whole = tables.read_tables(log, plans)
    if window == "between 3D":
        first, second = whole["tf"]["t_s"][:2].tolist()
        window = (first + 0.001, second - 0.001)
    monkeypatch.setattr(tables, "JSON_BATCH", batch)
    lo, hi = (
        (-np.inf if window[0] is None else window[0]),
        (np.inf if window[1] is None else window[1]),
    )
    got = tables.read_tables(open_log(demo[0]), plans, tables.Window(*window))
    assert list(got) == list(whole)
    n = len(whole["pressure_measured"]["t_s"])
    assert 0 < len(got["pressure_measured"]["t_s"]) < n  # a window inside the run
    for name, cols in whole.items():
        if name == "protocol_step":  # a step is kept while it lasts into the window
            keep = (cols["end_t_s"] >= lo) & (cols["t_s"] <= hi)
        else:
            keep = (cols["t_s"] >= lo) & (cols["t_s"] <= hi)
        assert list(got[name]) == list(cols), name
        for k, v in cols.items():
            g, w = got[name][k], v[keep]
            assert g.dtype == w.dtype, (name, k)
            if g.dtype.kind == "f":  # t_s and end_t_s are computed: a tolerance
                _close(g, w)
            else:
                assert np.array_equal(g, w), (name, k)


def test_export_counts_tables_on_a_terminal_and_q_hides_it(demo, tmp_path) -> None:
    from _pty_helpers import on_a_terminal

    log, _ = demo
    args = ("export", str(log), "--format", "csv", "--json")
    code, out, term = on_a_terminal(*args, "-o", "a", cwd=tmp_path)
    assert code == 0 and json.loads(out)["ok"] and "tables" in term and "export" in term
    code, out, term_q = on_a_terminal(*args, "-o", "b", "--quiet", cwd=tmp_path)
    assert code == 0 and json.loads(out)["ok"] and "tables" not in term_q
