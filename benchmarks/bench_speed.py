"""Whole-command speed on a one-hour 100 Hz run log, BEFORE and AFTER in one run (issue 11).

The log: the identification protocol (protocols/identification.yaml) with as many
repetitions per level as make ``--minutes`` (one hour: about 360 000 samples at 100 Hz),
written the way a run on the fake rig writes it: the compiled schedule's commands, measured
pressures (command + 0.2 kPa noise, clipped at 0, read through the fake rig's 12-bit ADC),
protocol steps and captures (the runner's Publisher), every prediction topic (armctl.predict,
the runner's path: the measured state every sample; tips, the commanded state, backbone and
/tf at the runner's visual rate) and 50 Hz true-arm markers (the fake tracker's messages).
Settle holds end after their minimum settle time.

The log is written twice by this tree: as log format 2 (what a run writes now: binary
per-sample topics) and as format 1 (JSON, the predictions as format 1 held them:
format1_predictions.py) for ``--before``, which may not read format 2; the sizes of both are
printed. ``--before`` is a git revision (extracted with ``git archive`` into a temporary
folder, its C extensions built in place as ``pip install`` builds them) or a folder holding
such a tree (e.g. ``git worktree add /tmp/before 39d8a2b``). Then every command runs as a
subprocess (start-up included), once with the ``--before`` tree on the format-1 log and once
with this working tree on the format-2 log, alternating, best of ``--repeat``; the
samples/s by the processes' CPU time (user + system) are printed too, since a loaded machine
stretches the wall clock:

    armctl replay LOG --predict-only --arm ARM --out X --json       samples/s
    armctl analyze LOG --json                                       samples/s
    armctl calibrate LOG -o X --json [--method tables]              samples/s
    armctl predict --pressures 40,0,0,0,50,0 --json                 s, vs python -c "import numpy"

and, in this process, ``open_log(LOG).table("/pressure/measured")`` (samples/s, this tree).

    .venv/bin/python benchmarks/bench_speed.py [--before main|DIR] [--minutes 60] [--repeat 2]
    .venv/bin/python benchmarks/bench_speed.py --quick     # a smoke run of every command

``calibrate`` runs the Fig. 5 tables path (``--method tables``) in every tree that has the
option (older trees have only that path; the marker fit of issue 19 is timed by
bench_identify.py).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
PY = sys.executable


def readings(cmd: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """The fake rig's readings of the pressures ``cmd`` (samples, channels): the pressure plus
    0.2 kPa of monitor noise, through the rig's 12-bit ADC, as a run on the fake rig logs them
    (the real board's readings are quantized too: 0.1 kPa steps)."""
    from armctl.hal.rig import load_rig
    from armctl.sim.regulators import RegulatorBank

    bank = RegulatorBank(load_rig(None, cmd.shape[1]), noise_kpa=0.0)
    bank.out_kpa = np.clip(cmd + rng.normal(0, 0.2, cmd.shape), 0, None)
    return bank.measured_kpa()


def _protocol(tmp: Path, repetitions: int, short: bool = False) -> Path:
    """The identification protocol with ``repetitions`` of its first sweep; ``short``: that
    sweep and the rest poses alone (--quick: about 10 000 samples, not the protocol's 16
    minutes)."""
    import yaml

    tmp.mkdir(parents=True, exist_ok=True)
    text = (ROOT / "protocols" / "identification.yaml").read_text()
    text = text.replace("repetitions: 5", f"repetitions: {repetitions}", 1)
    if short:
        doc = yaml.safe_load(text)
        doc["steps"] = [
            st
            for st in doc["steps"]
            if st.get("name") == "identification"
            or st["kind"] == "vent"
            or (st["kind"] == "repeat" and {x["kind"] for x in st["steps"]} <= {"hold", "capture"})
        ]
        text = yaml.safe_dump(doc, sort_keys=False)
    p = tmp / "identification-long.yaml"
    p.write_text(text)
    return p


def run_log(path: Path, minutes: float, fmt: int = 2, short: bool = False) -> int:
    """Write the benchmark log (see the module docstring); returns its sample count.
    ``fmt``: the log format, 2 (binary pressure topics, what a run writes now) or 1 (JSON
    pressure topics, what an older tree can read): the same run either way. ``short``: the
    protocol's first sweep alone (see :func:`_protocol`)."""
    from armctl.log.topics import markers
    from armctl.log.writer import LogWriter
    from armctl.model import load_arm
    from armctl.predict import Predictor
    from armctl.protocol.compiler import compile_protocol
    from armctl.protocol.loader import load_protocol
    from armctl.runner.publish import Publisher
    from armctl.sim.tracker import MARKERS_TOPIC, SOURCE, markers_record
    from armctl.sim.truearm import load_true_arm

    arm = load_arm(None)

    def schedule(reps: int):
        return compile_protocol(load_protocol(_protocol(path.parent, reps, short)), arm).schedule

    def length(s) -> int:
        return sum(
            max(1, g.settle_min_samples) if g.settle_tol_kpa is not None else g.n_samples
            for g in s.segments
        )

    # the protocol's other sweeps are fixed: only the first sweep grows with its repetitions
    base, per_rep = length(schedule(1)), length(schedule(2)) - length(schedule(1))
    sched = schedule(max(1, 1 + int(np.ceil((minutes * 60 * 100 - base) / per_rep))))
    rate = float(sched.rate_hz)
    cmds, steps, starts = [], [], []
    for si, seg in enumerate(sched.segments):
        n = seg.n_samples
        if seg.settle_tol_kpa is not None:
            n = max(1, seg.settle_min_samples)
        starts.append((len(cmds), si, n))
        for k in range(n):
            cmds.append(np.array(seg.command(k), dtype=float))
            steps.append(seg.step_index)
    cmd = np.array(cmds)
    n = len(cmd)
    rng = np.random.default_rng(1)
    meas = readings(cmd, rng)
    t0 = 10**12
    k = np.arange(n)
    mono = (t0 + k * (1e9 / rate)).astype(np.int64)
    walls = 1_700_000_000_000_000_000 + (mono - t0)
    from format1_predictions import TOPICS as FORMAT1_PREDICTIONS
    from format1_predictions import as_format1, older_steps

    from armctl.log import cdr
    from armctl.runner.publish import TOPICS

    w = LogWriter(path)
    pub = Publisher(w, arm, sched)
    if fmt == 2:
        pub.register()
    else:  # format 1: every topic JSON, as older trees wrote it
        names = {"channels": ",".join(pub.names)}
        for tp, sc in {**TOPICS, **FORMAT1_PREDICTIONS}.items():
            w.register(tp, sc, metadata=names if tp.startswith("/pressure") else None)
    lay_c, lay_m = pub.binary["/pressure/command"], pub.binary["/pressure/measured"]
    zeros = [0] * sched.n_channels
    ta = load_true_arm(None)
    lay_mk = markers(list(ta.names), SOURCE)
    if fmt == 2:
        w.register_layout(MARKERS_TOPIC, lay_mk)
    else:
        w.register(MARKERS_TOPIC, "armctl.Markers")
    w.attach("arm/default_arm.yaml", arm.source_text.encode(), "application/yaml")
    w.metadata(
        "run",
        {
            "rate_hz": rate,
            "n_channels": sched.n_channels,
            "channels": ",".join(pub.names),
            "protocol": sched.name,
            "max_pressure_kpa": json.dumps(sched.max_pressure_kpa.tolist()),
            "max_samples": n,
            "backend": "fake",
        },
    )
    seg_at = {a: (si, m) for a, si, m in starts}
    pred = Predictor(arm, every_sample=fmt == 1)  # format 1: tips, commanded states every sample
    batch = 8192
    for a in range(0, n, batch):
        sl = slice(a, min(n, a + batch))
        visual = k[sl] % pub.visual_ratio == 0  # backbone and /tf at the runner's rate
        with older_steps() if fmt == 1 else contextlib.nullcontext():  # as format 1 held them
            items, off = pred.encode(k[sl], mono[sl], walls[sl], cmd[sl], meas[sl], visual)
        mk = ta.measure(meas[sl], rng)
        for r, i in enumerate(range(sl.start, sl.stop)):
            wall = int(walls[i])
            got = seg_at.get(i)
            if got is not None:
                pub.write_step(i, wall, got[0])
                seg = sched.segments[got[0]]
                if seg.capture:
                    pub.write_capture(i, int(mono[i]), wall, seg)
            if fmt == 2:
                c = lay_c.packer.pack(cdr.HEADER, i, int(mono[i]), steps[i], *cmd[i])
                m = lay_m.packer.pack(cdr.HEADER, i, int(mono[i]), 0, *meas[i], *zeros, 0, 1)
                w.write_encoded("/pressure/command", c, wall)
                w.write_encoded("/pressure/measured", m, wall)
            else:
                w.write(
                    "/pressure/command",
                    {"sample": i, "t_mono_ns": int(mono[i]), "step_index": steps[i], "kpa": cmd[i]},
                    wall,
                )
                w.write(
                    "/pressure/measured",
                    {
                        "sample": i,
                        "t_mono_ns": int(mono[i]),
                        "kpa": meas[i],
                        "lateness_ns": 0,
                        "faults": [],
                        "retries": 0,
                    },
                    wall,
                )
            row = items[off[r] : off[r + 1]]
            for tp, data, t, _ in row if fmt == 2 else as_format1(row, pred):
                w.write_encoded(tp, data, t)
            if i % 2 == 0 and fmt == 2:
                w.write_encoded(MARKERS_TOPIC, markers_record(lay_mk, i, int(mono[i]), mk[r]), wall)
            elif i % 2 == 0:
                w.write(MARKERS_TOPIC, _format1_markers(i, int(mono[i]), ta.names, mk[r]), wall)
    if fmt == 2:
        pub.write_final(
            n, int(mono[-1]) + 10**7, int(walls[-1]) + 10**7, np.zeros(sched.n_channels)
        )
    else:
        w.write(
            "/pressure/command",
            {"sample": n, "t_mono_ns": int(mono[-1]) + 10**7, "step_index": -1, "kpa": zeros},
            int(walls[-1]) + 10**7,
        )
    w.close({"exit_code": "0", "reason": "done"})
    return n


def _format1_markers(sample: int, t_mono_ns: int, names: list[str], pos: np.ndarray) -> dict:
    """The fake tracker's ``armctl.Markers`` JSON message of format 1 (unseen ones left out)."""
    seen = [(n, p) for n, p in zip(names, pos, strict=True) if np.isfinite(p).all()]
    return {
        "sample": sample,
        "t_mono_ns": t_mono_ns,
        "source": "fake-tracker",
        "markers": [{"name": n, "position_mm": [float(v) for v in p]} for n, p in seen],
    }


def _tree(before: str, tmp: Path) -> Path:
    """The package at git revision ``before``, extracted into ``tmp/before``, with its C
    extensions built in place when it has any (as ``pip install`` builds them); ``before``
    a folder holding an ``armctl`` package: that folder, as it is."""
    if (Path(before) / "armctl" / "__init__.py").is_file():
        built = sorted(p.name.split(".")[0] for p in Path(before).glob("armctl/**/*.so"))
        print(f"before: the tree in {before}, C extensions: {built}")
        return Path(before)
    dest = tmp / "before"
    shutil.rmtree(dest, ignore_errors=True)  # an earlier run's extraction (--out)
    dest.mkdir()
    names = ["armctl"]
    has_setup = subprocess.run(
        ["git", "-C", str(ROOT), "cat-file", "-e", f"{before}:setup.py"], capture_output=True
    ).returncode == 0  # fmt: skip
    if has_setup:
        names.append("setup.py")
    arch = subprocess.run(
        ["git", "-C", str(ROOT), "archive", before, *names], capture_output=True, check=True
    ).stdout
    subprocess.run(["tar", "-x", "-C", str(dest)], input=arch, check=True)
    if has_setup:
        subprocess.run(
            [PY, "setup.py", "-q", "build_ext", "--inplace"],
            cwd=dest, capture_output=True, check=True,
        )  # fmt: skip
        print(f"before: {before}, C extensions built: "
              f"{sorted(p.name.split('.')[0] for p in dest.glob('armctl/**/*.so'))}")  # fmt: skip
    return dest


def _has_method(tree: Path) -> bool:
    """Whether the tree's ``armctl calibrate`` has ``--method`` (issue 19)."""
    _, r = _timed(tree, "-m", "armctl", "calibrate", "--help")
    return "--method" in r.stdout


def _timed(tree: Path, *args: str) -> tuple[float, subprocess.CompletedProcess]:
    """(wall-clock seconds, the finished process) of ``python ARGS`` with ``tree`` first on
    the path; the process's CPU seconds (user + system) are kept in :data:`CPU_S`."""
    env = {**os.environ, "PYTHONPATH": str(tree)}
    env.pop("PYTHONDONTWRITEBYTECODE", None)  # as installed: bytecode cached after a first run
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    r = subprocess.run([PY, *args], capture_output=True, text=True, env=env, cwd=tree)
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    CPU_S[0] = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, r


CPU_S = [0.0]  # the last _timed process's CPU seconds (a loaded machine stretches the wall)


def _table_speed(log: Path, n: int, repeat: int) -> dict[str, float]:
    """``open_log(log).table("/pressure/measured")`` in this process, best of ``repeat``
    (at least 3): samples/s by the wall clock and by CPU time."""
    from armctl.log.reader import open_log

    wall, cpu = [], []
    for _ in range(max(3, repeat)):
        t, c = time.perf_counter(), time.process_time()
        got = open_log(log).table("/pressure/measured")
        wall.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
    assert len(got) == n
    print(f"table()       /pressure/measured {n / min(wall):>12,.0f} samples/s ({min(wall):.3f} s)"
          f"   by CPU time {n / min(cpu):>12,.0f}")  # fmt: skip
    return {"after": n / min(wall), "after (cpu)": n / min(cpu)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--before", default="main", help="git revision or a folder with the tree [main]"
    )
    ap.add_argument("--minutes", type=float, default=60.0, help="log length [60]")
    ap.add_argument("--repeat", type=int, default=2, help="runs per command, best kept [2]")
    ap.add_argument("--out", type=Path, default=None, help="keep the files here")
    ap.add_argument(
        "--reuse", action="store_true", help="with --out: time the logs an earlier run left there"
    )
    ap.add_argument(
        "--commands", default="predict-only,analyze,calibrate,table,startup", help="what to time"
    )
    ap.add_argument(
        "--quick", action="store_true",
        help="a few seconds: a 30 s log, one run each, this tree against itself (no build)",
    )  # fmt: skip
    args = ap.parse_args()
    if args.quick:
        args.minutes, args.repeat = 0.5, 1
    tmpdir = tempfile.TemporaryDirectory() if args.out is None else None
    tmp = Path(tmpdir.name) if tmpdir is not None else args.out
    tmp.mkdir(parents=True, exist_ok=True)
    sys.path.insert(0, str(ROOT))
    log = tmp / "hour.mcap"
    log1 = tmp / "hour-format1.mcap"  # the same run as format 1, for a --before tree
    arm = ROOT / "armctl" / "data" / "default_arm.yaml"
    if args.quick:  # extracting and building --before takes longer than the whole quick run
        print("quick: 'before' is this tree too, on the same format-2 log (no extraction)")
        trees = {"before": ROOT, "after": ROOT}
    else:
        trees = {"before": _tree(args.before, tmp), "after": ROOT}
    t = time.perf_counter()
    if args.reuse and log.exists() and (args.quick or log1.exists()):
        from armctl.log.reader import open_log

        n = int(open_log(log).topics()["/pressure/measured"].count)
        print(f"reusing the logs in {tmp}")
    else:
        for f in (log, log1):
            f.unlink(missing_ok=True)
        n = run_log(log, args.minutes, short=args.quick)
        if not args.quick:
            assert run_log(log1, args.minutes, fmt=1) == n
    if args.quick:
        log1 = log
    print(
        f"log: {n} samples ({n / 100 / 60:.0f} min at 100 Hz), format 2 "
        f"{log.stat().st_size / 1e6:.0f} MB, format 1 {log1.stat().st_size / 1e6:.0f} MB "
        f"({log.stat().st_size / log1.stat().st_size:.2f}x), both written in "
        f"{time.perf_counter() - t:.0f} s"
    )
    logs = {"before": log1, "after": log}
    t = time.perf_counter()
    acc = 0
    steps = 1_000_000 if args.quick else 10_000_000
    for i in range(steps):  # the machine's speed, to read the figures by
        acc += i
    print(f"machine: a {steps // 1_000_000} M-step Python loop takes "
          f"{time.perf_counter() - t:.2f} s, load average {os.getloadavg()[0]:.2f}")  # fmt: skip
    tables = {tag: _has_method(tree) for tag, tree in trees.items()}
    cmds = {
        "predict-only": lambda tag: [
            "-m",
            "armctl",
            "replay",
            str(logs[tag]),
            "--predict-only",
            "--arm",
            str(arm),
            "--out",
            str(tmp / f"pred-{tag}.mcap"),
            "--json",
        ],
        "analyze": lambda tag: ["-m", "armctl", "analyze", str(logs[tag]), "--json"],
        "calibrate": lambda tag: [
            "-m",
            "armctl",
            "calibrate",
            str(logs[tag]),
            "-o",
            str(tmp / f"cal-{tag}.yaml"),
            "--force",
            "--json",
            *(["--method", "tables"] if tables[tag] else []),  # the Fig. 5 tables path
        ],
    }
    wanted = set(args.commands.split(","))
    results: dict[str, dict[str, float]] = {}
    for name, argv in cmds.items():
        if name not in wanted:
            continue
        best: dict[str, float] = {}
        cpu: dict[str, float] = {}
        for _ in range(args.repeat):
            for tag, tree in trees.items():
                for f in tmp.glob(f"*-{tag}.*"):
                    f.unlink()
                dt, r = _timed(tree, *argv(tag))
                if r.returncode != 0:
                    print(f"{name} ({tag}) failed: {r.stderr.strip()[:300]}")
                    return 1
                best[tag] = min(best.get(tag, dt), dt)
                cpu[tag] = min(cpu.get(tag, CPU_S[0]), CPU_S[0])
        results[name] = {tag: n / dt for tag, dt in best.items()}
        results[f"{name} (cpu)"] = {tag: n / c for tag, c in cpu.items()}
        print(
            f"{name:13s} before {n / best['before']:>9,.0f} samples/s ({best['before']:.1f} s)"
            f"   after {n / best['after']:>9,.0f} samples/s ({best['after']:.1f} s)"
            f"   by CPU time: before {n / cpu['before']:>9,.0f}, after {n / cpu['after']:>9,.0f}"
        )
    if "table" in wanted:
        results["table"] = _table_speed(log, n, args.repeat)
    start: dict[str, float] = {}
    for _ in range((1 if args.quick else max(3, args.repeat)) if "startup" in wanted else 0):
        for tag, argv in (
            ("numpy", ["-c", "import numpy"]),
            ("before", ["-m", "armctl", "predict", "--pressures", "40,0,0,0,50,0", "--json"]),
            ("after", ["-m", "armctl", "predict", "--pressures", "40,0,0,0,50,0", "--json"]),
        ):
            dt, r = _timed(trees.get(tag, ROOT), *argv)
            assert r.returncode == 0, r.stderr
            start[tag] = min(start.get(tag, dt), dt)
    if start:
        print(
            f"predict start-up: numpy {start['numpy']:.3f} s; before {start['before']:.3f} s "
            f"({start['before'] / start['numpy']:.1f}x), after {start['after']:.3f} s "
            f"({start['after'] / start['numpy']:.1f}x)"
        )
    results["predict_startup_s"] = start
    print("\n" + json.dumps(results))
    if tmpdir is not None:
        tmpdir.cleanup()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
