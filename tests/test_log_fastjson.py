"""The fixed-layout fast path (armctl.log.fastjson, Log.read_columns, load_run) gives exactly
what decoding each message gives, and steps aside (the general path) for anything else:
other key orders, pretty-printed JSON, odd numbers, lists of the wrong length, a second
"source" key, names that change. Each case compares load_run's fast attempt with the general
path on the same log, and says which way load_run went (so a silently wrong fast path fails
here, and so does one that never runs on the usual log).

The fast path reads with the C parser (armctl/log/_fastjson.c) when it is built, else with
the numpy extracts: every fast-path test runs both ways (the ``parser`` fixture), and the
parser's own tests compare its numbers with orjson's and its refusals with its rules."""

from __future__ import annotations

import json
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import orjson
import pytest
from _float_helpers import assert_close
from _log_helpers import rewrite
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from armctl.analysis import logdata
from armctl.analysis.analyze import analyze_log
from armctl.log import fastjson
from armctl.log import reader as reader_mod
from armctl.log.reader import no_gc, open_log
from armctl.log.writer import LogWriter

FIXTURE = Path(__file__).parent / "fixtures" / "small_sweep.mcap"
STATE, COMMAND, MARKERS = logdata.TOPIC_STATE, logdata.TOPIC_COMMAND, logdata.TOPIC_MARKERS
MEASURED = logdata.TOPIC_MEASURED
KINDS = {  # load_run's arguments for analyze, calibrate, predict-only, and everything
    "analyze": {"want_measured": False},
    "calibrate": {"want_state": False, "want_measured": False},
    "predict-only": {"want_state": False, "want_markers": False},
    "all": {},
}


