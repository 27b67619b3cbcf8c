"""Helpers for the runner's tests (area E): run the real CLI, read logs back, check them."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
PROTOCOLS = ROOT / "protocols"
PY = os.environ.get("ARMCTL_TEST_PYTHON", sys.executable)

# (time scale, rate) per shipped protocol so each runs in a few seconds; any protocol added
# to protocols/ later runs with DEFAULT_SPEED.
SPEED = {
    "demo.yaml": ("0.25", None),
    "identification.yaml": ("0.004", "200"),
    "s-motion.yaml": ("0.005", "200"),
    "workspace-sweep.yaml": ("0.004", "200"),
}
DEFAULT_SPEED = ("0.004", "200")


def armctl(*args: str, timeout: float = 120, **kw: Any) -> subprocess.CompletedProcess:
    return subprocess.run(
        [PY, "-m", "armctl", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=kw.pop("cwd", ROOT),
        **kw,
    )


def armctl_here(
    *args: str, cwd: str | Path | None = None, env: dict[str, str] | None = None
) -> subprocess.CompletedProcess:
    """``armctl ARGS`` through ``armctl.cli.main.main`` in this process, as a CompletedProcess
    (returncode, stdout, stderr): for refusals and quick commands where the process is not
    the point (it saves a Python start-up, ~0.5 s of CPU). ``env``: variables set for the
    call only. An exception that escapes the CLI is a traceback on stderr and exit 1, as in
    a subprocess. Not for runs that move or signal (``run`` installs signal handlers): use
    :func:`armctl` there."""
    import contextlib
    import io
    import traceback

    from armctl.cli.main import main

    # text streams with a .buffer, as sys.stdout has (binary writers use it)
    out, err = (io.TextIOWrapper(io.BytesIO(), encoding="utf-8", write_through=True) for _ in "oe")
    old = Path.cwd()
    saved = {k: os.environ.get(k) for k in env or {}}
    # main() installs the command line's signal handlers: pytest's own come back after it
    sigs = [signal.SIGINT, signal.SIGTERM, getattr(signal, "SIGHUP", None)]
    handlers = {s: signal.getsignal(s) for s in sigs if s is not None}
    code = 0
    try:
        os.environ.update(env or {})
        if cwd is not None:
            os.chdir(cwd)
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                main(list(args))
            except SystemExit as e:
                code = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
            except Exception:  # noqa: BLE001 - what a subprocess would print
                traceback.print_exc()
                code = 1
    finally:
        for sig, handler in handlers.items():
            signal.signal(sig, handler)
        os.chdir(old)
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    text = [f.buffer.getvalue().decode("utf-8") for f in (out, err)]  # type: ignore[attr-defined]
    return subprocess.CompletedProcess(["armctl", *args], code, *text)


def speed_args(protocol: Path) -> list[str]:
    ts, rate = SPEED.get(protocol.name, DEFAULT_SPEED)
    args = ["--time-scale", ts]
    if rate:
        args += ["--rate", rate]
    return args


def read_log(path: Path) -> tuple[Any, dict[str, list[tuple[int, Any]]]]:
    """(Log, {topic: [(log_time_ns, obj), ...]}) for every topic."""
    from armctl.log.reader import open_log

    log = open_log(path)
    topics: dict[str, list[tuple[int, Any]]] = defaultdict(list)
    for topic, t, obj in log.iter_messages():
        topics[topic].append((t, obj))
    return log, dict(topics)


def validate_all(path: Path, stride_after: int | None = None) -> int:
    """Validate every message against the schema stored in the log (JSON topics; a binary
    topic's messages have their layout's length and CDR header); returns the count.
    ``stride_after=N``: per topic, the first N messages and then every 7th (long runs)."""
    import jsonschema

    from armctl.log.reader import open_log

    log = open_log(path)
    schemas = log.schemas()
    validators = {name: jsonschema.validators.validator_for(s)(s) for name, s in schemas.items()}
    n = 0
    per_topic: dict[str, int] = defaultdict(int)
    for m in log.iter_raw():
        n += 1
        lay = log.layout(m.topic)
        if lay is not None:  # a binary topic: every message of its layout's fixed length
            assert len(m.data) == lay.length and m.data[:4] == b"\x00\x01\x00\x00", m.topic
            continue
        assert m.schema_name in validators, f"{m.topic}: schema {m.schema_name!r} not stored"
        per_topic[m.topic] += 1
        i = per_topic[m.topic]
        if stride_after is not None and i > stride_after and i % 7:
            continue
        errors = list(validators[m.schema_name].iter_errors(m.decode()))
        assert not errors, f"{m.topic} #{m.sequence}: {errors[0].message}"
    assert not log.truncated, log.error
    return n


def commands(topics: dict) -> list[dict]:
    """/pressure/command messages in sample order (the final zero command last)."""
    return sorted((o for _, o in topics["/pressure/command"]), key=lambda o: o["sample"])


def assert_safe_end(path: Path, exit_code: int) -> tuple[Any, dict]:
    """The log is complete, its run_status has the exit code, the last command is zeros."""
    log, topics = read_log(path)
    assert not log.truncated, log.error
    status = log.metadata()["run_status"]
    assert int(status["exit_code"]) == exit_code, status
    assert status["vented"] == "true", status
    cmds = commands(topics)
    assert cmds, "no command logged"
    last = cmds[-1]
    assert last["step_index"] == -1 and np.allclose(last["kpa"], 0.0), last
    assert all(c["sample"] < last["sample"] for c in cmds[:-1]), "zero command not last"
    events = [o["event"] for _, o in topics.get("/run/event", [])]
    assert events[0] == "start" and "end" in events and "vent" in events, events
    return log, topics


def wait_for_commands(path: Path, n: int, proc: subprocess.Popen, timeout: float = 30) -> int:
    """Poll the (growing) log until it holds ``n`` commands; returns how many it holds."""
    from armctl.log.reader import open_log

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise AssertionError(f"run ended early ({proc.returncode}): {proc.stderr.read()}")
        if path.exists() and path.stat().st_size > 0:
            try:
                got = sum(1 for _ in open_log(path).iter_raw("/pressure/command"))
            except Exception:  # noqa: BLE001 - the file is being written
                got = 0
            if got >= n:
                return got
        time.sleep(0.1)
    raise AssertionError(f"{path}: fewer than {n} commands after {timeout} s")


def start_run(*args: str) -> subprocess.Popen:
    return subprocess.Popen(
        [PY, "-m", "armctl", "run", *args],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def interrupt(proc: subprocess.Popen, sig: int, timeout: float = 20) -> tuple[int, str, str]:
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=timeout)
    return proc.returncode, out, err


SIGNALS = {
    "SIGINT": (signal.SIGINT, 130),
    "SIGTERM": (signal.SIGTERM, 143),
    "SIGHUP": (signal.SIGHUP, 129),
}


def make_schedule(
    levels: list[tuple[str, list[float], int]],
    rate_hz: float = 100.0,
    max_kpa: float = 100.0,
    settle: dict | None = None,
) -> Any:
    """A Schedule of ramps from one level to the next: [(label, kpa[6], n_samples), ...]."""
    from armctl.protocol.schedule import Schedule, Segment

    segs = []
    prev = np.zeros(6)
    for i, (label, kpa, n) in enumerate(levels):
        end = np.asarray(kpa, dtype=float)
        kw = {}
        if settle and label in settle:
            kw = settle[label]
        segs.append(
            Segment(
                i, "ramp", label, prev, end, n, capture=label.startswith("cap"), tags={"i": i}, **kw
            )
        )
        prev = end
    return Schedule("test", rate_hz, 6, tuple(segs), np.full(6, max_kpa))


class RecordingObserver:
    """A real (if tiny) observer: records its callbacks; can fail on request."""

    def __init__(
        self,
        name: str = "rec",
        fault_at: int | None = None,
        raise_at: int | None = None,
        capture_raises: bool = False,
    ) -> None:
        self.name = name
        self.fault_at = fault_at
        self.raise_at = raise_at
        self.capture_raises = capture_raises
        self.started = False
        self.stopped = False
        self.captures: list[tuple[int, str]] = []
        self.samples: list[int] = []

    def start(self, ctx: Any) -> None:
        self.started = True
        self.ctx = ctx

    def on_capture(self, mono_ns: int, sample: int, label: str, tags: dict) -> None:
        if self.capture_raises:
            raise RuntimeError("camera exploded")
        self.captures.append((sample, label))

    def on_sample(self, mono_ns: int, sample: int, command_kpa: Any, measured_kpa: Any) -> None:
        if self.raise_at is not None and sample >= self.raise_at:
            raise ValueError("observer bug")
        self.samples.append(sample)

    def fault(self) -> str | None:
        if self.fault_at is not None and self.samples and self.samples[-1] >= self.fault_at:
            return "camera lost"
        return None

    def stop(self) -> None:
        self.stopped = True
