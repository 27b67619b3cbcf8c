"""The fake rig's true arm as a test bench: true arms unlike the built-in one (fixtures in
tests/data/true_arms/) load, and change the markers the way their files say."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest

from armctl.errors import InputError
from armctl.sim.truearm import load_true_arm
from tests._run_helpers import PROTOCOLS, armctl

DATA = Path(__file__).resolve().parent / "data" / "true_arms"
FIXTURES = ["other_curves", "asymmetric", "offsets_5mm", "gravity", "table_ballooning"]
IDEAL = "ballooning: {gradual_per_kpa: 0.0, steep_gain: 0.0}\ntracker: {noise_sd_mm: 0.0}\n"
REL = 1e-9


def _write(tmp_path: Path, text: str, name: str = "true.yaml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def _alone(chamber: int, kpa: float) -> np.ndarray:
    p = np.zeros(6)
    p[chamber] = kpa
    return p


def _lateral(pos: np.ndarray) -> np.ndarray:
    """Distance of each marker from the base's z axis."""
    return np.hypot(pos[..., 0], pos[..., 1])


@pytest.mark.parametrize("name", FIXTURES)
def test_every_fixture_loads_and_moves_the_markers(name: str) -> None:
    ta = load_true_arm(DATA / f"{name}.yaml")
    base = load_true_arm(None)
    rng = np.random.default_rng(4)
    p = rng.uniform(0, 80, size=(50, 6))
    pos = ta.positions(p)
    assert pos.shape == (50, 2, 3) and np.isfinite(pos).all()
    assert np.linalg.norm(pos - base.positions(p), axis=-1).max() > 1.0
    assert ta.config.tracker.noise_sd_mm > 0  # the fixtures keep the tracker's noise


def test_the_builtin_true_arm_is_unchanged() -> None:
    """The markers the built-in true arm gave before it took chambers of its own and tables
    (tests/data/true_arms/default_markers.json, recorded then), for the same noise seed."""
    ref = json.loads((DATA / "default_markers.json").read_text())
    ta = load_true_arm(None)
    p = np.array(ref["pressures_kpa"])
    np.testing.assert_allclose(ta.positions(p), ref["positions_mm"], rtol=REL, atol=1e-12)
    meas = ta.measure(p, np.random.default_rng(ref["measured_seed"]))
    np.testing.assert_allclose(meas, ref["measured_mm"], rtol=REL, atol=1e-12)
    assert ta.chambers is None  # the plain path, as before


def test_chambers_as_the_arms_take_the_same_markers(tmp_path: Path) -> None:
    """Naming the arm's own angles and offsets goes through the chamber path (arc coordinates
    of the real chambers) and must give the plain path's markers."""
    text = (DATA.parents[2] / "armctl" / "data" / "true_arm.yaml").read_text()
    same = (
        "segments:\n"
        + "  - chambers:\n      - {angle_deg: 90.0, offset_mm: 12.0}\n"
        + ("      - {}\n      - {}\n") * 1
    )
    same += "  - chambers: [{}, {elongation_scale: 1.0, angle_deg: 210.0}, {}]\n"
    ta = load_true_arm(_write(tmp_path, text + same))
    assert ta.chambers is not None
    p = np.random.default_rng(2).uniform(0, 80, size=(100, 6))
    np.testing.assert_allclose(
        ta.positions(p), load_true_arm(None).positions(p), rtol=REL, atol=1e-9
    )


