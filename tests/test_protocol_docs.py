"""The YAML examples in docs/protocols.md are valid protocols (or protocol parts)."""

from __future__ import annotations

import re
import textwrap

import pytest

from armctl.protocol import compile_protocol, loads_protocol
from tests._protocol_helpers import ROOT

DOC = ROOT / "docs" / "protocols.md"


def _blocks() -> list[str]:
    return re.findall(r"```yaml\n(.*?)```", DOC.read_text(encoding="utf-8"), flags=re.S)


def _as_protocol(block: str) -> str | None:
    if block.startswith("name:"):
        return block
    if block.startswith("- kind:"):
        return "name: doc\nsteps:\n" + textwrap.indent(block, "  ")
    if block.startswith("limits:"):
        return "name: doc\n" + block + "steps:\n  - kind: vent\n"
    if block.startswith("kpa:"):  # the pressure-map gallery: one `set` per line
        lines = [ln.split("#")[0].strip() for ln in block.splitlines() if ln.strip()]
        # the gallery shows map syntax, so its jumps are declared deliberate (max_step_kpa)
        head = "name: doc\nlimits: {max_step_kpa: 40}\nsteps:\n"
        return head + "".join(f"  - kind: set\n    {ln}\n" for ln in lines)
    return None


@pytest.fixture(scope="module")
def arm():
    from armctl.model import load_arm

    return load_arm(None)


def test_docs_have_examples_for_every_step_kind():
    text = "\n".join(_blocks())
    for kind in ("set", "ramp", "hold", "capture", "vent", "repeat", "sweep", "goto", "path"):
        assert f"kind: {kind}" in text


@pytest.mark.parametrize("i", range(len(_blocks())))
def test_doc_example_compiles(arm, i):
    block = _blocks()[i]
    text = _as_protocol(block)
    assert text is not None, f"unrecognised example:\n{block}"
    c = compile_protocol(loads_protocol(text, ROOT / "docs" / "example.yaml"), arm)
    assert c.schedule.max_samples >= 1
