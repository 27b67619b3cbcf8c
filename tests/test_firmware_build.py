"""The firmware's build: the generated protocol header is current, and the builds fit the
ATmega2560 (256 KiB flash, 8 KiB SRAM)."""

from __future__ import annotations

import re
import subprocess

from armctl.board import firmware as fw
from armctl.wire import cheader


def test_committed_header_is_generated_from_protocol_py():
    committed = (fw.FIRMWARE_DIR / "src" / "wire_protocol.h").read_text()
    assert committed == cheader.render(), "run: make -C firmware header"
    assert "#define WP_CMD_SET_READ                  0x03" in committed


def test_header_follows_the_protocol_module(monkeypatch):
    from armctl.wire import protocol as P

    monkeypatch.setattr(P, "ERR_BAD_VALUE", 0x16)
    assert "#define WP_ERR_BAD_VALUE                 0x16" in cheader.render()


def test_builds_fit_the_atmega2560():
    fw.build()
    for elf in (fw.ELF, fw.ELF_1M, fw.ELF_HANG):
        out = subprocess.run(
            ["avr-size", "-A", str(elf)], capture_output=True, text=True, check=True
        ).stdout
        sec = {m[1]: int(m[2]) for m in re.finditer(r"^(\.\w+)\s+(\d+)", out, re.M)}
        flash = sec[".text"] + sec.get(".data", 0)
        ram = sec.get(".data", 0) + sec.get(".bss", 0) + sec.get(".noinit", 0)
        assert 1000 < flash < 16 * 1024 and ram < 2 * 1024, (elf.name, flash, ram)
    assert fw.HEX.read_text().startswith(":") and fw.HEX.stat().st_size > 2000
