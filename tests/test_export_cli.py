"""armctl export and armctl runs read a plain command line without typer (start-up): the
options they read, the lines they leave to typer, the same result either way, and the
modules a plain line never imports."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from _export_helpers import tiny_log

from armctl.cli.export_cmd import fast_args as export_args
from armctl.cli.main import build_app
from armctl.cli.runs_cmd import fast_args as runs_args


def test_plain_lines_are_read_and_odd_ones_left_to_typer() -> None:
    got = export_args(["export", "x.mcap", "--topics", "/a,/b", "-o", "out", "--start=1.5",
                       "--end", "2e1", "-q", "--force", "--json", "--format", "csv"])  # fmt: skip
    assert got == {
        "source": Path("x.mcap"), "out": Path("out"), "fmt": "csv", "topics": "/a,/b",
        "start": 1.5, "end": 20.0, "quiet": True, "force": True, "as_json": True,
    }  # fmt: skip
    assert export_args(["export", "x.mcap", "--out", "o"]) == {
        "source": Path("x.mcap"), "out": Path("o"), "fmt": "parquet", "topics": None,
        "start": None, "end": None, "quiet": False, "force": False, "as_json": False,
    }  # fmt: skip
    for odd in (
        ["export", "x.mcap"],  # -o missing: typer says so
        ["export", "-o", "o"],  # the log missing
        ["export", "x.mcap", "-o", "o", "--help"],
        ["export", "x.mcap", "-o", "o", "--bogus"],
        ["export", "x.mcap", "-o", "o", "--force", "--force"],
        ["export", "x.mcap", "-o", "o", "--out", "p"],  # -o and --out: one option twice
        ["export", "x.mcap", "y.mcap", "-o", "o"],
        ["export", "x.mcap", "-o=o"],  # click reads -o=o as the value "=o"
        ["export", "x.mcap", "-o", "o", "--start", "abc"],
        ["export", "x.mcap", "-o", "o", "--start", "-1"],
        ["export", "x.mcap", "-o", "o", "--start="],
        ["export", "x.mcap", "-o", "o", "--topics"],
        ["export", "x.mcap", "-qo", "o"],
        ["export", "x.mcap", "-o", "o", "--", "y"],
        ["run", "x.yaml"],
        [],
    ):
        assert export_args(odd) is None, odd
    assert runs_args(["runs"]) == {
        "folder": Path("runs"), "where": None, "sort": None, "export": None, "fmt": "parquet",
        "quiet": False, "force": False, "as_json": False,
    }  # fmt: skip
    got = runs_args(["runs", "lab", "--where", "protocol = 'a-b'", "--export", "o", "--json"])
    assert got is not None and got["where"] == "protocol = 'a-b'" and got["export"] == Path("o")
    assert runs_args(["runs", "lab", "--sort", "-start_ns"]) is None  # typer reads -FIELD


def test_fast_and_typer_lines_give_the_same_export(tmp_path, capsys) -> None:
    from armctl.cli.export_cmd import fast_main

    log = tiny_log(tmp_path / "a.mcap")
    line = ["export", str(log), "--format", "parquet", "--start", "0.1", "--json"]
    fast_main(export_args([*line, "-o", str(tmp_path / "fast")]))
    fast = json.loads(capsys.readouterr().out)
    build_app("armctl.cli.export_cmd")(
        args=[*line, "-o", str(tmp_path / "typer")], prog_name="armctl", standalone_mode=False
    )
    slow = json.loads(capsys.readouterr().out)
    for res in (fast, slow):
        res.pop("elapsed_s")
        res.pop("out")
        for r in res["runs"]:
            r["files"] = [Path(f).name for f in r["files"]]
            for t in r["tables"]:
                t["file"] = Path(t["file"]).name
    assert fast == slow and fast["rows"] > 0
    for name in ("pressure_measured", "protocol_step", "protocol_capture"):
        a = pq.read_table(tmp_path / "fast" / f"{name}.parquet")
        b = pq.read_table(tmp_path / "typer" / f"{name}.parquet")
        assert a.to_pydict() == b.to_pydict(), name


@pytest.mark.parametrize("command", ["export", "runs"])
def test_a_plain_line_never_imports_typer(tmp_path, command) -> None:
    d = tmp_path / "lab"
    d.mkdir()
    log = tiny_log(d / "a.mcap")
    args = (
        [command, str(log), "-o", str(tmp_path / "out"), "--json"]
        if command == "export"
        else [command, str(d), "--json"]
    )
    code = (
        "import sys\nfrom armctl.cli.main import main\ntry:\n"
        f"    main({args!r})\nexcept SystemExit as e:\n    code = e.code\n"
        "print(code, sorted(m for m in ('typer', 'pydantic', 'rich', 'scipy') "
        "if m in sys.modules), file=sys.stderr)"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert json.loads(r.stdout)["ok"], r.stderr
    assert r.stderr.strip().splitlines()[-1] == "0 []"


@pytest.mark.parametrize("writers", [1, 2])
def test_a_failed_write_stops_the_export_with_its_error(tmp_path, monkeypatch, writers) -> None:
    from armctl.errors import LogWriteFailed
    from armctl.export import job as jb
    from armctl.export import parquet_out

    log = tiny_log(tmp_path / "a.mcap")
    real, calls = parquet_out.write, []

    def write(path, cols, kv, *, force):
        calls.append(path.name)
        if len(calls) == 2:  # the writer thread's error reaches the command
            raise LogWriteFailed("disk full")
        real(path, cols, kv, force=force)

    monkeypatch.setattr(parquet_out, "write", write)
    monkeypatch.setattr(jb, "WRITERS", writers)
    monkeypatch.setattr(jb, "SMALL_WRITERS", 0)
    job = jb.plan_export([log], tmp_path / "out", "parquet")
    with pytest.raises(LogWriteFailed, match="disk full"):
        jb.run_export(job)
    files = sorted(p.name for p in (tmp_path / "out").iterdir())
    assert len(job.logs[0].plans) == 3 and calls[1] not in files
    if writers == 1:  # one at a time: nothing is handed out after the failed write
        assert calls == files + [calls[1]] and len(files) == 1
    else:  # the third may have started beside the failed one: whole files, nothing temporary
        assert set(files) <= set(calls) and len(files) in (1, 2)
        for f in files:
            assert pq.read_table(tmp_path / "out" / f).num_rows >= 0


def test_sources_are_hashed_beside_the_start_up(tmp_path) -> None:
    import hashlib

    from armctl.export.meta import Hashes

    a, b = tmp_path / "a.mcap", tmp_path / "b.mcap"
    a.write_bytes(b"x" * 3_000_000)
    b.write_bytes(b"y")
    gone = tmp_path / "gone.mcap"
    hashes = Hashes([a, gone])
    assert hashes.get(a) == hashlib.sha256(a.read_bytes()).hexdigest()
    assert hashes.get(b) == hashlib.sha256(b"y").hexdigest()  # not listed: hashed by get
    with pytest.raises(FileNotFoundError):
        hashes.get(gone)


def test_per_sample_tables_are_read_first_the_biggest_first(tmp_path) -> None:
    from armctl.export.job import plan_export, read_order, run_export
    from armctl.export.tables import TablePlan

    plans = [
        TablePlan("protocol_step", "/protocol/step", "armctl.ProtocolStep", 3000, 0),
        TablePlan("pressure_command", "/pressure/command", "c", 100, 84),
        TablePlan("pressure_measured", "/pressure/measured", "m", 100, 93),
        TablePlan("protocol_capture", "/protocol/capture", "armctl.Capture", 5000, 0),
    ]
    got = [p.name for p in read_order(plans)]
    assert got == ["pressure_measured", "pressure_command", "protocol_capture", "protocol_step"]
    # the result and a .mat file keep the plan's order
    log = tiny_log(tmp_path / "a.mcap")
    job = plan_export([log], tmp_path / "x.mat", "mat")
    names = [p.name for p in job.logs[0].plans]
    res = run_export(job)
    assert [t["name"] for t in res["runs"][0]["tables"]] == names
    import scipy.io

    fields = [k for k in scipy.io.whosmat(tmp_path / "x.mat") if k[0] != "meta"]
    assert [f[0] for f in fields] == names


CTRL_C = """
import json, os, signal, sys, threading, time
from pathlib import Path
from armctl.export import job as jb, parquet_out
jb.WRITERS, jb.SMALL_WRITERS = 1, 0
real, calls = parquet_out.write, []
started, release = threading.Event(), threading.Event()

