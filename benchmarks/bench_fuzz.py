"""Fuzzing campaign: hostile inputs tried per loader and per log reader, and crashes.

    .venv/bin/python benchmarks/bench_fuzz.py [--yaml 2000] [--logs 150] [--seed 0] [--quick]

A crash is any exception other than armctl's InputError (exit 2), or a call that takes
longer than 20 s (a hang), or an input file that changed; any crash makes the exit status 1
(the examples are printed). YAML: random texts built from hostile pieces (anchors,
aliases, merge keys, tags, deep brackets, huge and overflowing numbers, control characters,
bad encodings) and random bytes, through each of the five file loaders (protocol, arm,
rig, camera config, true arm); also the time of the slowest refusal. Logs: a real fake-rig
run's log (s-motion and identification) damaged at random (truncation, bit flips, zeroed
blocks, huge u64 lengths, wrong magic) through info, replay --dry-run, predict-only,
analyze, import-markers and calibrate.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import random
import signal
import subprocess
import sys
import tempfile
import time
import traceback
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
PY = sys.executable

PIECES = [
    "a", "b:", " ", "  ", "\n", "- ", "[", "]", "{", "}", ",", ":", "? ", "&x ", "*x", "&y ",
    "*y", "<<: ", "<<: *x", "!!int ", "!!float ", "!!str ", "!!binary ", "!!set ", "!!omap ",
    "!!python/object:os.system ", "'", '"', "#", "|", ">", "---\n", "...\n", "1e999",
    "1.0e+999", "9" * 5000, "0x" + "f" * 40, ".inf", "~", "2001-13-45", "190:20:30", "\t",
    "\x00", "\x1b", "\x85", "\ufeff", "é", "&a [*a]", "[" * 200, "{a: " * 100,
    "name: x\nsteps:\n  - kind: hold\n    duration_s: 1\n",
]


class Hang(Exception):
    pass


def _alarm(*_a: object) -> None:
    raise Hang()


def yaml_case(rng: random.Random) -> bytes:
    r = rng.random()
    if r < 0.15:
        return bytes(rng.randrange(256) for _ in range(rng.randrange(300)))
    text = "".join(rng.choice(PIECES) for _ in range(rng.randrange(1, 40)))
    if r < 0.25:
        return text.encode("utf-16")
    if r < 0.3:
        return text.encode("utf-8", "surrogatepass")[:-1] + b"\xff"
    if r < 0.35:  # a billion-laughs ladder
        n = rng.randrange(3, 12)
        out = "a0: &a0 [x, x, x, x, x, x, x, x, x]\n"
        for i in range(1, n):
            out += f"a{i}: &a{i} [" + ",".join([f"*a{i - 1}"] * 9) + "]\n"
        return out.encode()
    return text.encode("utf-8", "surrogatepass")


def fuzz_yaml(n: int, rng: random.Random, tmp: Path) -> dict:
    from armctl.cameras.config import load_camera_config
    from armctl.errors import InputError
    from armctl.hal.rig import load_rig
    from armctl.model import load_arm
    from armctl.protocol import load_protocol
    from armctl.sim.truearm import load_true_arm

    loaders = {"protocol": load_protocol, "arm": load_arm, "rig": load_rig,
               "camera config": load_camera_config, "true arm": load_true_arm}
    out = {}
    for name, load in loaders.items():
        crashes, slowest, examples = 0, 0.0, []
        for k in range(n):
            p = tmp / f"y{k}.yaml"
            data = yaml_case(rng)
            p.write_bytes(data)
            signal.alarm(20)
            t = time.perf_counter()
            try:
                load(p)
            except InputError:
                pass
            except BaseException as e:  # noqa: BLE001
                crashes += 1
                if len(examples) < 3:
                    examples.append(f"{type(e).__name__}: {str(e)[:100]} <- {data[:60]!r}")
            finally:
                signal.alarm(0)
            slowest = max(slowest, time.perf_counter() - t)
        out[name] = {"cases": n, "crashes": crashes, "slowest_s": round(slowest, 3),
                     "examples": examples}
        print(f"loader {name:14s} {n} cases, {crashes} crashes, slowest {slowest:.3f} s",
              flush=True)
    return out


def damage(data: bytes, rng: random.Random) -> bytes:
    b = bytearray(data)
    for _ in range(rng.randint(1, 4)):
        kind = rng.choice(["cut", "flip", "zero", "u64", "magic"])
        if not b:
            break
        i = rng.randrange(len(b))
        if kind == "cut":
            del b[i:]
        elif kind == "flip":
            b[i] ^= 1 << rng.randrange(8)
        elif kind == "zero":
            n = rng.choice([16, 512, 4096, 65536])
            b[i : i + n] = bytes(len(b[i : i + n]))
        elif kind == "u64":
            b[i : i + 8] = rng.choice([2**63 - 1, 2**40, 2**31, len(b)]).to_bytes(8, "little")
        else:
            b[rng.randrange(min(8, len(b)))] ^= 0xFF
    return bytes(b)


def fuzz_logs(n: int, rng: random.Random, tmp: Path) -> dict:
    from armctl.analysis.analyze import analyze_log
    from armctl.analysis.calibrate import calibrate
    from armctl.analysis.markers import import_markers
    from armctl.cli.info_cmd import log_info
    from armctl.errors import InputError
    from armctl.model import load_arm
    from armctl.replay.drive import replay_log
    from armctl.replay.predict_only import predict_only

    logs = {}
    for proto, ts in (("s-motion", "0.005"), ("identification", "0.004")):
        p = tmp / f"{proto}.mcap"
        r = subprocess.run([PY, "-m", "armctl", "run", str(ROOT / "protocols" / f"{proto}.yaml"),
                            "--time-scale", ts, "--rate", "200", "--tracker", "fake", "--out",
                            str(p), "-q"], capture_output=True, text=True, cwd=ROOT)
        assert r.returncode == 0, r.stderr
        logs[proto] = p.read_bytes()
    csv = tmp / "m.csv"
    csv.write_text("time_s,marker,x_mm,y_mm,z_mm\n0.0,tip,0,0,300\n")
    arm = load_arm(None)
    o = tmp / "o.mcap"
    readers = {
        "info": lambda p: log_info(p),
        "replay --dry-run": lambda p: replay_log(p, dry_run=True),
        "predict-only": lambda p: predict_only(p, o, arm, source_sha256="x", force=True),
        "analyze": lambda p: analyze_log(p),
        "import-markers": lambda p: import_markers(p, csv, o, align_to="start", force=True),
        "calibrate": lambda p: calibrate(p, tmp / "arm.yaml", force=True),
    }
    stats = {k: {"cases": 0, "crashes": 0, "examples": []} for k in readers}
    for k in range(n):
        for name, read in readers.items():
            src = logs["identification" if name == "calibrate" else "s-motion"]
            p = tmp / "bad.mcap"
            bad = damage(src, rng)
            p.write_bytes(bad)
            st = stats[name]
            st["cases"] += 1
            signal.alarm(20)
            try:
                read(p)
            except InputError:
                pass
            except BaseException:  # noqa: BLE001
                st["crashes"] += 1
                if len(st["examples"]) < 3:
                    st["examples"].append(traceback.format_exc().strip().splitlines()[-1][:160])
            finally:
                signal.alarm(0)
            if hashlib.sha256(p.read_bytes()).digest() != hashlib.sha256(bad).digest():
                st["crashes"] += 1
                st["examples"].append("input modified")
        if (k + 1) % 25 == 0:
            print(f"logs: {k + 1}/{n} damaged logs per reader", flush=True)
    for name, st in stats.items():
        print(f"reader {name:16s} {st['cases']} cases, {st['crashes']} crashes", flush=True)
    return stats


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--yaml", type=int, default=2000, help="cases per loader")
    ap.add_argument("--logs", type=int, default=150, help="damaged logs per reader")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--quick", action="store_true", help="a few seconds: 40 texts, 2 logs")
    args = ap.parse_args()
    if args.quick:
        args.yaml, args.logs = 40, 2
    signal.signal(signal.SIGALRM, _alarm)
    rng = random.Random(args.seed)
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        out = {"loaders": fuzz_yaml(args.yaml, rng, tmp), "readers": fuzz_logs(args.logs, rng, tmp)}
    total = sum(v["crashes"] for g in out.values() for v in g.values())
    print(f"total crashes: {total}")
    for group in out.values():
        for name, st in group.items():
            for ex in st["examples"]:
                print(f"  {name}: {ex}")
    if args.json:
        args.json.write_text(json.dumps(out, indent=1))
    return 1 if total else 0  # a crash is a bug, not a figure


if __name__ == "__main__":
    raise SystemExit(main())
