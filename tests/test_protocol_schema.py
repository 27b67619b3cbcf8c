"""`armctl protocol schema`: a JSON Schema from the pydantic models that accepts what armctl
accepts, flags structural mistakes, and is what the shipped protocols point their editor at."""

from __future__ import annotations

import json
from pathlib import Path

import jsonschema
import pytest
import yaml
from _run_helpers import PROTOCOLS, armctl

from armctl.errors import InputError
from armctl.protocol import load_protocol
from armctl.protocol.json_schema import MODELINE, protocol_json_schema

BAD = Path(__file__).parent / "bad_protocols"
VALIDATOR = jsonschema.Draft202012Validator(protocol_json_schema())


def test_cli_prints_the_schema_and_the_shipped_copy_is_current(tmp_path: Path) -> None:
    r = armctl("protocol", "schema")
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    jsonschema.Draft202012Validator.check_schema(doc)
    assert doc == json.loads((PROTOCOLS / "protocol.schema.json").read_text())
    r = armctl("protocol", "schema", "--json")
    assert json.loads(r.stdout) == {"ok": True, "schema": doc}
    out = tmp_path / "s.json"
    assert armctl("protocol", "schema", "-o", str(out)).returncode == 0
    r = armctl("protocol", "schema", "-o", str(out))
    assert r.returncode == 2 and "already exists" in r.stderr


@pytest.mark.parametrize("path", sorted(PROTOCOLS.glob("*.yaml")), ids=lambda p: p.name)
def test_shipped_protocols_carry_the_modeline_and_validate(path: Path) -> None:
    assert path.read_text().splitlines()[0] == MODELINE
    assert (path.parent / "protocol.schema.json").is_file()
    assert not list(VALIDATOR.iter_errors(yaml.safe_load(path.read_text())))


STRUCTURAL = [
    "empty_steps", "missing_kind", "missing_name", "missing_steps", "negative_duration",
    "negative_pressure_list", "negative_pressure_map", "pressure_bool", "pressure_string",
    "rate_too_high", "repeat_count_float", "repeat_count_zero", "repeat_empty_body",
    "unknown_kind", "unknown_limits_key", "unknown_step_key", "unknown_top_key",
    "wrong_type_duration", "wrong_type_rate", "zero_duration",
]


@pytest.mark.parametrize("name", STRUCTURAL)
def test_structural_mistakes_are_flagged_by_the_schema_and_by_armctl(name: str) -> None:
    path = BAD / f"{name}.yaml"
    assert list(VALIDATOR.iter_errors(yaml.safe_load(path.read_text())))
    with pytest.raises(InputError):
        load_protocol(path)


def test_the_schema_accepts_every_file_armctl_loads() -> None:
    """No false alarms: each bad protocol that passes load_protocol (its mistake is found
    later, against the arm or the limits) also passes the schema."""
    loaded = 0
    for path in sorted(BAD.glob("*.yaml")):
        try:
            load_protocol(path)
        except InputError:
            continue
        loaded += 1
        errors = list(VALIDATOR.iter_errors(yaml.safe_load(path.read_text())))
        assert not errors, (path.name, errors[0].message)
    assert loaded >= 10