@pytest.fixture(params=["c", "numpy"])
def parser(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> str:
    """The test runs with the C parser and with the numpy extracts alone."""
    if request.param == "c":
        if not fastjson.has_c_parser():
            pytest.fail("the C parser is not built (a compiler is needed at install) or is off")
    else:
        monkeypatch.setattr(fastjson, "_c", None)
    return request.param


def both_ways(path: Path, **kw: Any) -> tuple[Any, Any, bool]:
    """(load_run's result, the general path's result, whether load_run kept its fast
    attempt)."""
    calls: list[bool] = []
    real = logdata._load_run

    def spy(*args: Any) -> Any:
        out = real(*args)
        calls.append(args[-1])
        return out

    logdata._load_run = spy
    try:
        data, _ = logdata.load_run(path, **kw)
    finally:
        logdata._load_run = real
    a = {"want_state": True, "want_markers": True, "want_measured": True, **kw}
    with no_gc():
        general, _ = real(
            path,
            open_log(path),
            a["want_state"],
            a["want_markers"],
            a["want_measured"],
            a.get("want_segment_ends", False),
            False,
        )
    return data, general, calls == [True]


def same_series(a: Any, b: Any) -> None:
    assert (a is None) == (b is None)
    if a is None:
        return
    for f in ("sample", "t_mono_ns", "values", "log_time_ns"):
        x, y = getattr(a, f), getattr(b, f)
        assert x.dtype == y.dtype and x.shape == y.shape, f
        assert np.array_equal(x, y, equal_nan=True), f
        assert np.array_equal(np.signbit(x), np.signbit(y)), f  # -0.0 is not 0.0


def same_run(a: Any, b: Any) -> None:
    for f in (
        "path",
        "rate_hz",
        "n_channels",
        "steps",
        "captures",
        "metadata",
        "truncated",
        "error",
        "final_command",
        "notes",
    ):
        assert getattr(a, f) == getattr(b, f), f
    assert np.array_equal(a.command_step, b.command_step)
    for f in ("command", "measured", "predicted_tip"):
        same_series(getattr(a, f), getattr(b, f))
    for f in ("markers", "predicted_ends"):
        x, y = getattr(a, f), getattr(b, f)
        assert list(x) == list(y), f
        for k in x:
            same_series(x[k], y[k])


@pytest.mark.parametrize("kind", list(KINDS))
@pytest.mark.usefixtures("parser")
def test_the_fixture_takes_the_fast_path_and_gets_the_general_result(kind: str) -> None:
    data, general, fast = both_ways(FIXTURE, **KINDS[kind])
    assert fast, "the usual log must not fall back"
    same_run(data, general)
    assert data.predicted_tip is not None or kind in ("calibrate", "predict-only")
    assert ("tip" in data.markers or kind == "predict-only") and len(data.command) > 50
    assert len(data.measured) > 50 or not KINDS[kind].get("want_measured", True)


@pytest.mark.usefixtures("parser")
def test_columns_match_decoding_each_message() -> None:
    log = open_log(FIXTURE)
    _, quick = log.read_columns(
        [COMMAND, STATE, MARKERS],
        fast={
            COMMAND: lambda _f: fastjson.COMMANDS,
            STATE: lambda _f: fastjson.STATE_TIPS,
            MARKERS: fastjson.markers_layout,
        },
    )
    got = open_log(FIXTURE).read_json([COMMAND, MARKERS])
    lt, objs = got[COMMAND]
    s, t, si, kpa, lts = quick[COMMAND]
    assert s.tolist() == [o["sample"] for o in objs]
    assert t.tolist() == [o["t_mono_ns"] for o in objs]
    assert si.tolist() == [o["step_index"] for o in objs] and (si < 0).any()
    assert np.array_equal(kpa, np.array([o["kpa"] for o in objs], dtype=float), equal_nan=True)
    assert lts.tolist() == lt
    lt, objs = open_log(FIXTURE).read_json(
        [STATE], until={STATE: b',"segments":'}, having={STATE: b'"source":"measured"'}
    )[STATE]
    s, t, tip, lts = quick[STATE]
    assert s.tolist() == [o["sample"] for o in objs] and len(s)
    assert np.array_equal(tip, np.array([o["tip_mm"] for o in objs], dtype=float))
    assert lts.tolist() == lt
    lt, objs = got[MARKERS]
    s, t, pos, lts = quick[MARKERS]
    names = [m["name"] for m in objs[0]["markers"]]
    assert fastjson.marker_names(open_log(FIXTURE).iter_raw(MARKERS).__next__().data) == names
    want = np.array([[m["position_mm"] for m in o["markers"]] for o in objs], dtype=float)
    assert np.array_equal(pos, want) and s.tolist() == [o["sample"] for o in objs]


def _reorder(topic: str, data: bytes, k: int) -> bytes:
    if topic not in (STATE, COMMAND, MARKERS):
        return data
    o = json.loads(data)
    return json.dumps(dict(reversed(list(o.items()))), separators=(",", ":")).encode()


def _pretty(topic: str, data: bytes, k: int) -> bytes:
    return json.dumps(json.loads(data), indent=1).encode() if topic != "/log" else data


@pytest.mark.usefixtures("parser")
@pytest.mark.parametrize("change", [_reorder, _pretty], ids=["key order", "pretty-printed"])
def test_other_writers_take_the_general_path_with_the_same_result(
    tmp_path: Path, change: Callable[[str, bytes, int], bytes]
) -> None:
    log = rewrite(FIXTURE, tmp_path / "other.mcap", change)
    for kw in KINDS.values():
        data, general, fast = both_ways(log, **kw)
        assert not fast
        same_run(data, general)
    a, b = analyze_log(FIXTURE), analyze_log(log)
    for rep in (a, b):
        rep.pop("elapsed_s")
        rep.pop("log")
    # the parsed columns are equal bit for bit (same_run); the report computed from them
    # through numpy (whose kernels depend on the arrays' layout and the CPU) to rounding
    assert_close(a, b)


def _one(topic: str, k: int, edit: Callable[[bytes], bytes]) -> Callable[[str, bytes, int], bytes]:
    def change(tp: str, data: bytes, i: int) -> bytes:
        return edit(data) if tp == topic and i == k else data

    return change


def _dup_source(data: bytes) -> bytes:  # a commanded state that ends up measured
    return data.replace(b',"segments":', b',"source":"measured","segments":', 1)


def _mkpa(data: bytes, kpa: bytes) -> bytes:
    """A measured message with another ``kpa`` (the fields after it kept)."""
    a = data.index(b',"kpa":') + len(b',"kpa":')
    return data[:a] + kpa + data[data.index(b',"lateness_ns"') :]


def _kpa_last(data: bytes) -> bytes:
    """The same measured message with ``kpa`` moved to the end."""
    o = json.loads(data)
    o["kpa"] = o.pop("kpa")
    return json.dumps(o, separators=(",", ":")).encode()


ODD = {
    "state: a second source key": (STATE, 0, _dup_source, False),
    "state: tip null": (STATE, 1, lambda d: _tip(d, b"null"), False),
    "state: tip of nulls": (STATE, 1, lambda d: _tip(d, b"[null,null,null]"), True),
    "state: tip too long": (STATE, 1, lambda d: _tip(d, b"[1.0,2.0,3.0,4.0]"), False),
    "state: tip short": (STATE, 1, lambda d: _tip(d, b"[1.0,2.0]"), False),
    "state: tip 1e400": (STATE, 1, lambda d: _tip(d, b"[1e400,2.0,3.0]"), False),
    "state: tip 1.2.3": (STATE, 1, lambda d: _tip(d, b"[1.2.3,2.0,3.0]"), False),
    "state: tip exponents": (STATE, 1, lambda d: _tip(d, b"[-1.5e-07,2E+3,-0.0]"), True),
    "state: sample 01": (STATE, 1, lambda d: d.replace(b'"sample":', b'"sample":0', 1), False),
    "state: sample 1.5": (
        STATE,
        1,
        lambda d: d.replace(b',"t_mono_ns"', b'.5,"t_mono_ns"', 1),
        False,
    ),
    "state: huge t_mono_ns": (
        STATE,
        1,
        lambda d: d.replace(b'"t_mono_ns":', b'"t_mono_ns":1234567890123456789012', 1),
        False,
    ),
    "state: a space": (STATE, 1, lambda d: d.replace(b'"sample":', b'"sample": ', 1), False),
    # a commanded state is not read: only its layout is checked (no quote, the pieces there)
    "state: commanded, sample x0": (
        STATE,
        0,
        lambda d: d.replace(b'"sample":', b'"sample":x', 1),
        True,
    ),
    "state: commanded, tip of letters": (STATE, 0, lambda d: _tip(d, b"[a,b]"), True),
    "state: commanded, tip []": (STATE, 0, lambda d: _tip(d, b"[]"), False),
    "state: commanded, a quote in t_mono_ns": (
        STATE,
        0,
        lambda d: d.replace(b'"t_mono_ns":', b'"t_mono_ns":"', 1),
        False,
    ),
    "state: measured, sample x0": (
        STATE,
        1,
        lambda d: d.replace(b'"sample":', b'"sample":x', 1),
        False,
    ),
    "state: tip 17 digits, residues": (
        STATE,
        1,
        lambda d: _tip(d, b"[0.16432362870023168,-4.965734312608437e-16,181.24369860039906]"),
        True,
    ),
    "state: tip 1e-300 (numpy reads it)": (STATE, 1, lambda d: _tip(d, b"[1e-300,2,3]"), True),
    "state: tip of 20 digits": (STATE, 1, lambda d: _tip(d, b"[1.2345678901234567890,2,3]"), True),
    "state: tip 1e+30": (STATE, 1, lambda d: _tip(d, b"[1e+30,2,3]"), True),
    "state: quote in the tip": (STATE, 0, lambda d: _tip(d, b'[1,"source":"measured",2]'), False),
    "command: a shorter kpa": (COMMAND, 3, lambda d: _kpa(d, b"[1.0,2.0]"), False),
    "command: kpa with a null": (COMMAND, 3, lambda d: _kpa(d, b"[null,1,2,3,4,5]"), True),
    "command: negative sample": (
        COMMAND,
        3,
        lambda d: d.replace(b'"sample":', b'"sample":-', 1),
        False,
    ),
    "command: step_index -0": (COMMAND, 3, lambda d: _step(d, b"-0"), True),
    "command: step_index 007": (COMMAND, 3, lambda d: _step(d, b"007"), False),
    "command: step_index -": (COMMAND, 3, lambda d: _step(d, b"-"), False),
    "command: step_index --1": (COMMAND, 3, lambda d: _step(d, b"--1"), False),
    "command: step_index 19 digits": (COMMAND, 3, lambda d: _step(d, b"1" * 19), False),
    "command: step_index 18 digits": (COMMAND, 3, lambda d: _step(d, b"1" * 18), True),
    "command: kpa odd forms": (
        COMMAND,
        3,
        lambda d: _kpa(d, b"[-0,-0.0,1E5,1e+05,0.000,-2E-3]"),
        True,
    ),
    "command: kpa 2**53 + 1, 19 digits": (
        COMMAND,
        3,
        lambda d: _kpa(d, b"[9007199254740993,1234567890123456789,0,0,0,0]"),
        True,
    ),
    "command: kpa 1e-60 (numpy reads it)": (
        COMMAND,
        3,
        lambda d: _kpa(d, b"[1e-60,0,0,0,0,0]"),
        True,
    ),
    "command: kpa 01": (COMMAND, 3, lambda d: _kpa(d, b"[01,1,2,3,4,5]"), False),
    "command: kpa 1.": (COMMAND, 3, lambda d: _kpa(d, b"[1.,1,2,3,4,5]"), False),
    "command: kpa .5": (COMMAND, 3, lambda d: _kpa(d, b"[.5,1,2,3,4,5]"), False),
    "command: kpa +1": (COMMAND, 3, lambda d: _kpa(d, b"[+1,1,2,3,4,5]"), False),
    "command: kpa 1e": (COMMAND, 3, lambda d: _kpa(d, b"[1e,1,2,3,4,5]"), False),
    "command: kpa nul": (COMMAND, 3, lambda d: _kpa(d, b"[nul,1,2,3,4,5]"), False),
    "command: kpa []": (COMMAND, 3, lambda d: _kpa(d, b"[]"), False),
    "command: kpa a trailing comma": (COMMAND, 3, lambda d: _kpa(d, b"[1,2,3,4,5,6,]"), False),
    "command: kpa 1e400": (COMMAND, 3, lambda d: _kpa(d, b"[1e400,1,2,3,4,5]"), False),
    "command: a trailing key": (COMMAND, 3, lambda d: d[:-1] + b',"x":1}', False),
    "command: not JSON": (COMMAND, 3, lambda d: d[:-1], False),
    "measured: a shorter kpa": (MEASURED, 4, lambda d: _mkpa(d, b"[1.0,2.0]"), False),
    "measured: kpa with nulls": (MEASURED, 4, lambda d: _mkpa(d, b"[null,1,2,3,4,null]"), True),
    "measured: kpa null": (MEASURED, 4, lambda d: _mkpa(d, b"null"), False),
    "measured: kpa last": (MEASURED, 4, _kpa_last, False),
    "measured: quote in kpa": (MEASURED, 4, lambda d: _mkpa(d, b'[1,"a",2,3,4,5]'), False),
    "measured: not JSON": (MEASURED, 4, lambda d: d[:-1], False),
    "measured: a fault": (
        MEASURED,
        4,
        lambda d: d.replace(b'"faults":[]', b'"faults":["x"]'),
        False,
    ),
    "measured: a trailing key": (MEASURED, 4, lambda d: d[:-1] + b',"x":1}', False),
    "measured: confirmed true": (MEASURED, 4, lambda d: d[:-1] + b',"confirmed":true}', True),
    "measured: confirmed false": (MEASURED, 4, lambda d: d[:-1] + b',"confirmed":false}', True),
    "measured: confirmed null": (MEASURED, 4, lambda d: d[:-1] + b',"confirmed":null}', False),
    "measured: lateness -5": (MEASURED, 4, lambda d: _field(d, b"lateness_ns", b"-5"), True),
    "measured: lateness 1.5": (MEASURED, 4, lambda d: _field(d, b"lateness_ns", b"1.5"), False),
    "measured: retries -1": (MEASURED, 4, lambda d: _field(d, b"retries", b"-1"), False),
    "measured: retries 01": (MEASURED, 4, lambda d: _field(d, b"retries", b"01"), False),
    "measured: kpa 17 digits": (
        MEASURED,
        4,
        lambda d: _mkpa(d, b"[0.16432362870023168,1,2,3,4,-0.0]"),
        True,
    ),
    "markers: another name": (MARKERS, 2, lambda d: d.replace(b'"tip"', b'"top"', 1), False),
    "markers: odd numbers": (MARKERS, 2, lambda d: _position(d, b"[-0,1E-3,-4.9e-16]"), True),
    "markers: a null": (MARKERS, 2, lambda d: _position(d, b"[null,1.0,2.0]"), True),
    "markers: a short position": (MARKERS, 2, lambda d: _position(d, b"[1.0,2.0]"), False),
    "markers: 1e-300": (MARKERS, 2, lambda d: _position(d, b"[1e-300,1.0,2.0]"), True),
    "markers: a marker left out": (MARKERS, 2, lambda d: _one_marker(d), False),
    "markers: another source": (
        MARKERS,
        2,
        lambda d: d.replace(b'"source":"', b'"source":"x', 1),
        False,
    ),
    "markers: position null": (
        MARKERS,
        2,
        lambda d: d.replace(b'"position_mm":[', b'"position_mm":null,"q":[', 1),
        False,
    ),
}


def _tip(data: bytes, tip: bytes) -> bytes:
    o = json.loads(data)
    head = data[: data.index(b',"tip_mm":') + len(b',"tip_mm":')]
    rest = data[data.index(b',"segments":') :]
    assert o["tip_mm"] is not None
    return head + tip + rest


def _kpa(data: bytes, kpa: bytes) -> bytes:
    return data[: data.index(b',"kpa":') + len(b',"kpa":')] + kpa + b"}"


def _step(data: bytes, value: bytes) -> bytes:
    a = data.index(b',"step_index":') + len(b',"step_index":')
    return data[:a] + value + data[data.index(b',"kpa"') :]


def _position(data: bytes, pos: bytes) -> bytes:
    """A markers message with its first marker's position_mm replaced."""
    a = data.index(b'"position_mm":') + len(b'"position_mm":')
    return data[:a] + pos + data[data.index(b"]", a) + 1 :]


def _field(data: bytes, key: bytes, value: bytes) -> bytes:
    """A message with the integer of ``key`` replaced by ``value``."""
    return re.sub(rb'"' + key + rb'":-?\d+', b'"' + key + b'":' + value, data, count=1)


def _one_marker(data: bytes) -> bytes:
    o = json.loads(data)
    o["markers"] = o["markers"][:1]
    return json.dumps(o, separators=(",", ":")).encode()


@pytest.mark.usefixtures("parser")
@pytest.mark.parametrize("chunk", [1 << 20, 2048], ids=["one chunk", "small chunks"])
@pytest.mark.parametrize("case", list(ODD))
def test_one_odd_message_gives_the_general_result(tmp_path: Path, case: str, chunk: int) -> None:
    topic, k, edit, fast_expected = ODD[case]
    log = rewrite(FIXTURE, tmp_path / "odd.mcap", _one(topic, k, edit), chunk)
    reads = {  # the kinds that read the topic (predict-only reads neither states nor markers)
        STATE: ["analyze", "all"],
        MARKERS: ["analyze", "calibrate", "all"],
        MEASURED: ["predict-only", "all"],
    }
    for kind in reads.get(topic, list(KINDS)):
        data, general, fast = both_ways(log, **KINDS[kind])
        same_run(data, general)
        assert fast == fast_expected, (kind, fast)


@pytest.mark.usefixtures("parser")
def test_a_second_source_key_makes_a_commanded_state_measured(tmp_path: Path) -> None:
    """The case the commanded states' layout check is for: the general path keeps it."""

    def edit(d: bytes) -> bytes:
        assert b'"source":"commanded"' in d
        return _dup_source(_tip(d, b"[1.0,2.0,3.0]"))

    log = rewrite(FIXTURE, tmp_path / "dup.mcap", _one(STATE, 0, edit))
    data, general, fast = both_ways(log, want_measured=False)
    assert not fast
    same_run(data, general)
    assert data.predicted_tip.values[0].tolist() == [1.0, 2.0, 3.0]  # the first of sample 0


def _states(samples: list[int], tips: list[list[float]]) -> list[tuple[str, dict, int]]:
    out = []
    for i, (s, tip) in enumerate(zip(samples, tips, strict=True)):
        for src in ("commanded", "measured"):
            out.append(
                (
                    STATE,
                    {
                        "sample": s,
                        "t_mono_ns": 10**12 + s,
                        "source": src,
                        "tip_mm": tip,
                        "segments": [],
                        "error": None,
                    },
                    10**18 + i,
                )
            )
    return out


def _write(path: Path, items: list[tuple[str, dict, int]]) -> Path:
    w = LogWriter(path, force=True)
    w.register(STATE, "armctl.ArmState")
    w.register(COMMAND, "armctl.PressureCommand")
    for topic, obj, t in items:
        w.write(topic, obj, t)
    w.close({"exit_code": "0"})
    return path


floats = st.one_of(
    st.floats(allow_nan=True, allow_infinity=False, width=64),
    st.integers(-(10**6), 10**6),
    st.sampled_from([0.0, -0.0, 1e-300, 5e-324, 1.7976931348623157e308, 123456789012.5]),
)


@pytest.mark.usefixtures("parser")
@settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    samples=st.lists(st.integers(0, 10**17), min_size=1, max_size=30),
    data=st.data(),
)
def test_fuzz_numbers_fast_equals_general(tmp_path: Path, samples: list[int], data: Any) -> None:
    n = len(samples)
    tips = [data.draw(st.lists(floats, min_size=3, max_size=3)) for _ in range(n)]
    kpas = [data.draw(st.lists(floats, min_size=4, max_size=4)) for _ in range(n)]
    steps = data.draw(st.lists(st.integers(-5, 10**6), min_size=n, max_size=n))
    items = _states(samples, tips)
    items += [
        (COMMAND, {"sample": s, "t_mono_ns": 7 * s, "step_index": si, "kpa": kpa}, 10**18)
        for s, si, kpa in zip(samples, steps, kpas, strict=True)
    ]
    log = _write(tmp_path / "fuzz.mcap", items)
    _, quick = open_log(log).read_columns(
        [STATE, COMMAND],
        fast={STATE: lambda _f: fastjson.STATE_TIPS, COMMAND: lambda _f: fastjson.COMMANDS},
    )
    assert quick[STATE] is not None and quick[COMMAND] is not None  # the writer's layout
    _, objs = open_log(log).read_json(
        [STATE], until={STATE: b',"segments":'}, having={STATE: b'"source":"measured"'}
    )[STATE]
    s, _, tip, _ = quick[STATE]
    assert s.tolist() == [o["sample"] for o in objs]
    assert np.array_equal(tip, np.array([o["tip_mm"] for o in objs], dtype=float), equal_nan=True)
    _, objs = open_log(log).read_json([COMMAND])[COMMAND]
    s, t, si, kpa, _ = quick[COMMAND]
    assert (s.tolist(), t.tolist(), si.tolist()) == (
        [o["sample"] for o in objs],
        [o["t_mono_ns"] for o in objs],
        [o["step_index"] for o in objs],
    )
    assert np.array_equal(kpa, np.array([o["kpa"] for o in objs], dtype=float), equal_nan=True)


