"""The fixed-layout fast path (armctl.log.fastjson, Log.read_columns, load_run) gives exactly
what decoding each message gives, and steps aside (the general path) for anything else:
other key orders, pretty-printed JSON, odd numbers, lists of the wrong length, a second
"source" key, names that change. Each case compares load_run's fast attempt with the general
path on the same log, and says which way load_run went (so a silently wrong fast path fails
here, and so does one that never runs on the usual log)."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from _log_helpers import rewrite
from hypothesis import HealthCheck, given, settings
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
def test_the_fixture_takes_the_fast_path_and_gets_the_general_result(kind: str) -> None:
    data, general, fast = both_ways(FIXTURE, **KINDS[kind])
    assert fast, "the usual log must not fall back"
    same_run(data, general)
    assert data.predicted_tip is not None or kind in ("calibrate", "predict-only")
    assert ("tip" in data.markers or kind == "predict-only") and len(data.command) > 50
    assert len(data.measured) > 50 or not KINDS[kind].get("want_measured", True)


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
    assert a == b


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
    "markers: another name": (MARKERS, 2, lambda d: d.replace(b'"tip"', b'"top"', 1), False),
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


def _one_marker(data: bytes) -> bytes:
    o = json.loads(data)
    o["markers"] = o["markers"][:1]
    return json.dumps(o, separators=(",", ":")).encode()


@pytest.mark.parametrize("case", list(ODD))
def test_one_odd_message_gives_the_general_result(tmp_path: Path, case: str) -> None:
    topic, k, edit, fast_expected = ODD[case]
    log = rewrite(FIXTURE, tmp_path / "odd.mcap", _one(topic, k, edit))
    reads = {  # the kinds that read the topic (predict-only reads neither states nor markers)
        STATE: ["analyze", "all"],
        MARKERS: ["analyze", "calibrate", "all"],
        MEASURED: ["predict-only", "all"],
    }
    for kind in reads.get(topic, list(KINDS)):
        data, general, fast = both_ways(log, **KINDS[kind])
        same_run(data, general)
        assert fast == fast_expected, (kind, fast)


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
