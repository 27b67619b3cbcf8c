"""A port or firmware path that is not what it claims is the user's input error: one line,
exit 2, nothing moves and no log is written (a directory, /dev/zero, a non-ELF file)."""

from __future__ import annotations

from pathlib import Path

import pytest
from _run_helpers import armctl

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("port", ["/dev/zero", "/tmp", "/dev/null"])
def test_run_on_a_path_that_is_not_a_serial_port(tmp_path: Path, port: str) -> None:
    out = tmp_path / "run.mcap"
    r = armctl(
        "run", str(ROOT / "protocols" / "demo.yaml"), "--backend", "itv0030", "--port", port,
        "--out", str(out),
    )  # fmt: skip
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 2, r.stderr
    assert len(lines) == 1 and "is not a serial port" in lines[0] and port in lines[0]
    assert "Traceback" not in r.stderr
    assert not out.exists()


@pytest.mark.parametrize("cmd", [["board", "info"], ["board", "test"]])
def test_board_tools_on_a_directory(cmd: list[str]) -> None:
    r = armctl(*cmd, "--port", "/tmp", "--json")
    assert r.returncode == 2 and "is not a serial port" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr


def test_emulate_firmware_refuses_a_file_that_is_not_an_avr_image(tmp_path: Path) -> None:
    text = tmp_path / "not.elf"
    text.write_text("hello\n")
    r = armctl("emulate", "--firmware", str(text))
    assert r.returncode == 2 and "not an ELF file" in r.stderr, r.stderr
    host = Path("/bin/ls").resolve()  # an ELF, but for this machine
    r = armctl("emulate", "--firmware", str(host))
    assert r.returncode == 2 and "not an AVR" in r.stderr, r.stderr