def test_other_curves_are_the_chambers_lengths(tmp_path: Path) -> None:
    text = (DATA / "other_curves.yaml").read_text()
    ta = load_true_arm(
        _write(
            tmp_path,
            text.replace("steep_gain: 0.155", "steep_gain: 0.0").replace(
                "gradual_per_kpa: 0.00045", "gradual_per_kpa: 0.0"
            ),
        )
    )
    base = load_true_arm(_write(tmp_path, IDEAL, "ideal.yaml"))
    seg = ta.config.segments
    assert seg is not None
    for s, chamber in ((0, 0), (0, 1), (1, 2)):
        curve = seg[s].chambers[chamber % 3].curve
        assert curve is not None
        k = 3 * s + chamber
        for kpa, want in zip(curve.pressure_kpa, curve.length_mm, strict=True):
            # the pressurised chamber's length is its curve's (the default geometry: the
            # arm's lengths are the real ones); the passive ones as the arm's
            got = ta.lengths(_alone(k, kpa))
            assert got[k] == pytest.approx(want, rel=REL)
            others = [i for i in range(3 * s, 3 * s + 3) if i != k]
            np.testing.assert_allclose(got[others], base.lengths(_alone(k, kpa))[others], rtol=REL)
    # s1 at 40 kPa is longer than the built-in arm's (86.5 vs 81.5 mm): it bends further out
    p = _alone(0, 40.0)
    assert _lateral(ta.positions(p))[0] > _lateral(base.positions(p))[0] + 2.0
    # s1 at 80 kPa is shorter (108 vs 117.2 mm): it bends less
    p = _alone(0, 80.0)
    assert _lateral(ta.positions(p))[0] < _lateral(base.positions(p))[0] - 2.0


def test_asymmetric_chambers_bend_their_segment_differently() -> None:
    ta = load_true_arm(DATA / "asymmetric.yaml")
    base = load_true_arm(None)
    for kpa in (40.0, 60.0, 70.0):
        # the built-in true arm: chambers 1 and 2 of segment 1 bend it equally far
        b1, b2 = (_lateral(base.positions(_alone(c, kpa)))[0] for c in (0, 1))
        assert b1 == pytest.approx(b2, rel=1e-9)
        a1, a2, a3 = (_lateral(ta.positions(_alone(c, kpa)))[0] for c in (0, 1, 2))
        # elongation scales 1.00, 1.15, 0.88: chamber 2 bends it furthest, chamber 3 least
        assert a2 > 1.05 * a1 and a3 < 0.95 * a1
    # ... and in other directions than the built-in arm's 270/30/150 deg
    for c in range(6):
        m = c // 3
        rest_t, rest_b = ta.positions(np.zeros(6))[m], base.positions(np.zeros(6))[m]
        e, b = (
            ta.positions(_alone(c, 50.0))[m] - rest_t,
            base.positions(_alone(c, 50.0))[m] - rest_b,
        )
        turn = np.degrees(np.arctan2(e[1], e[0]) - np.arctan2(b[1], b[0]))
        assert abs((turn + 180) % 360 - 180) > 1.0, c


def test_chamber_angles_set_the_bending_direction(tmp_path: Path) -> None:
    """Only the angles changed (95, 212, 326 deg): one chamber's elongation bends the segment
    perpendicular to the chord of the other two (those keep their lengths), away from it."""
    text = "segments:\n  - chambers: [{angle_deg: 95}, {angle_deg: 212}, {angle_deg: 326}]\n"
    ta = load_true_arm(_write(tmp_path, text + "  - chambers: [{}, {}, {}]\n" + IDEAL))
    angles = (95.0, 212.0, 326.0)
    for c in range(3):
        a, b = (angles[k] for k in range(3) if k != c)
        chord_normal = (a + b) / 2 + (180.0 if abs(b - a) > 180 else 0.0)
        away = (chord_normal + 180.0) % 360 if c == 0 else chord_normal % 360
        # the normal pointing away from chamber c
        if np.cos(np.radians(away - angles[c])) > 0:
            away = (away + 180.0) % 360
        end = ta.positions(_alone(c, 50.0))[0]
        seen = np.degrees(np.arctan2(end[1], end[0])) % 360
        assert abs((seen - away + 180) % 360 - 180) < 1e-6, (c, seen, away)


