"""Damaged logs never crash or hang a reader: info, replay (dry run, predict-only, on the fake
rig), analyze, calibrate and import-markers on logs damaged here from a real run's log.
Each either succeeds with warnings naming what was skipped, or is one InputError (exit 2);
memory stays bounded and the input is never modified."""

from __future__ import annotations

import hashlib
import json
import random
import resource
import struct
import subprocess
from pathlib import Path

import pytest
from _log_helpers import rewrite
from _run_helpers import PROTOCOLS, PY, armctl
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from armctl.analysis.analyze import analyze_log
from armctl.analysis.calibrate import calibrate
from armctl.analysis.markers import import_markers
from armctl.cli.info_cmd import log_info
from armctl.errors import InputError
from armctl.log.reader import open_log
from armctl.model import load_arm
from armctl.replay.drive import replay_log
from armctl.replay.predict_only import predict_only


@pytest.fixture(scope="module")
def work(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("damaged")
    for proto, ts in (("s-motion.yaml", "0.005"), ("identification.yaml", "0.004")):
        r = armctl(
            "run",
            str(PROTOCOLS / proto),
            "--time-scale",
            ts,
            "--rate",
            "200",
            "--tracker",
            "fake",
            "--out",
            str(d / f"{proto[:-5]}.mcap"),
            "-q",
            "--backend-opt",
            "seed=1",
        )
        assert r.returncode == 0, r.stderr
    (d / "m.csv").write_text("time_s,marker,x_mm,y_mm,z_mm\n0.0,tip,0,0,300\n0.4,tip,1,0,300\n")
    return d


def chunk_offsets(path: Path, topic: str = "/pressure/command") -> list[tuple[int, int]]:
    """(offset, length) of the chunks holding ``topic`` (every reader reads it)."""
    log = open_log(path)
    assert log.complete
    cid = log.topics()[topic].channel_id
    return [
        (c.chunk_start_offset, c.chunk_length)
        for c in log._summary.chunk_indexes
        if cid in c.message_index_offsets
    ]


def damaged(src: Path, dst: Path, kind: str, rng: random.Random) -> Path:
    data = bytearray(src.read_bytes())
    chunks = chunk_offsets(src)
    if kind == "truncated":
        data = data[: rng.randrange(8, len(data))]
    elif kind == "bit flips in a chunk":
        off, n = rng.choice(chunks)
        for _ in range(rng.randint(1, 6)):
            i = off + 9 + rng.randrange(50, n - 9)
            data[i] ^= 1 << rng.randrange(8)
    elif kind == "wrong magic":
        data[:8] = b"\x89MCAP1\r\n"
    elif kind == "zeroed block":
        i = rng.randrange(len(data))
        data[i : i + 4096] = bytes(len(data[i : i + 4096]))
    elif kind == "length past the end":
        off, _ = rng.choice(chunks)
        data[off + 1 : off + 9] = struct.pack("<Q", 2**62)  # the chunk record claims 4 EiB
    elif kind == "chunk claims a huge size":
        off, _ = rng.choice(chunks)
        data[off + 9 + 16 : off + 9 + 24] = struct.pack("<Q", 2**40)  # uncompressed size
    else:
        raise ValueError(kind)
    dst.write_bytes(bytes(data))
    return dst


WEIRD = [None, -1, 2**70, 1.5, "x", [], {}, [None], ["a"] * 6, {"a": 1}, True]


def wrong_shapes(src: Path, dst: Path, topic: str, rng: random.Random) -> Path:
    """The log with some messages of ``topic`` replaced by valid JSON of the wrong shape."""

    binary = open_log(src).layout(topic) is not None  # log format 2's CDR records

    def change(tp: str, data: bytes, _k: int) -> bytes:
        if tp != topic or rng.random() >= 0.3:
            return data
        if binary:  # the wrong shape of a binary message: another length, or not CDR
            return rng.choice(
                [data[: rng.randrange(len(data))], data + b"\x00" * 8, b'{"sample": 1}']
            )
        o = json.loads(data)
        if isinstance(o, dict) and rng.random() < 0.8:
            o[rng.choice([*o, "sample"])] = rng.choice(WEIRD)
        else:
            o = rng.choice(WEIRD)
        return json.dumps(o).encode()

    return rewrite(src, dst, change)


ARM = load_arm(None)


def every_reader(log: Path, ident: Path, work: Path) -> list[str]:
    """Run each reader; return the warnings they gave. Only InputError may escape them."""
    warnings: list[str] = []
    out = work / "out.mcap"
    calls = {
        "info": lambda: log_info(log)["warnings"],
        "replay --dry-run": lambda: replay_log(log, dry_run=True)["skipped"]["notes"],
        "replay": lambda: replay_log(log, rate=10, out=out, install_signals=False, force=True)[
            "skipped"
        ]["notes"],
        "predict-only": lambda: predict_only(log, out, ARM, source_sha256="x", force=True)[
            "skipped"
        ]["notes"],
        "analyze": lambda: analyze_log(log)["warnings"],
        "import-markers": lambda: (
            import_markers(log, work / "m.csv", out, align_to="start", force=True) and []
        ),
        "calibrate": lambda: calibrate(ident, work / "arm.yaml", force=True)["warnings"],
    }
    for name, call in calls.items():
        try:
            got = call()
        except InputError as e:
            assert "\n" not in str(e), (name, str(e))
            continue
        warnings += [f"{name}: {w}" for w in got or []]
    return warnings


KINDS = [
    "truncated",
    "bit flips in a chunk",
    "wrong magic",
    "zeroed block",
    "length past the end",
    "chunk claims a huge size",
]


@pytest.mark.parametrize("kind", KINDS)
def test_every_reader_copes_with_damage(work: Path, kind: str) -> None:
    rng = random.Random(KINDS.index(kind))
    log = damaged(work / "s-motion.mcap", work / "bad.mcap", kind, rng)
    ident = damaged(work / "identification.mcap", work / "bad-ident.mcap", kind, rng)
    before = hashlib.sha256(log.read_bytes()).hexdigest(), hashlib.sha256(ident.read_bytes())
    warnings = every_reader(log, ident, work)
    assert hashlib.sha256(log.read_bytes()).hexdigest() == before[0]  # never modified
    assert hashlib.sha256(ident.read_bytes()).hexdigest() == before[1].hexdigest()
    if kind in ("bit flips in a chunk", "chunk claims a huge size"):
        assert any("chunk at offset" in w for w in warnings), warnings  # says what it skipped


@pytest.mark.parametrize(
    "topic",
    [
        "/pressure/command",
        "/pressure/measured",
        "/protocol/step",
        "/protocol/capture",
        "/prediction/state",
        "/markers/measured",
    ],
)
def test_valid_json_of_the_wrong_shape_is_skipped_and_counted(work: Path, topic: str) -> None:
    rng = random.Random(topic)
    log = wrong_shapes(work / "s-motion.mcap", work / "shape.mcap", topic, rng)
    ident = wrong_shapes(work / "identification.mcap", work / "shape-ident.mcap", topic, rng)
    warnings = every_reader(log, ident, work)
    if topic in ("/pressure/command", "/pressure/measured"):
        assert any("wrong shape" in w for w in warnings), warnings


def test_cli_damaged_log_is_a_warning_or_one_line(work: Path) -> None:
    rng = random.Random(5)
    bad = damaged(work / "s-motion.mcap", work / "cli-bad.mcap", "bit flips in a chunk", rng)
    r = armctl("info", str(bad), "--json")
    assert r.returncode == 0 and "Traceback" not in r.stderr
    assert json.loads(r.stdout)["ok"] is True  # info reads the index, not the chunks
    r = armctl("analyze", str(bad), "--json")
    assert r.returncode in (0, 2) and "Traceback" not in r.stderr
    if r.returncode == 0:
        assert any("chunk at offset" in w for w in json.loads(r.stdout)["warnings"])
    else:
        assert len(r.stderr.strip().splitlines()) == 1
    magic = damaged(work / "s-motion.mcap", work / "cli-magic.mcap", "wrong magic", rng)
    r = armctl(
        "replay",
        str(magic),
        "--predict-only",
        "--arm",
        str(Path(__file__).parents[1] / "armctl/data/default_arm.yaml"),
    )
    assert r.returncode == 2 and r.stderr.strip().endswith("not an MCAP file (bad magic)")


_LIMITED = r"""
import resource, sys
resource.setrlimit(resource.RLIMIT_AS, (int(sys.argv[2]), int(sys.argv[2])))
from armctl.cli.info_cmd import log_info
from armctl.analysis.logdata import load_run
from armctl.errors import InputError
info = log_info(sys.argv[1])
try:
    load_run(sys.argv[1])
except InputError:
    pass
print(info["skipped"], info["truncated"])
"""


@pytest.mark.parametrize("kind", ["length past the end", "chunk claims a huge size"])
def test_memory_stays_bounded(work: Path, kind: str) -> None:
    bad = damaged(work / "s-motion.mcap", work / f"mem-{kind[:5]}.mcap", kind, random.Random(1))
    limit = 1_500_000_000  # 1.5 GB of address space: an allocation of a claimed size fails
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    assert hard == resource.RLIM_INFINITY or hard >= limit
    r = subprocess.run(
        [PY, "-c", _LIMITED, str(bad), str(limit)], capture_output=True, text=True, timeout=120
    )
    assert r.returncode == 0, r.stderr[-2000:]


@settings(max_examples=120, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.data())
def test_fuzz_the_reader(work: Path, data: st.DataObject) -> None:
    src = (work / "s-motion.mcap").read_bytes()
    b = bytearray(src)
    for _ in range(data.draw(st.integers(1, 6))):
        op = data.draw(st.sampled_from(["flip", "zero", "cut", "u64"]))
        i = data.draw(st.integers(0, len(b) - 1))
        if op == "flip":
            b[i] ^= 1 << data.draw(st.integers(0, 7))
        elif op == "zero":
            n = data.draw(st.integers(1, 2048))
            b[i : i + n] = bytes(len(b[i : i + n]))
        elif op == "cut":
            del b[i:]
        else:
            b[i : i + 8] = struct.pack("<Q", data.draw(st.integers(0, 2**64 - 1)))
        if not b:
            b = bytearray(src[:8])
    p = work / "fuzz.mcap"
    p.write_bytes(bytes(b))
    try:
        log = open_log(p)
        log.topics()
        log.metadata()
        log.attachments()
        log.schemas()
        for _ in log.iter_raw():
            pass
        log_info(p)
    except InputError as e:
        assert str(e).startswith(str(p))
