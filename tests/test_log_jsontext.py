"""armctl.log.jsontext: templates render what orjson writes, in C and in Python alike."""

from __future__ import annotations

import struct

import numpy as np
import orjson
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from armctl.log import jsontext
from armctl.log.jsontext import Slot, Template, render, rounded
from armctl.log.writer import encode_message
from armctl.model import load_arm
from armctl.predict import Predictor

DECIMALS = [0, 1, 4, 6, 7, 9, 12, 15]


@pytest.fixture(params=["c", "python"])
def renderer(request, monkeypatch):
    """Every test runs with the C renderer and with the pure-Python one."""
    if request.param == "c":
        if not jsontext.has_c_renderer():
            pytest.fail("the C renderer was not built (a compiler is needed at install)")
    else:
        monkeypatch.setattr(jsontext, "_c", None)
    return request.param


def _values(rng: np.random.Generator, n: int, d: int) -> np.ndarray:
    """Numbers around every notation boundary: tiny, 1e-5, ordinary, huge, and halves."""
    mag = 10.0 ** rng.integers(-d - 2, 15 - d + 1, n)
    v = rng.normal(0, 1, n) * mag
    v[: n // 10] = np.round(v[: n // 10], d) + 0.5 * 10.0**-d  # exact ties
    edge = [0.0, -0.0, 1e-5, -1e-5, 9.99999e-6, 1e-6, 10.0**-d, 0.5, 1.0, -1.0, 1e14 / 10**d]
    v[: len(edge)] = edge
    return v


def _want(values: np.ndarray, d: int) -> list[bytes]:
    """What orjson writes for each rounded double (the reference)."""
    return [orjson.dumps(x) for x in rounded(values, d).tolist()]


@pytest.mark.parametrize("d", DECIMALS)
def test_fixed_point_numbers_are_orjsons(renderer, d) -> None:
    rng = np.random.default_rng(d)
    v = _values(rng, 20000, d)
    t = Template([Slot("x", 0, d)])
    body, offs, bad = t.render({"x": v[:, None]})
    got = jsontext.split(body, offs)
    scaled = np.rint(v * 10.0**d)
    expect_bad = ~(np.abs(scaled) < 1e15)
    assert (bad == expect_bad).all()
    want = _want(v, d)
    for i in np.flatnonzero(~expect_bad):
        assert got[i] == b"[" + want[i] + b"]", (v[i], got[i], want[i])


def test_integers_and_bad_values(renderer) -> None:
    ints = np.array([0, -1, 7, 10**18, -(2**63), 2**63 - 1, 123456789], dtype=np.int64)
    t = Template({"i": Slot("i", 0), "f": Slot("f", 0, 3)})
    f = np.array([1.5, np.nan, np.inf, -np.inf, 1e13, 0.001, -2.0])
    body, offs, bad = t.render({"i": ints, "f": f})
    got = jsontext.split(body, offs)
    assert bad.tolist() == [False, True, True, True, True, False, False]
    for k in (0, 5, 6):
        want = encode_message({"i": int(ints[k]), "f": float(rounded(f[k], 3))})
        assert got[k] == want
    assert got[1].startswith(b'{"i":-1,')


def test_quoted_slots_percent_signs_and_several_templates(renderer) -> None:
    a = Template({"k": "100%", "value": Slot("i", 0, quoted=True), "x": Slot("x", 0, 2)})
    b = Template([Slot("y", 0, 1), "%s", Slot("y", 1, 1)])
    body, offs, bad = render(
        [(a, {"i": [5, -6], "x": [0.125, 3.0]}), (b, {"y": [[1.0, 2.25], [-0.04, 9.0]]})]
    )
    got = jsontext.split(body, offs)
    assert got == [
        b'{"k":"100%","value":"5","x":0.12}',
        b'[1.0,"%s",2.2]',
        b'{"k":"100%","value":"-6","x":3.0}',
        b'[0.0,"%s",9.0]',  # -0.04 rounds to -0.0: written 0.0
    ]
    assert not bad.any()


def test_head_frames_mcap_message_records(renderer) -> None:
    t = Template({"s": Slot("i", 0)})
    seq = np.array([7, 8, 9])
    lt = np.array([10, 20, 2**62])
    body, offs, _ = t.render({"i": [1, 22, 333]}, head=(3, seq, lt))
    for k in range(3):
        rec = body[offs[k] : offs[k + 1]]
        op, length, ch, sq, log_t, pub = struct.unpack_from("<BQHIQQ", rec)
        data = rec[31:]
        assert (op, ch, sq, log_t, pub) == (5, 3, seq[k], lt[k], lt[k])
        assert length == len(rec) - 9 and orjson.loads(data) == {"s": [1, 22, 333][k]}


def test_template_checks_its_groups() -> None:
    with pytest.raises(ValueError, match="in order"):
        Template([Slot("a", 1, 2)])
    with pytest.raises(ValueError, match="one decimals"):
        Template([Slot("a", 0, 2), Slot("a", 1, 3)])
    t = Template([Slot("a", 0, 2), Slot("a", 1, 2)])
    with pytest.raises(ValueError, match="expected"):
        t.render({"a": np.zeros((3, 3))})


@settings(max_examples=300, deadline=None)
@given(
    st.lists(st.floats(allow_nan=False, allow_infinity=False, width=64), min_size=1),
    st.sampled_from(DECIMALS),
)
def test_any_double_c_equals_python_equals_orjson(values, d) -> None:
    v = np.array(values)
    t = Template([Slot("x", 0, d)])
    body_c, offs_c, bad_c = t.render({"x": v[:, None]})
    saved, jsontext._c = jsontext._c, None
    try:
        body_p, offs_p, bad_p = t.render({"x": v[:, None]})
    finally:
        jsontext._c = saved
    assert (bad_c == bad_p).all()
    good = ~bad_c
    split_c, split_p = jsontext.split(body_c, offs_c), jsontext.split(body_p, offs_p)
    want = _want(v, d)
    for i in np.flatnonzero(good):
        assert split_c[i] == split_p[i] == b"[" + want[i] + b"]"


def _batch(n: int, seed: int):
    arm = load_arm(None)
    rng = np.random.default_rng(seed)
    lo, hi = arm.pressure_range_kpa()
    cmd = rng.uniform(lo, hi, (n, 6))
    meas = cmd + rng.normal(0, 0.3, cmd.shape)
    meas[3, 2] = np.nan  # unknown: no prediction
    meas[7, 0] = -5.0  # clipped with a note
    cmd[11, 4] = hi[4] + 9.0
    s = np.arange(n)
    return arm, (s, 10**12 + s * 10**7, 1_700_000_000 * 10**9 + s * 10**7, cmd, meas, s % 2 == 0)


def test_predictor_templates_write_the_reference_bytes(renderer) -> None:
    """Every message (states, tips, /tf, backbone, notes, unknowns) equals the one built
    as a dict with the rounded numbers and encoded by orjson, and row by row equals the
    whole batch."""
    arm, batch = _batch(300, 1)
    fast, _ = Predictor(arm).encode(*batch)
    ref, _ = Predictor(arm, templates=False).encode(*batch)
    assert len(fast) == len(ref) > 300 * 4
    assert fast == ref
    one = []
    p = Predictor(arm)
    for i in range(20):
        one += p.encode(*(a[i : i + 1] for a in batch))[0]
    assert one == fast[: len(one)]
    kinds = {t for t, _, _, _ in fast}
    assert kinds == {
        "/prediction/state",
        "/prediction/tip",
        "/prediction/commanded/tip",
        "/tf",
        "/prediction/backbone",
    }
    notes = [orjson.loads(d)["error"] for t, d, _, _ in fast if t == "/prediction/state"]
    assert any(e and e.startswith("clipped") for e in notes)
    assert any(e and "unknown" in e for e in notes)


def test_predictor_records_match_its_messages() -> None:
    """With a head, each topic's body is its messages framed as MCAP records in order."""
    arm, batch = _batch(64, 2)
    msgs, _ = Predictor(arm).encode(*batch)
    seqs = {}

    def head(topic, count):
        seqs[topic] = 100
        return 4, 100

    got = Predictor(arm).render(*batch, head=head)
    for topic, r in got.items():
        want = [d for t, d, _, _ in msgs if t == topic]
        recs = jsontext.split(r.body, r.offsets)
        assert len(recs) == len(want) == len(r.rows)
        for k, (rec, data) in enumerate(zip(recs, want, strict=True)):
            op, length, ch, sq, lt, _ = struct.unpack_from("<BQHIQQ", rec)
            assert (op, ch, sq, rec[31:]) == (5, 4, 100 + k, data)
            assert lt == batch[2][r.rows[k]] and length == len(rec) - 9


def test_held_commands_are_computed_once_with_the_same_bytes() -> None:
    """Runs of equal commanded rows (holds) are predicted once per run: the messages are
    those of the rows one by one."""
    arm, batch = _batch(120, 3)
    s, t, w, cmd, meas, vis = batch
    cmd = np.repeat(cmd[::20], 20, axis=0)  # 6 holds of 20 samples
    held = (s, t, w, cmd, meas, vis)
    bulk, _ = Predictor(arm).encode(*held)
    one = []
    p = Predictor(arm)
    for i in range(120):
        one += p.encode(*(a[i : i + 1] for a in held))[0]
    assert bulk == one