def test_5mm_marker_offsets_move_markers_by_5mm_in_the_end_frame(tmp_path: Path) -> None:
    ta = load_true_arm(DATA / "offsets_5mm.yaml")
    text = (DATA / "offsets_5mm.yaml").read_text()
    off = {"s1_end": [3.0, 0.0, 4.0], "tip": [0.0, -3.0, 4.0]}
    none = text.replace("s1_end: [3.0, 0.0, 4.0]", "s1_end: [0, 0, 0]").replace(
        "tip: [0.0, -3.0, 4.0]", "tip: [0, 0, 0]"
    )
    bare = load_true_arm(_write(tmp_path, none))
    p = np.random.default_rng(8).uniform(0, 80, size=(30, 6))
    d = ta.positions(p) - bare.positions(p)
    np.testing.assert_allclose(np.linalg.norm(d, axis=-1), 5.0, rtol=REL)
    # in each segment's end frame the move is exactly the file's offset
    lt = bare.lengths(p)
    frames = np.asarray(bare.arm.forward_lengths(lt).frames)
    for m, name in enumerate(bare.names):
        local = np.einsum("nji,nj->ni", frames[:, m, :3, :3], d[:, m])
        np.testing.assert_allclose(local, np.broadcast_to(off[name], local.shape), atol=1e-9)


def test_gravity_sag_pulls_the_hanging_arm_down(tmp_path: Path) -> None:
    ta = load_true_arm(DATA / "gravity.yaml")
    text = (DATA / "gravity.yaml").read_text().replace("per_mm2: 0.0005", "per_mm2: 0.0")
    flat = load_true_arm(_write(tmp_path, text))
    p = np.array([[70.0, 0, 0, 0, 60, 0], [0, 0, 0, 0, 0, 0], [30, 30, 30, 0, 0, 80]])
    d = ta.positions(p) - flat.positions(p)
    pos = flat.positions(p)
    r2 = pos[..., 0] ** 2 + pos[..., 1] ** 2
    np.testing.assert_allclose(d[..., 2], 0.0005 * r2, rtol=REL, atol=1e-12)
    np.testing.assert_allclose(d[..., :2], 0.0, atol=1e-12)
    assert d[0, -1, 2] > 1.0  # a bent arm's tip sags by millimetres


def test_table_ballooning_reproduces_its_table(tmp_path: Path) -> None:
    ta = load_true_arm(DATA / "table_ballooning.yaml")
    tab = ta.config.ballooning.table
    assert tab is not None and tab.length_loss is not None
    np.testing.assert_allclose(ta.offset_growth(np.array(tab.pressure_kpa)), tab.offset_growth)
    np.testing.assert_allclose(ta.length_loss(np.array(tab.pressure_kpa)), tab.length_loss)
    # linear between the points (not a logistic step): halfway from 75 to 80 kPa
    assert ta.offset_growth(np.array(77.5)) == pytest.approx((0.09 + 0.13) / 2, rel=REL)
    ideal = load_true_arm(_write(tmp_path, IDEAL))
    for kpa, g, loss in zip(tab.pressure_kpa, tab.offset_growth, tab.length_loss, strict=True):
        p = _alone(0, kpa)
        lt, li = ta.lengths(p)[:3], ideal.lengths(p)[:3]
        # the deviations from the mean shrink by 1 / (1 + g), the mean elongation by (1 - loss)
        np.testing.assert_allclose(lt - lt.mean(), (li - li.mean()) / (1 + g), atol=1e-9)
        assert lt.mean() - 76.1 == pytest.approx((li.mean() - 76.1) * (1 - loss), abs=1e-9)
    # ballooning bends the segment less than the ideal arm: by 1 / (1 + g) at 80 kPa
    p = _alone(0, 80.0)
    theta = ta.arm.forward_lengths(ta.lengths(p)).theta_rad[0]
    theta_ideal = ideal.arm.forward_lengths(ideal.lengths(p)).theta_rad[0]
    assert theta == pytest.approx(theta_ideal / 1.13, rel=REL)
    end = ta.positions(p)[0] - ideal.positions(p)[0]
    assert np.linalg.norm(end) > 5.0  # the segment-1 marker moves by millimetres


