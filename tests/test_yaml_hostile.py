"""Hostile YAML is refused by the one loader (armctl/yamlio.py) for every file type: one
InputError naming the file (and line:col where there is one), quickly, nothing built."""

from __future__ import annotations

import os
import time
from pathlib import Path

import pytest
from _run_helpers import PROTOCOLS, armctl
from hypothesis import given, settings
from hypothesis import strategies as st

from armctl.cameras.config import load_camera_config
from armctl.errors import InputError
from armctl.hal.rig import load_rig
from armctl.model import load_arm
from armctl.protocol import load_protocol
from armctl.sim.truearm import load_true_arm
from armctl.yamlio import MAX_BYTES, MAX_DEPTH, parse_yaml


def _laughs(levels: int = 9, width: int = 9) -> str:
    out = "a0: &a0 [" + ",".join(["lol"] * width) + "]\n"
    for i in range(1, levels + 1):
        out += f"a{i}: &a{i} [" + ",".join([f"*a{i - 1}"] * width) + "]\n"
    return out


def _merges(levels: int = 40) -> str:
    out = "m0: &m0 {x: 1, y: 2}\n"
    for i in range(1, levels + 1):
        out += f"m{i}: &m{i} {{<<: [*m{i - 1}, *m{i - 1}], k{i}: {i}}}\n"
    return out


# name -> (file bytes, message regex, line:col expected in the message)
HOSTILE: dict[str, tuple[bytes, str, bool]] = {
    "billion laughs": (_laughs().encode(), "alias expansion bomb", True),
    "merge-key chain": (_merges().encode(), "merge keys are expanded", True),
    "recursive alias": (b"name: &a [*a]\n", "recursive alias", True),
    "deep flow": (b"name: " + b"[" * 50_000 + b"]" * 50_000, "nested more than", True),
    "deep block": (
        "".join("  " * i + f"k{i}:\n" for i in range(MAX_DEPTH + 5)).encode() + b"  x\n",
        "nested more than",
        True,
    ),
    "int over the digit limit": (b"rate_hz: " + b"9" * 5000 + b"\n", "number literal", True),
    "int overflow": (b"rate_hz: 0x" + b"f" * 40 + b"\n", "too large", True),
    "float overflow": (b"rate_hz: 1.0e+999\n", "overflows", True),
    "NUL": (b"name: a\x00b\n", "NUL", True),
    "control char": (b"name: a\x1b[31mb\n", "control character|ESC", True),
    "not UTF-8": (b"name: caf\xe9\n", "not valid UTF-8", True),
    "bad UTF-16": (b"\xff\xfen\x00a\x00\x00\xd8", "not valid UTF-16", False),
    "over the size limit": (b"# " + b"x" * (MAX_BYTES + 10) + b"\n", "too large", False),
    "bad timestamp": (b"name: 2001-13-45\n", "invalid value", True),
    "python tag": (b"name: !!python/object/apply:os.system [ls]\n", "is not allowed", True),
    "python tag on a scalar": (b"name: !!python/name:os.system x\n", "constructor", True),
}

LOADERS = {
    "protocol": load_protocol,
    "arm": load_arm,
    "rig": load_rig,
    "camera config": load_camera_config,
    "true arm": load_true_arm,
}


@pytest.mark.parametrize("kind", list(LOADERS))
@pytest.mark.parametrize("case", list(HOSTILE))
def test_every_loader_refuses_hostile_yaml(tmp_path: Path, kind: str, case: str) -> None:
    data, pattern, has_pos = HOSTILE[case]
    p = tmp_path / "hostile.yaml"
    p.write_bytes(data)
    t0 = time.process_time()
    with pytest.raises(InputError, match=pattern) as ei:
        LOADERS[kind](p)
    cpu = time.process_time() - t0
    msg = str(ei.value)
    assert msg.startswith(str(p) + (":" if has_pos else ": ")), msg
    assert "\n" not in msg and len(msg) < 400
    assert cpu < 5.0  # generous: refused, not built (the 1 s figure is in benchmarks/)


