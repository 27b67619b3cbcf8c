"""Rig files: defaults, part-number decoding, validation errors with file/line/field."""

from __future__ import annotations

import pytest

from armctl.errors import InputError
from armctl.hal.rig import load_rig


def _write(tmp_path, text: str):
    p = tmp_path / "rig.yaml"
    p.write_text(text, encoding="utf-8")
    return p


def test_builtin_rig_is_six_itv0030_2bl():
    rig = load_rig()
    assert rig.n_channels == 6
    assert rig.source == "built-in" and "ITV0030-2BL" in rig.source_text
    assert [c.name for c in rig.channels] == ["s1c1", "s1c2", "s1c3", "s2c1", "s2c2", "s2c3"]
    for c in rig.channels:
        assert (c.model, c.input_signal, c.dac_bits) == ("ITV0030", "0-5V", 12)
        assert (c.min_kpa, c.max_kpa) == (1.0, 500.0)
        assert c.monitor.present and (c.monitor.v_min, c.monitor.v_max) == (1.0, 5.0)
    assert list(rig.max_kpa()) == [500.0] * 6
    assert rig.board.baud == 115200


def test_builtin_rig_resized_for_other_arms():
    rig = load_rig(None, n_channels=9)
    assert rig.n_channels == 9 and rig.channels[8].name == "ch9"


def test_per_channel_overrides_and_part_decoding(tmp_path):
    p = _write(
        tmp_path,
        """
name: mixed
defaults: {part: ITV0030-2BL}
channels:
  - {}
  - {part: ITV0050-3BS}
  - {model: ITV0010, dac_bits: 16, monitor: {present: false}}
""",
    )
    rig = load_rig(p)
    a, b, c = rig.channels
    assert (a.model, a.input_signal, a.max_kpa) == ("ITV0030", "0-5V", 500.0)
    assert (b.model, b.input_signal, b.max_kpa, b.input_v) == ("ITV0050", "0-10V", 900.0, 10.0)
    assert (c.model, c.max_kpa, c.dac_max_code, c.has_monitor) == ("ITV0010", 100.0, 65535, False)
    assert rig.source == str(p)


@pytest.mark.parametrize(
    ("text", "line", "needle"),
    [
        ("channels:\n  - {name: a, colour: red}\n", 2, "unknown key 'colour'"),
        ("channels:\n  - {}\n  - {model: ITV9999}\n", 3, "channels[1].model"),
        ("channels:\n  - {part: ITV0030-2BL, model: ITV0050}\n", 2, "contradicts"),
        ("channels:\n  - {part: ITV0030-5BL}\n", 2, "not a voltage input"),
        ("channels:\n  - {dac_bits: 4}\n", 2, "channels[0].dac_bits"),
        ("channels:\n  - {monitor: {v_min: 5, v_max: 1}}\n", 2, "v_max must be above"),
        ("channels: []\n", 1, "channels"),
        ("channels:\n  - {}\nboard: {baud: 12}\n", 3, "board.baud"),
    ],
)
def test_bad_rig_files_name_line_and_field(tmp_path, text, line, needle):
    p = _write(tmp_path, text)
    with pytest.raises(InputError) as ei:
        load_rig(p)
    msg = str(ei.value)
    assert msg.startswith(f"{p}:{line}:"), msg
    assert needle in msg


def test_channel_count_must_match_the_arm(tmp_path):
    p = _write(tmp_path, "channels:\n  - {}\n  - {}\n")
    with pytest.raises(InputError, match="2 channels but the arm has 6"):
        load_rig(p, n_channels=6)


def test_missing_rig_file(tmp_path):
    with pytest.raises(InputError, match="file not found"):
        load_rig(tmp_path / "nope.yaml")
