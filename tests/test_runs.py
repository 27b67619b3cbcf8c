"""armctl runs (issue 21): the catalogue reads summaries only, its index follows the folder
(stale, deleted, damaged logs), --where is SQL that can do no harm, --export exports."""

from __future__ import annotations

import json
import os
import sqlite3
from pathlib import Path

import pytest
from _export_helpers import json_doc_keys, tiny_log, truncated_copy
from _run_helpers import armctl

from armctl.catalogue import index, query
from armctl.cli.runs_cmd import list_runs
from armctl.errors import InputError


@pytest.fixture
def lab(tmp_path) -> Path:
    d = tmp_path / "lab"
    d.mkdir()
    tiny_log(d / "a.mcap", protocol="s-motion", exit_code=0, n=30,
             extra_meta={"lab": {"operator": "ana"}})  # fmt: skip
    tiny_log(d / "b.mcap", protocol="s-motion", exit_code=1, n=20)
    tiny_log(d / "c.mcap", protocol="identification", exit_code=0, n=25)
    return d


def _zero_chunks(path: Path) -> int:
    """Zero every chunk record's bytes (the summary and indexes stay): what is left is only
    readable by a reader that never reads messages."""
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    data = bytearray(path.read_bytes())
    for ci in chunks:
        data[ci.chunk_start_offset : ci.chunk_start_offset + ci.chunk_length] = bytes(
            ci.chunk_length
        )
    path.write_bytes(bytes(data))
    return len(chunks)


def test_lists_from_summaries_only_and_filters(lab) -> None:
    assert _zero_chunks(lab / "a.mcap") > 0  # messages unreadable, summary intact
    res = list_runs(lab, None, None)
    rows = {r["name"]: r for r in res["runs"]}
    assert set(rows) == {"a", "b", "c"} and res["logs_read"] == 3
    a = rows["a"]
    assert a["state"] == "complete" and a["samples"] == 30 and a["protocol"] == "s-motion"
    assert a["exit_code"] == 0 and a["backend"] == "fake" and a["arm"] == "built-in"
    assert a["topics"] == "/pressure/measured,/protocol/capture,/protocol/step"
    assert json.loads(a["lab"]) == {"lab": {"operator": "ana"}}
    assert a["duration_s"] == pytest.approx(0.29)
    got = list_runs(lab, "protocol = 's-motion' and exit_code = 0", None)["runs"]
    assert [r["name"] for r in got] == ["a"]
    got = list_runs(lab, "json_extract(lab, '$.lab.operator') = 'ana'", "-samples")["runs"]
    assert [r["name"] for r in got] == ["a"]
    assert [r["name"] for r in list_runs(lab, None, "-samples")["runs"]] == ["a", "c", "b"]


def test_index_follows_the_folder(lab) -> None:
    assert list_runs(lab, None, None)["logs_read"] == 3
    warm = list_runs(lab, None, None)
    assert warm["logs_read"] == 0 and warm["index"] == str(lab / index.INDEX_NAME)
    tiny_log(lab / "new.mcap", protocol="x", n=10)
    (lab / "b.mcap").unlink()
    (lab / "c.mcap").unlink()
    tiny_log(lab / "c.mcap", protocol="replaced", n=12)  # same path, other size/mtime
    res = list_runs(lab, None, "name")
    assert res["logs_read"] == 2
    assert [(r["name"], r["protocol"]) for r in res["runs"]] == [
        ("a", "s-motion"), ("c", "replaced"), ("new", "x")
    ]  # fmt: skip
    with sqlite3.connect(lab / index.INDEX_NAME) as db:  # an index of another version
        db.execute("PRAGMA user_version = 1")
    assert list_runs(lab, None, None)["logs_read"] == 3
    (lab / index.INDEX_NAME).write_bytes(b"not sqlite at all" * 10)  # a damaged index: rebuilt
    again = list_runs(lab, None, None)
    assert again["count"] == 3 and again["logs_read"] == 3


def test_damaged_truncated_and_foreign_files_are_listed(lab) -> None:
    truncated_copy(lab / "a.mcap", lab / "cut.mcap", 0.5)
    (lab / "junk.mcap").write_bytes(b"hello, not a log")
    data = bytearray((lab / "c.mcap").read_bytes())
    data[-400:-8] = bytes(392)  # the summary and footer zeroed, the magic kept
    (lab / "zeroed.mcap").write_bytes(bytes(data))
    r = armctl("runs", str(lab), "--json")
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
    rows = {x["name"]: x for x in json.loads(r.stdout)["runs"]}
    assert rows["cut"]["state"] == "truncated" and rows["cut"]["error"]
    assert 0 < rows["cut"]["samples"] < 30
    assert rows["junk"]["state"] == "unreadable" and "not an MCAP file" in rows["junk"]["error"]
    assert rows["zeroed"]["state"] in ("truncated", "damaged") and rows["zeroed"]["error"]
    h = armctl("runs", str(lab))
    assert h.returncode == 0 and "cut: truncated" in h.stdout


def test_where_unknown_field_and_harmless_sql(lab) -> None:
    r = armctl("runs", str(lab), "--where", "operator = 'ana'")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert "unknown field 'operator'" in r.stderr and "protocol, arm, rig" in r.stderr
    db_path = lab / index.INDEX_NAME
    assert not db_path.exists()  # a refusal leaves no file: the index is not written yet
    list_runs(lab, None, None)
    for bad in (
        "1=1; DROP TABLE runs",
        "name in (select name from sqlite_master)",
        "load_extension('x') = 1",
        "1) UNION SELECT * FROM pragma_table_info('runs') --",
    ):
        with pytest.raises(InputError):
            list_runs(lab, bad, None)
    with pytest.raises(InputError, match="--sort"):
        list_runs(lab, None, "nope")
    with sqlite3.connect(db_path) as db:
        assert db.execute("SELECT count(*) FROM runs").fetchone()[0] == 3
    assert query.FUNCTIONS.isdisjoint({"load_extension", "writefile", "readfile"})


def test_runs_export_to_parquet_hive(lab) -> None:
    import duckdb

    out = lab.parent / "exported"
    r = armctl("runs", str(lab), "--where", "protocol = 's-motion'", "--export", str(out),
               "--format", "parquet", "--json")  # fmt: skip
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    assert set(res) == json_doc_keys("runs") | {"export"}
    assert set(res["export"]) == json_doc_keys("export")
    assert res["export"]["layout"] == "hive" and len(res["export"]["runs"]) == 2
    got = duckdb.sql(
        f"select run, count(*) from read_parquet('{out}/*/pressure_measured.parquet', "
        "hive_partitioning=true) group by run order by run"
    ).fetchall()
    assert got == [("a", 30), ("b", 20)]
    assert not os.path.exists(out / "run=c")