@pytest.mark.parametrize("kind", list(LOADERS))
@pytest.mark.parametrize("path", ["/dev/zero", "/dev/null", "DIR", "FIFO"])
def test_devices_directories_and_fifos_never_block(tmp_path: Path, kind: str, path: str) -> None:
    if path == "DIR":
        path = str(tmp_path)
    elif path == "FIFO":
        path = str(tmp_path / "fifo")
        os.mkfifo(path)  # opening it for reading would block forever without a writer
    with pytest.raises(InputError, match="device or pipe|directory") as ei:
        LOADERS[kind](Path(path))
    assert str(ei.value).startswith(path + ": ")


def test_utf16_with_a_bom_and_a_utf8_bom_are_read(tmp_path: Path) -> None:
    src = (PROTOCOLS / "demo.yaml").read_text()
    for enc in ("utf-16", "utf-8-sig"):
        p = tmp_path / f"demo-{enc}.yaml"
        p.write_bytes(src.encode(enc))
        assert load_protocol(p).model.name == "demo"


CLI_CASES = {
    "protocol": lambda p: ["run", str(p)],
    "arm": lambda p: ["run", str(PROTOCOLS / "demo.yaml"), "--arm", str(p)],
    "rig": lambda p: ["run", str(PROTOCOLS / "demo.yaml"), "--rig", str(p)],
    "camera config": lambda p: ["run", str(PROTOCOLS / "demo.yaml"), "--cameras", "fake",
                                "--camera-config", str(p)],
    "true arm": lambda p: ["run", str(PROTOCOLS / "demo.yaml"), "--true-arm", str(p)],
}


@pytest.mark.parametrize(
    ("kind", "case"),
    [("protocol", "billion laughs"), ("arm", "deep flow"), ("rig", "NUL"),
     ("camera config", "int over the digit limit"), ("true arm", "merge-key chain")],
)
def test_cli_exit_2_one_line_and_no_log(tmp_path: Path, kind: str, case: str) -> None:
    p = tmp_path / "hostile.yaml"
    p.write_bytes(HOSTILE[case][0])
    r = armctl(*CLI_CASES[kind](p), "--time-scale", "0.05", cwd=tmp_path, timeout=60)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"armctl: error: {p}:"), lines
    assert "Traceback" not in r.stderr
    assert not (tmp_path / "runs").exists()  # nothing ran, no log


def test_dev_zero_as_protocol_on_the_cli(tmp_path: Path) -> None:
    r = armctl("run", "/dev/zero", "--json", cwd=tmp_path, timeout=60)
    assert r.returncode == 2 and r.stderr.strip() == (
        "armctl: error: /dev/zero: is a device or pipe, not a protocol file"
    )


# ---------------------------------------------------------------- fuzzing
PIECES = st.sampled_from(
    [
        "a", "b:", " ", "  ", "\n", "-", "- ", "[", "]", "{", "}", ",", ":", "? ", "&x ", "*x",
        "&y ", "*y", "<<: ", "<<: *x", "!!int ", "!!float ", "!!str ", "!!binary ", "!!set ",
        "!!omap ", "!!timestamp ", "'", '"', "#", "|", ">", "%YAML 1.1\n", "---\n", "...\n",
        "1e999", "1.0e+999", "9" * 80, "0x" + "f" * 30, "0b1", "0o7", ".inf", ".nan", "~",
        "2001-13-45", "2001-12-14t21:59:43.10-05:00", "190:20:30", "\t", "\x00", "\x85",
        "\ufeff", "\u2028", "é", "\\", "\\x00", "&a [*a]", "=",
    ]
)
TEXTS = st.lists(PIECES, max_size=40).map("".join) | st.text(max_size=200)


@settings(max_examples=400)
@given(TEXTS)
def test_fuzz_parse_yaml_only_ever_raises_input_error(text: str) -> None:
    try:
        parse_yaml(text, file="f.yaml")
    except InputError as e:
        assert str(e).startswith("f.yaml") and "\n" not in str(e)


@settings(max_examples=150)
@given(st.binary(max_size=300) | TEXTS.map(lambda t: t.encode("utf-8", "surrogatepass")))
def test_fuzz_protocol_files_only_ever_raise_input_error(tmp_path_factory, data: bytes) -> None:
    p = tmp_path_factory.mktemp("fz") / "p.yaml"
    p.write_bytes(data)
    try:
        load_protocol(p)
    except InputError as e:
        assert str(e).startswith(str(p)) and "\n" not in str(e)
