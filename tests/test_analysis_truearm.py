"""The simulated true arm and the fake tracker (area G)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from armctl.errors import InputError
from armctl.log import topics
from armctl.sim.tracker import make_tracker
from armctl.sim.truearm import DEFAULT_TRUE_ARM, load_true_arm

IDEAL = """
ballooning: {gradual_per_kpa: 0.0, steep_gain: 0.0, length_loss: 0.0}
tracker: {noise_sd_mm: 0.0, marker_offset_mm: [0, 0, 0]}
"""


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "true.yaml"
    p.write_text(text)
    return p


def test_ideal_true_arm_equals_the_model(tmp_path: Path) -> None:
    ta = load_true_arm(_write(tmp_path, IDEAL))
    rng = np.random.default_rng(3)
    p = rng.uniform(0, 80, size=(200, 6))
    fw = ta.arm.forward_pressures(p)
    pos = ta.measure(p)
    np.testing.assert_allclose(pos[:, -1], fw.tip_mm, atol=1e-9)
    np.testing.assert_allclose(pos[:, 0], np.asarray(fw.frames)[:, 0, :3, 3], atol=1e-9)
    assert ta.names == ["s1_end", "tip"]


def test_builtin_true_arm_reproduces_the_fig6_shape() -> None:
    ta = load_true_arm(None)
    levels = np.array([40, 50, 60, 70, 80.0])
    p = np.zeros((5, 6))
    p[:, [0, 4, 5]] = levels[:, None]  # the s-motion group s1c1 + s2c2 + s2c3
    err = np.linalg.norm(ta.positions(p)[:, -1] - ta.arm.forward_pressures(p).tip_mm, axis=1)
    assert np.all(np.diff(err) > 0), err  # grows with pressure
    assert err[:4].max() < 5.8  # paper: below 5.8 mm up to 70 kPa
    assert err[4] > 5 * err[3]  # and a steep rise at 80 kPa (paper: 39.5 mm)


def test_marker_noise_matches_table_1() -> None:
    ta = load_true_arm(None)
    p = np.full((20000, 6), 30.0)
    e = np.linalg.norm(ta.measure(p, np.random.default_rng(0)) - ta.positions(p), axis=-1)
    assert abs(e.mean() - 0.6381) < 0.03  # Table I mean 0.6381 mm
    assert abs(e.std() - 0.2484) < 0.04  # Table I SD 0.2484 mm


def test_gravity_sag_moves_markers_along_gravity(tmp_path: Path) -> None:
    base = load_true_arm(_write(tmp_path, IDEAL))
    sag = load_true_arm(
        _write(tmp_path, IDEAL + "gravity_sag: {per_mm2: 0.001, direction: [1, 0, 0]}\n")
    )
    p = np.array([60.0, 0, 0, 0, 0, 0])
    d = sag.positions(p) - base.positions(p)
    tip = base.positions(p)[-1]
    r2 = tip[1] ** 2 + tip[2] ** 2
    np.testing.assert_allclose(d[-1], [0.001 * r2, 0, 0], atol=1e-9)


def test_out_of_range_and_unknown_pressures() -> None:
    ta = load_true_arm(None)
    pos = ta.positions(np.array([[-0.5, 0, 0, 0, 0, 90.0], [np.nan, 0, 0, 0, 0, 0]]))
    assert np.isfinite(pos[0]).all()  # clipped into the calibration, like a real arm
    assert np.isnan(pos[1]).all()


def test_bad_true_arm_file_names_line_and_field(tmp_path: Path) -> None:
    with pytest.raises(InputError) as e:
        load_true_arm(_write(tmp_path, "ballooning:\n  width_kpa: -1\n"))
    assert e.value.line == 2 and "width_kpa" in (e.value.field or "")


@pytest.mark.parametrize(
    ("pressures", "says"),
    [
        ("[5, 50, 80]", "must start at 0 kPa"),
        ("[0, 50, 50]", "must be strictly increasing (entry 2"),
        ("[0, .nan, 80]", "pressure_kpa[1] is not finite"),
    ],
)
def test_bad_ballooning_table_pressures(tmp_path: Path, pressures: str, says: str) -> None:
    # the pressure checks the arm file has (armctl.model.checks), on the true arm's table
    text = (
        "ballooning:\n  law: table\n  table:\n"
        f"    pressure_kpa: {pressures}\n    offset_growth: [0, 0.01, 0.05]\n"
    )
    with pytest.raises(InputError) as e:
        load_true_arm(_write(tmp_path, text))
    assert says in str(e.value), str(e.value)
    assert "pressure_kpa" in (e.value.field or ""), e.value.field


def test_make_tracker_kinds() -> None:
    assert make_tracker("none", None) is None
    assert make_tracker("fake", DEFAULT_TRUE_ARM).name == "tracker-fake"
    with pytest.raises(InputError):
        make_tracker("vicon", None)


class _Log:
    """Keeps what the tracker writes: its binary topic's layout and messages."""

    def __init__(self) -> None:
        self.msgs: list[tuple[str, bytes, int]] = []
        self.topics: dict[str, object] = {}

    def register_layout(self, topic, layout, metadata=None):  # noqa: ANN001
        self.topics[topic] = layout

    def write_encoded(self, topic, data, t):  # noqa: ANN001
        self.msgs.append((topic, data, t))


def test_tracker_observer_rate_and_positions(tmp_path: Path) -> None:
    from armctl.runner.observers import RunClock, RunContext

    text = IDEAL.replace("noise_sd_mm: 0.0,", "noise_sd_mm: 0.0, rate_hz: 25,")
    tr = make_tracker("fake", _write(tmp_path, text))
    log = _Log()
    ctx = RunContext(
        log=log, run_dir=tmp_path, clock=RunClock(0, 10**18), rate_hz=100.0, arm=None, schedule=None
    )
    tr.start(ctx)
    p = np.array([50.0, 0, 0, 0, 40, 0])
    for k in range(100):  # one second at 100 Hz
        tr.on_sample(k * 10_000_000, k, p, p)
    tr.stop()
    lay = log.topics["/markers/measured"]
    assert list(log.topics) == ["/markers/measured"] and lay.name == "armctl/msg/Markers"
    assert tr.fault() is None
    assert len(log.msgs) == 25  # 25 Hz over 1 s
    tip = tr.true_arm.arm.forward_pressures(p).tip_mm
    m = lay.unpack(log.msgs[3][1])[0]
    assert m["sample"] == 12 and m["t_mono_ns"] == 120_000_000
    names = topics.marker_names(lay)
    assert names == list(tr.true_arm.names) and lay.strings["source"] == "fake-tracker"
    got = m["position_mm"].reshape(-1, 3)[names.index("tip")]
    np.testing.assert_allclose(got, tip, atol=1e-9)
    assert np.isnan(m["residual_px"]).all()
    assert log.msgs[3][2] == 10**18 + 120_000_000  # log time = wall clock of the sample