@pytest.mark.parametrize(
    ("text", "line", "field"),
    [
        ("ballooning:\n  law: table\n", 2, "ballooning"),
        (
            "ballooning:\n  law: table\n  table:\n    pressure_kpa: [0, 50]\n"
            "    offset_growth: [0.1, 0.05]\n",
            5,
            "ballooning.table.offset_growth",
        ),
        (
            "ballooning:\n  law: table\n  steep_gain: 0.1\n  table:\n"
            "    pressure_kpa: [0, 80]\n    offset_growth: [0, 0.1]\n",
            2,
            "ballooning",
        ),
        ("segments:\n  - chambers: [{}, {}, {}]\n", 2, "segments"),
        (
            "segments:\n  - chambers: [{}, {}, {}]\n  - chambers:\n      - {}\n"
            "      - curve: {pressure_kpa: [0, 60], length_mm: [89, 120]}\n      - {}\n",
            5,
            "segments[1].chambers[1].curve.pressure_kpa",
        ),
        (
            "segments:\n  - chambers: [{}, {}, {}]\n  - chambers:\n"
            "      - {angle_deg: 90}\n      - {angle_deg: 92}\n      - {angle_deg: 330}\n",
            4,
            "segments[1].chambers",
        ),
        (
            "segments:\n  - chambers: [{}, {elongation_scale: -1}, {}]\n  - {}\n",
            2,
            "segments[0].chambers[1].elongation_scale",
        ),
        ("tracker:\n  marker_offsets_mm:\n    s2_end: [0, 0, 5]\n", 3, "marker_offsets_mm"),
        ("tracker:\n  marker_offsets_mm:\n    tip: [0, 5]\n", 3, "tracker.marker_offsets_mm"),
    ],
    ids=[
        "table-missing",
        "table-decreasing",
        "table-with-logistic",
        "segments-count",
        "curve-short",
        "angles-collinear",
        "scale-negative",
        "marker-unknown",
        "offset-two-values",
    ],
)
def test_bad_true_arm_files_name_line_and_field(
    tmp_path: Path, text: str, line: int, field: str
) -> None:
    path = _write(tmp_path, text)
    with pytest.raises(InputError) as e:
        load_true_arm(path)
    assert e.value.file == str(path)
    assert e.value.line == line, str(e.value)
    assert field in (e.value.field or ""), str(e.value)
    # and over the CLI: one line, exit 2, no log
    out = tmp_path / "x.mcap"
    r = armctl("run", str(PROTOCOLS / "demo.yaml"), "--true-arm", str(path), "--out", str(out))
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert f"{path}:{line}" in r.stderr and not out.exists()


@pytest.fixture(scope="module")
def fixture_runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, subprocess.Popen]:
    """`armctl run identification.yaml --true-arm F` for every fixture F, started together:
    each run mostly waits for its samples' deadlines, so five at once take about as long as
    one (each test waits for its own)."""
    from tests._run_helpers import PY, ROOT, speed_args

    tmp = tmp_path_factory.mktemp("truearm_runs")
    proto = PROTOCOLS / "identification.yaml"
    procs = {
        name: subprocess.Popen(
            [PY, "-m", "armctl", "run", str(proto), "--true-arm", str(DATA / f"{name}.yaml"),
             *speed_args(proto), "-q", "--out", str(tmp / f"{name}.mcap")],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
        )  # fmt: skip
        for name in FIXTURES
    }
    yield procs
    for p in procs.values():
        if p.poll() is None:
            p.kill()
        p.communicate()


@pytest.mark.parametrize("name", FIXTURES)
def test_the_identification_protocol_runs_on_every_fixture(name: str, fixture_runs) -> None:
    from tests._run_helpers import read_log

    proc = fixture_runs[name]
    _, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 0, stderr
    out = Path(proc.args[proc.args.index("--out") + 1])
    true = DATA / f"{name}.yaml"
    log, topics = read_log(out)
    assert log.topics()["/markers/measured"].metadata["true_arm"] == str(true)
    ta = load_true_arm(true)
    # the logged markers are the fixture's true arm at the logged pressures (plus its noise)
    meas = {o["sample"]: np.array(o["kpa"], float) for _, o in topics["/pressure/measured"]}
    marks = log.table("/markers/measured")
    assert len(marks) > 20
    sd = ta.config.tracker.noise_sd_mm
    for m in marks[:: max(1, len(marks) // 20)]:
        want = ta.positions(meas[int(m["sample"])])
        got = m["position_mm"].reshape(-1, 3)
        assert np.abs(got - want).max() < 6 * sd + 1e-3
