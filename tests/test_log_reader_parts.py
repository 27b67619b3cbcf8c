"""The reader's parts (armctl.log.records, summary, indexed, stream_scan, columns, json_reads)
behind the Log facade: the opcodes and the magic agree with the mcap package, stream items are
typed, ``armctl.open_log`` is the documented entry point, a table converts as documented, and
armctl installs as a pure-Python wheel."""

from __future__ import annotations

import re
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from mcap.exceptions import EndOfFile
from mcap.opcode import Opcode as McapOpcode
from mcap.writer import MCAP0_MAGIC

import armctl
from armctl.log import cdr, records, topics
from armctl.log.reader import open_log
from armctl.log.stream_scan import StreamWalker
from armctl.log.writer import LogWriter

ROOT = Path(__file__).resolve().parents[1]


def _write(path: Path, n: int = 300) -> None:
    w = LogWriter(path, chunk_size=2048)
    lay = topics.pressure_command(3)
    w.register_layout("/pressure/command", lay)
    w.register("/log", "foxglove.Log")
    for i in range(n):
        t = 1_000 + i * 10_000_000
        w.write_encoded("/pressure/command", lay.pack(sample=i, t_mono_ns=t, step_index=0,
                                                      kpa=[i, -0.0, np.nan]), t)  # fmt: skip
        if i % 50 == 0:
            w.write_encoded("/log", b'{"message":"m%d"}' % i, t)
    w.attach("rig/x.yaml", b"a: 1\n", "application/yaml")
    w.close({"exit_code": "0", "reason": "done"})


def test_opcodes_and_magic_are_the_mcap_packages() -> None:
    assert {o.name: int(o) for o in records.Opcode} == {o.name: int(o) for o in McapOpcode}
    assert records.MAGIC == MCAP0_MAGIC
    # the magic's bytes are written out once in armctl (the writer takes records.MAGIC)
    pattern = re.compile(r"MCAP0\\r\\n")
    spelled = [p for p in (ROOT / "armctl").rglob("*.py") if pattern.search(p.read_text())]
    assert spelled == [ROOT / "armctl/log/records.py"], spelled


def test_armctl_open_log_is_the_reader_and_import_armctl_stays_cheap(tmp_path: Path) -> None:
    assert armctl.open_log is open_log
    code = "import sys, armctl; assert 'armctl.log.reader' not in sys.modules"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr


def test_header_and_metadata_read_as_mcaps_reader_has_them_without_it(tmp_path: Path) -> None:
    """Opening a finished log and reading its metadata read the Header and Metadata records
    where the summary says, with mcap's record classes but not its reader (its import is
    ~8 ms of an export's start); the same values as mcap's SeekingReader, and a header cut
    short is a ValueError."""
    from mcap.reader import FOOTER_SIZE, SeekingReader

    from armctl.log.summary import FOOTER_SIZE as OURS

    assert OURS == FOOTER_SIZE
    p = tmp_path / "x.mcap"
    _write(p)
    code = (
        "import sys\nfrom armctl.log.reader import open_log\n"
        f"log = open_log({str(p)!r}); meta = log.metadata()\n"
        "print(log.profile, log.library, sorted(meta), 'mcap.reader' in sys.modules)"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    with open(p, "rb") as f:
        mr = SeekingReader(f)
        header = mr.get_header()
        theirs = {m.name: dict(m.metadata) for m in mr.iter_metadata()}
    log = open_log(p)
    assert (log.profile, log.library) == (header.profile, header.library)
    assert log.metadata() == theirs and theirs
    mine = log.metadata()  # read once; each call a copy the caller may change
    next(iter(mine.values()))["x"] = "changed"
    assert log.metadata() == theirs
    assert r.stdout.split()[-1] == "False", r.stdout  # mcap's reader not imported
    with open(p, "rb") as f:
        assert records.read_header(f, p.stat().st_size).library == header.library
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(p.read_bytes()[:20])  # the magic and part of the header
    with open(cut, "rb") as f, pytest.raises(ValueError):
        records.read_header(f, cut.stat().st_size)


def test_stream_items_are_typed_and_name_their_channel(tmp_path: Path) -> None:
    p = tmp_path / "x.mcap"
    _write(p)
    log = open_log(p)
    ids = {t: i.channel_id for t, i in log.topics().items()}
    raw = list(log.iter_raw())
    assert raw and all(isinstance(m, records.Message) for m in raw)
    assert {(m.topic, m.channel_id) for m in raw} == set(ids.items())
    assert raw[0].topic == "/pressure/command" and raw[0].log_time_ns == 1_000
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(p.read_bytes()[: p.stat().st_size * 3 // 4])
    kinds = set()
    walker = StreamWalker(cut, topics=None, want_data=False, count=True, warn=lambda _w: None)
    with pytest.raises(EndOfFile):  # the cut: the walker stops there
        for item in walker:
            kinds.add(type(item))
    assert kinds <= {records.Message, records.Counted, records.MetadataRecord, records.Attachment}
    assert records.Counted in kinds  # chunks counted from their message indexes, not read
    streamed = list(open_log(cut).iter_raw())
    assert streamed
    for topic in ids:  # file order, not log-time order: each topic's messages a prefix
        mine = [m for m in streamed if m.topic == topic]
        assert mine == [m for m in raw if m.topic == topic][: len(mine)]


def test_a_table_converts_as_documented(tmp_path: Path) -> None:
    p = tmp_path / "x.mcap"
    _write(p)
    t = armctl.open_log(p).table("/pressure/command")
    cols = {k: list(t[k]) if t[k].ndim > 1 else t[k] for k in t.dtype.names}
    assert list(cols) == ["log_time_ns", "sample", "t_mono_ns", "step_index", "kpa"]
    assert len(cols["kpa"]) == 300 and np.signbit(cols["kpa"][7][1]) and np.isnan(cols["kpa"][7][2])
    assert np.array_equal(cols["sample"], np.arange(300))
    assert t["kpa"].shape == (300, 3) and t.dtype["log_time_ns"] == np.int64
    assert isinstance(t, np.ndarray) and cdr.HEADER == b"\x00\x01\x00\x00"


def test_armctl_builds_as_a_pure_python_wheel(tmp_path: Path) -> None:
    src = tmp_path / "src"  # a copy: building writes build/ and egg-info next to the sources
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        (src / name).write_bytes((ROOT / name).read_bytes())
    assert not (ROOT / "setup.py").exists()
    subprocess.run(
        ["cp", "-r", str(ROOT / "armctl"), str(src / "armctl")], check=True, timeout=60
    )
    r = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
         "-w", str(tmp_path / "dist"), str(src)],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    (wheel,) = (tmp_path / "dist").glob("armctl-*.whl")
    assert wheel.name.endswith("-py3-none-any.whl"), wheel.name
    names = zipfile.ZipFile(wheel).namelist()
    assert "armctl/log/reader.py" in names and "armctl/data/foxglove/Log.json" in names
    assert not [n for n in names if n.endswith((".so", ".c", ".pyd"))]