@pytest.mark.usefixtures("parser")
def test_threads_or_none_read_the_same(monkeypatch: pytest.MonkeyPatch) -> None:
    a, _ = logdata.load_run(FIXTURE)
    monkeypatch.setattr(reader_mod, "WORKERS", 0)
    b, _ = logdata.load_run(FIXTURE)
    same_run(a, b)


def test_quick_summary_is_mcap_s(tmp_path: Path) -> None:
    from mcap.reader import SeekingReader

    for path in (FIXTURE, rewrite(FIXTURE, tmp_path / "copy.mcap", lambda t, d, k: d)):
        with open(path, "rb") as f:
            quick = reader_mod._quick_summary(f, path.stat().st_size)
            f.seek(0)
            slow = SeekingReader(f).get_summary()
        for f_ in (
            "chunk_indexes",
            "channels",
            "schemas",
            "statistics",
            "attachment_indexes",
            "metadata_indexes",
        ):
            assert getattr(quick, f_) == getattr(slow, f_), f_


@pytest.mark.parametrize("at", [-21, -26, -200, -400])
def test_a_damaged_summary_is_read_as_mcap_reads_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, at: int
) -> None:
    """Whatever the quick summary makes of a damaged summary, open_log ends as with mcap's
    reader alone."""
    bad = bytearray(FIXTURE.read_bytes())
    bad[at] ^= 0xFF  # the footer's summary start, then records inside the summary
    path = tmp_path / "bad.mcap"
    path.write_bytes(bytes(bad))

    def seen(log: Any) -> tuple:
        return (
            log.truncated,
            log.error,
            log.indexed,
            log.warnings,
            log.message_count,
            sorted(log.topics()),
            log.metadata(),
        )

    quick = seen(open_log(path))

    def refuse(f: Any, size: int) -> Any:
        raise ValueError("refused")

    monkeypatch.setattr(reader_mod, "_quick_summary", refuse)
    assert quick == seen(open_log(path))


