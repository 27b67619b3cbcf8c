"""The serial link under faults: run completion and missed readbacks, and link death to safe state.

    .venv/bin/python benchmarks/bench_link.py [--trials 3] [--deaths 20] [--json out.json]
    .venv/bin/python benchmarks/bench_link.py --quick    # a smoke run on a 1.5 s protocol

1. ``armctl run protocols/demo.yaml --backend itv0030`` over a pty against ``armctl emulate``
   with default options, at byte corruption 0.1, 0.5, 1, 2 and 5 % (both directions) and at
   1, 5 and 10 % dropped replies: the fraction of runs that complete (exit 0) and the
   missed-readback rate (unconfirmed samples / samples) of the runs.
2. Link death: the demo runs in this process on the itv0030 backend; 1.5 s in, the emulator
   is frozen (SIGSTOP: a hung board that holds the line open). Measured: the time from the
   freeze to the backend's first vent() call (the safe state), p50 and max over ``--deaths``
   trials, and the silence the backend reported (``no valid reply for N ms``).
Wall-clock on a shared machine: CPU contention shows up as extra unconfirmed samples.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT))
PY = sys.executable
DEMO = ROOT / "protocols" / "demo.yaml"
QUICK_PROTOCOL = """\
name: bench-link-quick
rate_hz: 100
limits: {max_pressure_kpa: 100, max_slew_kpa_s: 100}
steps:
  - {kind: ramp, target_kpa: {s1c1: 20}, duration_s: 0.4}
  - {kind: hold, duration_s: 0.8}
  - {kind: vent, duration_s: 0.3}
"""


def _emulator(*args: str) -> subprocess.Popen:
    p = subprocess.Popen([PY, "-m", "armctl.cli.emulate", "--pty", *args],
                         stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    assert p.stdout is not None
    p.url = p.stdout.readline().strip()  # type: ignore[attr-defined]
    return p


def _stop(p: subprocess.Popen) -> None:
    with_cont = getattr(signal, "SIGCONT", None)
    if with_cont is not None:
        os.kill(p.pid, with_cont)
    p.terminate()
    try:
        p.wait(5)
    except subprocess.TimeoutExpired:
        p.kill()
        p.wait()


def noisy_runs(trials: int, tmp: Path, protocol: Path = DEMO, quick: bool = False) -> list[dict]:
    rows = []
    settings = [("--corrupt-rate", r) for r in ("0.001", "0.005", "0.01", "0.02", "0.05")]
    settings += [("--drop-rate", r) for r in ("0.01", "0.05", "0.1")]
    if quick:
        settings = [("--corrupt-rate", "0.01")]
    for flag, rate in settings:
        done = 0
        unconfirmed = samples = 0
        reasons = []
        for k in range(trials):
            emu = _emulator(flag, rate, "--seed", str(k + 1))
            out = tmp / f"run-{flag[2:]}-{rate}-{k}.mcap"
            try:
                r = subprocess.run(
                    [PY, "-m", "armctl", "run", str(protocol), "--backend", "itv0030", "--port",
                     emu.url, "--out", str(out), "--json", "-q"],  # type: ignore[attr-defined]
                    capture_output=True, text=True, timeout=120,
                )
            finally:
                _stop(emu)
            res = json.loads(r.stdout.strip().splitlines()[-1])
            done += r.returncode == 0
            unconfirmed += int(res.get("unconfirmed") or 0)
            samples += int(res.get("samples") or 0)
            if r.returncode:
                reasons.append(res.get("reason", "")[:120])
        row = {
            "fault": flag[2:],
            "rate": float(rate),
            "runs": trials,
            "completed": done,
            "completion_rate": done / trials,
            "missed_readback_rate": round(unconfirmed / samples, 4) if samples else None,
            "failures": reasons,
        }
        rows.append(row)
        print(f"{flag[2:]:13s} {float(rate) * 100:5.1f} %: completed {done}/{trials}, "
              f"missed readbacks {row['missed_readback_rate']}", flush=True)
    return rows


def link_deaths(n: int, tmp: Path, protocol: Path = DEMO, freeze_s: float = 1.5) -> dict:
    from armctl.hal.registry import create_backend
    from armctl.log.writer import LogWriter
    from armctl.runner.engine import run_schedule
    from armctl.runner.execute import compile_run

    compiled = compile_run(protocol)
    lags_ms, silences_ms = [], []
    for k in range(n):
        emu = _emulator()
        try:
            be = create_backend("itv0030", rig=compiled.rig, port=emu.url,  # type: ignore[attr-defined]
                                n_channels=compiled.schedule.n_channels)
            t_vent: list[int] = []
            vent = be.vent

            def timed_vent(vent=vent, t_vent=t_vent) -> bool:
                t_vent.append(time.monotonic_ns())
                return vent()

            be.vent = timed_vent  # type: ignore[method-assign]
            t_kill: list[int] = []

            def freeze(pid=emu.pid, t_kill=t_kill) -> None:
                time.sleep(freeze_s)
                t_kill.append(time.monotonic_ns())
                os.kill(pid, signal.SIGSTOP)

            threading.Thread(target=freeze, daemon=True).start()
            res = run_schedule(compiled.schedule, be, arm=compiled.arm,
                               log=LogWriter(tmp / f"death-{k}.mcap"), run_dir=tmp,
                               install_signals=False)
        finally:
            _stop(emu)
        assert res.exit_code == 1 and t_kill and t_vent, res.reason
        lags_ms.append((t_vent[0] - t_kill[0]) / 1e6)
        m = re.search(r"no valid reply for (\d+) ms", res.reason)
        if m:
            silences_ms.append(float(m.group(1)))
        print(f"death {k + 1:2d}: safe state {lags_ms[-1]:6.1f} ms after the freeze "
              f"({res.reason[:90]})", flush=True)
    return {
        "trials": n,
        "link_timeout_ms": be.describe()["link_timeout_ms"],
        "to_safe_state_ms": {"p50": round(statistics.median(lags_ms), 1),
                             "max": round(max(lags_ms), 1)},
        "reported_silence_ms": {"p50": statistics.median(silences_ms) if silences_ms else None,
                                "max": max(silences_ms) if silences_ms else None},
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=3)
    ap.add_argument("--deaths", type=int, default=20)
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument(
        "--quick", action="store_true",
        help="a few seconds: a 1.5 s protocol, 1 % corruption, one trial, one death",
    )  # fmt: skip
    args = ap.parse_args()
    if args.quick:
        args.trials, args.deaths = 1, 1
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        proto, freeze_s = DEMO, 1.5
        if args.quick:
            proto, freeze_s = tmp / "quick.yaml", 0.6
            proto.write_text(QUICK_PROTOCOL)
        out = {"noisy": noisy_runs(args.trials, tmp, proto, args.quick) if args.trials else [],
               "death": link_deaths(args.deaths, tmp, proto, freeze_s) if args.deaths else None}
    if out["death"]:
        dd = out["death"]["to_safe_state_ms"]
        print(f"link death -> safe state: p50 {dd['p50']} ms, max {dd['max']} ms over "
              f"{args.deaths} trials (link_timeout_ms {out['death']['link_timeout_ms']}, 100 Hz)")
    if args.json:
        args.json.write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