def write(path, cols, kv, *, force):
    calls.append(path.name)
    started.set()
    release.wait(10)  # the first write is under way when Ctrl-C comes
    real(path, cols, kv, force=force)

def ctrl_c():
    started.wait(10)
    os.kill(os.getpid(), signal.SIGINT)
    time.sleep(0.3)
    release.set()

parquet_out.write = write
job = jb.plan_export([Path(sys.argv[1])], Path(sys.argv[2]), "parquet")
threading.Thread(target=ctrl_c).start()
try:
    jb.run_export(job)
    got = "finished"
except KeyboardInterrupt:
    got = "interrupted"
print(json.dumps({"got": got, "calls": calls, "tables": len(job.logs[0].plans)}))
"""


def test_ctrl_c_ends_the_write_under_way_and_begins_none(tmp_path) -> None:
    log, out = tiny_log(tmp_path / "a.mcap"), tmp_path / "out"
    r = subprocess.run(
        [sys.executable, "-c", CTRL_C, str(log), str(out)], capture_output=True, text=True
    )
    res = json.loads(r.stdout)
    assert res["got"] == "interrupted" and res["tables"] == 3, r.stderr
    files = sorted(p.name for p in out.iterdir())
    assert files == res["calls"] and len(files) == 1  # the one under way, whole; none after
    assert pq.read_table(out / files[0]).num_rows > 0