# ----------------------------------------------------------------- the C parser's own tests


class _Spy:
    """Counts the C parser's calls and refusals (``fastjson._c`` replaced by it)."""

    def __init__(self, real: Any) -> None:
        self.real, self.calls, self.refused = real, 0, 0

    def parse(self, *args: Any) -> Any:
        self.calls += 1
        got = self.real.parse(*args)
        self.refused += got is None
        return got


def _paths(monkeypatch: pytest.MonkeyPatch) -> list[tuple[int, int]]:
    """Per fast topic read (after it is read): (chunks the C parser read, numpy reads)."""
    seen: list[tuple[int, int]] = []
    real = reader_mod._FastTopic.result

    def result(self: Any) -> Any:
        out = real(self)
        seen.append((self.c_chunks, self.numpy_reads))
        return out

    monkeypatch.setattr(reader_mod._FastTopic, "result", result)
    return seen


def test_the_usual_log_is_read_by_the_parser_chosen(
    parser: str, monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    """With the C parser built, the usual log's fast topics are read by it alone (no row
    copied into a matrix, no numpy extract), in one chunk or in many; without it, by the
    numpy extracts: a silent fallback cannot pass for speed."""
    seen = _paths(monkeypatch)
    spy = None
    if parser == "c":
        spy = _Spy(fastjson._c)
        monkeypatch.setattr(fastjson, "_c", spy)

        def no_rows(*_a: Any, **_k: Any) -> Any:
            raise AssertionError("a matrix of rows on the C path")

        monkeypatch.setattr(fastjson, "rows_at", no_rows)
    small = rewrite(FIXTURE, tmp_path / "small.mcap", lambda t, d, k: d, chunk_size=2048)
    for path in (FIXTURE, small):
        seen.clear()
        data, general, fast = both_ways(path)
        assert fast
        same_run(data, general)
        assert len(seen) == 4  # command, measured, state tips, markers
        chunks = 1 if path == FIXTURE else 10
        if parser == "c":
            assert all(c >= chunks and n == 0 for c, n in seen), seen
        else:
            assert all(c == 0 and n == 1 for c, n in seen), seen
    if spy is not None:
        assert spy.calls > 40 and spy.refused == 0


def test_a_chunk_the_parser_refuses_is_read_by_numpy(
    parser: str, monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    """A number outside the C parser's exact conversions (1e-60): that chunk alone is read by
    the numpy extract, the others by the parser, and the columns are the general path's."""
    seen = _paths(monkeypatch)
    edit = _one(COMMAND, 40, lambda d: _kpa(d, b"[1e-60,0,0,0,0,0]"))
    log = rewrite(FIXTURE, tmp_path / "tiny.mcap", edit, chunk_size=2048)
    data, general, fast = both_ways(log, **KINDS["predict-only"])
    assert fast
    same_run(data, general)
    assert data.command.values.min() == 0 and 1e-60 in data.command.values
    command = seen[0]
    assert command == ((command[0], 1) if parser == "c" else (0, 1))
    assert parser == "numpy" or command[0] > 5


def _write_many(path: Path, items: list[tuple[str, dict, int]], chunk_size: int) -> Path:
    w = LogWriter(path, force=True, chunk_size=chunk_size)
    w.register(STATE, "armctl.ArmState")
    w.register(COMMAND, "armctl.PressureCommand")
    for topic, obj, t in items:
        w.write(topic, obj, t)
    w.close({"exit_code": "0"})
    return path


def _quick(path: Path) -> dict[str, Any]:
    log = open_log(path)
    fast = {STATE: lambda _f: fastjson.STATE_TIPS, COMMAND: lambda _f: fastjson.COMMANDS}
    return log.read_columns([STATE, COMMAND], fast=fast)[1]


@pytest.mark.parametrize("batch", [16384, 1], ids=["one batch", "a batch per chunk"])
def test_the_rules_across_messages_are_the_numpy_batches(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, batch: int
) -> None:
    """Lists of two lengths, and states none of them measured, in chunks of their own: the C
    path (one call per chunk) ends as the numpy batches do, with the batches in one or
    several."""
    monkeypatch.setattr(reader_mod, "FAST_BATCH", batch)
    cmd = [
        (
            COMMAND,
            {"sample": i, "t_mono_ns": i, "step_index": 0, "kpa": [1.5] * (4 if i < 50 else 3)},
            i,
        )
        for i in range(100)
    ]
    states = [  # commanded only up to 50, then measured ones too
        (
            STATE,
            {"sample": i, "t_mono_ns": i, "source": src, "tip_mm": [1.0, 2.0, 3.0], "segments": []},
            i,
        )
        for i in range(100)
        for src in (("commanded",) if i < 50 else ("commanded", "measured"))
    ]
    log = _write_many(tmp_path / "rules.mcap", cmd + states, chunk_size=1024)
    assert len(open_log(log)._summary.chunk_indexes) > 10

    def outcome() -> Any:
        try:
            q = _quick(log)
        except Exception as e:  # noqa: BLE001 - the numpy batches' concatenation, as it is
            return type(e).__name__
        return {t: None if v is None else [c.tolist() for c in v] for t, v in q.items()}

    with_c = outcome()
    monkeypatch.setattr(fastjson, "_c", None)
    with_numpy = outcome()
    assert with_c == with_numpy
    if batch > 100:  # one batch: two lengths refused; measured states found
        assert with_c[COMMAND] is None and with_c[STATE] is not None


# JSON numbers (RFC 8259) and the ones the C parser converts (the others it refuses)
_NUMBER = re.compile(rb"(-?)(0|[1-9][0-9]*)(?:\.([0-9]+))?(?:[eE]([+-]?[0-9]+))?")


def _c_converts(text: bytes) -> bool:
    """Whether the C parser converts this list item (see _fastjson.c): null; a zero; at most
    19 significant digits M and a decimal exponent E with M <= 2**53 and |E| <= 22, or
    -54 <= E <= 27."""
    if text == b"null":
        return True
    m = _NUMBER.fullmatch(text)
    if m is None:
        return False
    digits = (m[2] + (m[3] or b"")).lstrip(b"0")
    if not digits:
        return True
    e = int(m[4] or 0) - len(m[3] or b"")
    if len(digits) > 19:
        return False
    return (int(digits) <= 2**53 and -22 <= e <= 22) or -54 <= e <= 27


def _bits(a: np.ndarray) -> list[Any]:
    """The values as their bit patterns (NaN as None): -0.0 is not 0.0."""
    flat = np.asarray(a, dtype=np.float64).reshape(-1)
    return [
        None if np.isnan(x) else int(b) for x, b in zip(flat, flat.view(np.uint64), strict=True)
    ]


_ONE_LIST = fastjson.Program(
    64, [fastjson.lit(b"["), fastjson.numbers(0), fastjson.lit(b"]"), fastjson.end()], [(-1,)]
)


@settings(max_examples=3000, deadline=None)
@given(text=st.text(alphabet="0123456789.eE+-nul", min_size=1, max_size=12).map(str.encode))
def test_the_parser_takes_json_numbers_only(text: bytes) -> None:
    """Any short text of a number's bytes as a list item: what orjson refuses, the C parser
    refuses; what orjson takes, the parser converts to the same double, or refuses exactly
    when its rules say so."""
    if not fastjson.has_c_parser():
        pytest.fail("the C parser is not built")
    msg = b"[" + text + b"]"
    got = fastjson.c_columns(_ONE_LIST, msg, np.array([0]), np.array([len(msg)]), np.zeros(1))
    try:
        want = orjson.loads(msg)
    except orjson.JSONDecodeError:
        assert got is None
        return
    if got is None:
        assert not _c_converts(text), text
        return
    assert _c_converts(text), text
    assert _bits(got[0]) == _bits(np.array(want, dtype=float)), text


_finite = st.floats(allow_nan=False, allow_infinity=False)
_number_texts = st.one_of(
    _finite.map(orjson.dumps),
    _finite.map(lambda x: repr(x).encode()).filter(lambda t: _NUMBER.fullmatch(t) is not None),
    st.from_regex(rb"-?(0|[1-9][0-9]{0,21})(\.[0-9]{1,21})?([eE][+-]?[0-9]{1,3})?", fullmatch=True),
    st.integers(-(10**20), 10**20).map(lambda i: str(i).encode()),
    st.sampled_from(
        [
            b"-0",
            b"-0.0",
            b"0.000",
            b"1E5",
            b"1e+05",
            b"1e05",
            b"-0e0",
            b"0e400",
            b"null",
            b"9007199254740993",
            b"9007199254740995",
            b"5e-324",
            b"1e-54",
            b"1e-55",
            b"1e27",
            b"1e28",
            b"1.7976931348623157e308",
            b"4.965734312608437e-16",
            b"2.5e-324",
        ]
    ),
)


_plain_texts = st.one_of(  # as armctl's logs have them
    st.floats(-1e4, 1e4).map(orjson.dumps),
    st.floats(-1e4, 1e4).map(lambda x: orjson.dumps(round(x, 4))),
    st.just(b"null"),
)


@settings(
    max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)  # (the parser fixture holds for every example)
@given(data=st.data(), n=st.integers(1, 12), k=st.integers(1, 7), measured=st.booleans())
def test_numbers_in_messages_are_orjsons(
    parser: str, data: Any, n: int, k: int, measured: bool
) -> None:
    """Command or measured messages whose lists hold random doubles and random number texts:
    the columns are what orjson.loads gives each message, bit for bit (the C parser's, or
    the numpy extract's for a chunk the parser refuses, exactly when its rules say so), or
    None when the general path must decode them."""
    kind = data.draw(st.sampled_from([_number_texts, _plain_texts]))
    texts = [data.draw(st.lists(kind, min_size=k, max_size=k)) for _ in range(n)]
    ints = data.draw(st.lists(st.integers(0, 10**18 + 5), min_size=3 * n, max_size=3 * n))
    msgs, written = [], []
    for i, row in enumerate(texts):
        s, t, x = ints[3 * i : 3 * i + 3]
        written += [s, t, x, x % 3] if measured else [s, t, x - 7]
        kpa = b",".join(row)
        if measured:
            end = data.draw(st.sampled_from([b"}", b',"confirmed":true}', b',"confirmed":false}']))
            msgs.append(
                b'{"sample":%d,"t_mono_ns":%d,"kpa":[%s],"lateness_ns":-%d,"faults":[],"retries":%d%s'
                % (s, t, kpa, x, x % 3, end)
            )
        else:
            msgs.append(
                b'{"sample":%d,"t_mono_ns":%d,"step_index":%d,"kpa":[%s]}' % (s, t, x - 7, kpa)
            )
    sep = data.draw(st.sampled_from([b"", b",", b"]}\x05", b"0" * 40]))  # what follows each
    raw = sep.join(msgs) + sep
    lengths = np.array([len(m) for m in msgs], dtype=np.int64)
    starts = np.concatenate([[0], np.cumsum(lengths + len(sep))[:-1]]).astype(np.int64)
    lts = np.arange(n, dtype=np.int64) + 10**18
    topic = reader_mod._FastTopic(lambda _f: fastjson.MEASURED if measured else fastjson.COMMANDS)
    topic.add(raw, starts, starts + lengths, lts)
    got = topic.result()
    try:
        objs = [orjson.loads(m) for m in msgs]
    except orjson.JSONDecodeError:
        objs = None
    too_long = any(len(str(abs(v))) > 18 for v in written)  # the general path reads them
    width = (fastjson.MEASURED if measured else fastjson.COMMANDS)[1]
    too_wide = lengths.max() > width  # (the layout's row)
    if objs is None or too_long or too_wide:
        assert got is None
        return
    assert got is not None
    s, t = got[0], got[1]
    assert s.dtype == t.dtype == np.int64 and got[-1].tolist() == lts.tolist()
    assert s.tolist() == [o["sample"] for o in objs] and t.tolist() == [
        o["t_mono_ns"] for o in objs
    ]
    if not measured:
        assert got[2].dtype == np.int64 and got[2].tolist() == [o["step_index"] for o in objs]
    values = got[-2]
    want = np.array([o["kpa"] for o in objs], dtype=float)
    assert values.dtype == np.float64 and values.shape == (n, k)
    assert _bits(values) == _bits(want)
    by_c = all(_c_converts(x) for row in texts for x in row)
    event("the C parser converts them all" if by_c else "a number for the numpy extract")
    if parser == "c":
        assert (topic.c_chunks, topic.numpy_reads) == ((1, 0) if by_c else (0, 1))
    else:
        assert (topic.c_chunks, topic.numpy_reads) == (0, 1)
