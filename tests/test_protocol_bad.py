"""Every malformed protocol in tests/bad_protocols/ is refused with its file and line named.

Each file carries one ``# ERROR-LINE: fragment`` comment on the line the error must name; the
fragment must appear in the message. The library raises InputError (exit code 2); the CLI
prints one line and exits 2, and a run (not only a dry run) writes no log.
"""

from __future__ import annotations

import pytest

from armctl.errors import EXIT_INVALID, InputError
from armctl.protocol import compile_protocol, load_protocol
from tests._protocol_helpers import BAD, bad_files, error_marker


def test_there_are_at_least_30_malformed_protocols():
    assert len(bad_files()) >= 30


def _error(path) -> InputError:
    with pytest.raises(InputError) as ei:
        compile_protocol(load_protocol(path))
    return ei.value


@pytest.mark.parametrize("path", bad_files(), ids=lambda p: p.stem)
def test_library_names_file_line_and_reason(path):
    line, fragment = error_marker(path)
    e = _error(path)
    assert e.exit_code == EXIT_INVALID
    assert e.file == str(path)
    assert e.line == line, str(e)
    assert fragment.lower() in str(e).lower()
    text = str(e)
    assert text.startswith(f"{path}:{line}:")
    assert "\n" not in text
    assert "Traceback" not in text


@pytest.mark.parametrize("path", bad_files(), ids=lambda p: p.stem)
def test_cli_exits_2_with_the_line_and_writes_no_log(path, tmp_path, capsys):
    from armctl.cli.main import main

    line, _ = error_marker(path)
    with pytest.raises(SystemExit) as ei:
        main(["run", str(path), "--dry-run"])
    assert ei.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"{path}:{line}:" in err[0], err

    out = tmp_path / "run.mcap"
    with pytest.raises(SystemExit) as ei:
        main(["run", str(path), "--out", str(out), "--time-scale", "0.01"])
    assert ei.value.code == 2
    assert f"{path}:{line}:" in capsys.readouterr().err
    assert not out.exists()
    assert list(tmp_path.iterdir()) == []


def test_field_paths_are_reported():
    e = _error(BAD / "over_limit_in_repeat.yaml")
    assert e.field == "steps[0].steps[0].steps[0].target_kpa.s2c3"
    e = _error(BAD / "slew_ramp.yaml")
    assert e.field == "steps[1].duration_s"
    e = _error(BAD / "unknown_top_key.yaml")
    assert e.field == "rate"


def test_missing_protocol_file_and_directory(tmp_path):
    with pytest.raises(InputError) as ei:
        load_protocol(tmp_path / "nope.yaml")
    assert "not found" in str(ei.value) and ei.value.exit_code == 2
    with pytest.raises(InputError) as ei:
        load_protocol(tmp_path)
    assert "directory" in str(ei.value)


def test_binary_file_is_refused(tmp_path):
    p = tmp_path / "bin.yaml"
    p.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(InputError) as ei:
        load_protocol(p)
    assert str(p) in str(ei.value)
