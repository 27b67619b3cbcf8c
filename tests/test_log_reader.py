"""open_log on complete, truncated, killed and invalid files."""

from __future__ import annotations

import hashlib
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from _log_helpers import T0, write_sample_log
from mcap.reader import NonSeekingReader, make_reader

from armctl.errors import InputError
from armctl.log.reader import open_log


@pytest.fixture(scope="module")
def complete_log(tmp_path_factory) -> tuple[Path, dict]:
    p = tmp_path_factory.mktemp("log") / "full.mcap"
    w = write_sample_log(p, 400, chunk_size=16 * 1024)
    return p, w


def _sha(p: Path) -> str:
    return hashlib.sha256(p.read_bytes()).hexdigest()


def test_reader_never_modifies_the_file(complete_log, tmp_path):
    src, _ = complete_log
    p = tmp_path / "ro.mcap"
    p.write_bytes(src.read_bytes())
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(src.read_bytes()[: src.stat().st_size // 2])
    for f in (p, cut):
        f.chmod(0o444)
        before = (_sha(f), f.stat().st_mtime_ns, f.stat().st_size)
        log = open_log(f)
        list(log.iter_messages())
        log.metadata()
        log.attachments()
        log.topics()
        assert (_sha(f), f.stat().st_mtime_ns, f.stat().st_size) == before


def test_topic_filter_only_decodes_wanted_topics(complete_log, monkeypatch):
    p, w = complete_log
    log = open_log(p)
    import armctl.log.reader as reader_mod

    calls = {"n": 0}
    real = reader_mod._loads

    def counting(data):
        calls["n"] += 1
        return real(data)

    monkeypatch.setattr(reader_mod, "_loads", counting)
    got = list(log.iter_messages(["/protocol/step", "/log"]))
    assert {t for t, _, _ in got} == {"/protocol/step", "/log"}
    assert len(got) == w["counts"]["/protocol/step"] + w["counts"]["/log"]
    assert calls["n"] == len(got)
    assert [obj["step_index"] for _, obj in log.messages("/protocol/step")] == list(range(8))


def _reference_count(f: Path) -> int:
    """Messages mcap's NonSeekingReader yields (file order) before the first error."""
    n = 0
    with open(f, "rb") as fh:
        try:
            for _ in NonSeekingReader(fh).iter_messages(log_time_order=False):
                n += 1
        except Exception:  # noqa: BLE001 - the cut
            pass
    return n


def test_truncated_at_many_points_recovers_a_growing_prefix(complete_log, tmp_path):
    p, w = complete_log
    data = p.read_bytes()
    total = sum(w["counts"].values())
    with open(p, "rb") as fh:
        (status_index,) = [
            m for m in make_reader(fh).get_summary().metadata_indexes if m.name == "run_status"
        ]
    status_end = status_index.offset + status_index.length
    cuts = sorted(
        {
            *range(0, len(data), max(1, len(data) // 37)),
            8,
            9,
            40,
            len(data) - 1,
            status_end - 1,
            status_end,
        }
    )
    last = -1
    last_span = 0.0
    for cut in cuts:
        f = tmp_path / f"cut{cut}.mcap"
        f.write_bytes(data[:cut])
        if cut < 8:
            with pytest.raises(InputError, match="not an MCAP file"):
                open_log(f)
            continue
        log = open_log(f)
        assert log.truncated and log.error, cut
        n = log.message_count
        assert n == sum(1 for _ in log.iter_messages()), cut  # counts agree with iteration
        assert n == _reference_count(f), cut  # and with mcap's own NonSeekingReader
        assert last <= n <= total, cut
        assert log.duration_s >= last_span
        last, last_span = n, log.duration_s
        names = [a.name for a in log.attachments()]
        assert set(names) <= set(w["attachments"])
        # run_status is recovered exactly when its record is complete
        assert ("run_status" in log.metadata()) == (cut >= status_end), cut
        f.unlink()
    assert last > 0.8 * total  # the last cuts keep nearly everything


def test_truncated_file_still_has_attachments_and_run_metadata(complete_log, tmp_path):
    p, w = complete_log
    data = p.read_bytes()
    f = tmp_path / "half.mcap"
    f.write_bytes(data[: len(data) // 2])
    log = open_log(f)
    assert log.truncated
    assert {a.name: a.data for a in log.attachments()} == {
        k: v[0] for k, v in w["attachments"].items()
    }
    assert log.metadata() == {"run": w["metadata"]["run"]}
    first = next(iter(log.iter_messages(["/pressure/command"])))
    assert first[1] == T0 and first[2]["sample"] == 0
    # byte-identical to what mcap's NonSeekingReader recovers, in the same order
    with open(f, "rb") as fh:
        ref = []
        try:
            for _, ch, m in NonSeekingReader(fh).iter_messages(log_time_order=False):
                ref.append((ch.topic, m.log_time, m.sequence, m.data))
        except Exception:  # noqa: BLE001 - the cut
            pass
    ours = [(m.topic, m.log_time_ns, m.sequence, m.data) for m in log.iter_raw()]
    assert ours == ref and len(ours) > 100


@pytest.mark.parametrize(
    "content,match",
    [
        (b"", "not an MCAP file"),
        (b"hello world, not mcap", "not an MCAP file"),
        (b"PK\x03\x04" + bytes(100), "not an MCAP file"),
    ],
)
def test_not_mcap_is_input_error(tmp_path, content, match):
    f = tmp_path / "x.mcap"
    f.write_bytes(content)
    with pytest.raises(InputError, match=match) as ei:
        open_log(f)
    assert ei.value.file == str(f)


def test_missing_file_and_directory_are_input_errors(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        open_log(tmp_path / "nope.mcap")
    with pytest.raises(InputError, match="directory"):
        open_log(tmp_path)


def test_garbage_after_a_valid_prefix_stops_cleanly(complete_log, tmp_path):
    p, _ = complete_log
    data = p.read_bytes()
    f = tmp_path / "garbage.mcap"
    f.write_bytes(data[: len(data) // 3] + os.urandom(5000))
    log = open_log(f)
    assert log.truncated and log.error
    n = log.message_count
    assert n == sum(1 for _ in log.iter_messages())


WRITER_SCRIPT = textwrap.dedent(
    """
    import sys, time
    from armctl.log.writer import LogWriter
    from armctl.log import foxglove as fx
    w = LogWriter(sys.argv[1], flush_interval_s=1.0)
    w.register("/pressure/command", "armctl.PressureCommand")
    w.register("/prediction/tip", "foxglove.PoseInFrame")
    w.attach("protocol/demo.yaml", b"name: demo\\n", "application/yaml")
    w.metadata("run", {"backend": "fake", "protocol": "demo"})
    print("ready", flush=True)
    t0 = time.monotonic()
    i = 0
    while True:  # 100 Hz until killed
        t = time.time_ns()
        w.write("/pressure/command",
                {"sample": i, "t_mono_ns": time.monotonic_ns(), "step_index": 0,
                 "kpa": [10.0] * 6}, t)
        w.write("/prediction/tip", fx.pose_in_frame(t, "base", (0, 0, 300)), t)
        i += 1
        time.sleep(max(0.0, t0 + i * 0.01 - time.monotonic()))
    """
)


def kill9_log(tmp_path: Path, seconds: float = 2.5) -> Path:
    """A log whose writer process was kill -9'd after ``seconds`` of writing."""
    script = tmp_path / "writer.py"
    script.write_text(WRITER_SCRIPT)
    out = tmp_path / "killed.mcap"
    proc = subprocess.Popen(
        [sys.executable, str(script), str(out)], stdout=subprocess.PIPE, text=True
    )
    try:
        assert proc.stdout is not None
        assert proc.stdout.readline().strip() == "ready"
        time.sleep(seconds)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == -signal.SIGKILL
    return out


def test_kill_9_mid_write_loses_at_most_about_a_second(tmp_path):
    p = kill9_log(tmp_path)
    log = open_log(p)
    assert log.truncated and "run_status" not in log.metadata()
    assert log.metadata()["run"]["protocol"] == "demo"
    assert [a.name for a in log.attachments()] == ["protocol/demo.yaml"]
    topics = log.topics()
    cmd = topics["/pressure/command"]
    # 2.5 s written, flushed every 1 s: at least 1 s (100 samples at 100 Hz) survives
    assert cmd.count >= 100 and log.duration_s >= 1.0, (cmd.count, log.duration_s)
    # a flush may fall between the two writes of a sample
    assert cmd.count - 1 <= topics["/prediction/tip"].count <= cmd.count
    samples = [obj["sample"] for _, obj in log.messages("/pressure/command")]
    assert samples == list(range(len(samples)))  # a gap-free prefix


def test_out_of_order_writes_come_back_in_log_time_order(tmp_path):
    """Late writers (a camera thread stamping the past) make chunks overlap in time."""
    from armctl.log.writer import LogWriter

    p = tmp_path / "ooo.mcap"
    w = LogWriter(p, chunk_size=2048)
    w.register("/a", "armctl.RunEvent")
    w.register("/late", "armctl.RunEvent")
    written = []
    for i in range(3000):
        t = T0 + i * 1_000_000
        w.write("/a", {"t_mono_ns": i, "event": "a"}, t)
        written.append(("/a", t, i))
        if i % 7 == 0 and i >= 200:
            tl = t - 150_000_000  # 150 samples in the past: several chunks back
            w.write("/late", {"t_mono_ns": i, "event": "late"}, tl)
            written.append(("/late", tl, i))
    w.close({"exit_code": "0"})
    with open(p, "rb") as fh:
        chunks = make_reader(fh).get_summary().chunk_indexes
    assert any(
        b.message_start_time < a.message_end_time for a, b in zip(chunks, chunks[1:], strict=False)
    )
    log = open_log(p)
    got = [(topic, t, obj["t_mono_ns"]) for topic, t, obj in log.iter_messages()]
    assert [t for _, t, _ in got] == sorted(t for _, t, _ in got)
    assert sorted(got) == sorted(written)
    late = [(topic, t, i) for topic, t, i in got if topic == "/late"]
    assert [(topic, t, obj["t_mono_ns"]) for topic, t, obj in log.iter_messages("/late")] == late


def test_read_json_pairs_times_with_messages_and_counts_the_undecodable(tmp_path):
    """One orjson call per topic; a message that does not decode is left out and counted,
    times stay paired with their messages, on the indexed and on the streaming path."""
    from armctl.log.writer import LogWriter

    p = tmp_path / "events.mcap"
    w = LogWriter(p, chunk_size=4096)
    w.register("/run/event", "armctl.RunEvent")
    for i in range(400):
        data = b"{broken" if i % 50 == 7 else b'{"t_mono_ns":%d,"event":"e"}' % i
        w.write_encoded("/run/event", data, T0 + i * 10_000_000)
    w.close()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(p.read_bytes()[: p.stat().st_size * 3 // 4])
    for path in (p, cut):
        log = open_log(path)
        times, objs = log.read_json(["/run/event"])["/run/event"]
        broken_read = [i for i in range(7, 400, 50) if T0 + i * 10_000_000 <= times[-1]]
        assert len(objs) > 100 and log.undecoded == len(broken_read) > 0
        assert all(t == T0 + o["t_mono_ns"] * 10_000_000 for t, o in zip(times, objs, strict=True))
    assert len(open_log(p).read_json(["/run/event"])["/run/event"][1]) == 392
