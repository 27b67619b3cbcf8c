"""``armctl analyze`` and ``armctl calibrate`` give the same outputs BEFORE and AFTER (issue 11).

Runs both commands on each log with the code of ``--before`` (a git revision, extracted with
``git archive``) and with this working tree, writing to the same output paths, and compares
the JSON printed (``elapsed_s``, a timing, left out) and the calibrated arm YAML (bytes).

    .venv/bin/python benchmarks/same_outputs.py [--before main] LOG [LOG ...]
    .venv/bin/python benchmarks/same_outputs.py --quick [--before main]   # a fast s-motion run

Exit status 0 when everything is the same, 1 otherwise (the differences are printed).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PY = sys.executable
TIMING = ("elapsed_s",)


def _run(tree: Path, args: list[str]) -> tuple[int, str, str]:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    r = subprocess.run(
        [PY, "-m", "armctl", *args], capture_output=True, text=True, env=env, cwd=tree
    )
    return r.returncode, r.stdout, r.stderr


def _json(text: str) -> object:
    try:
        obj = json.loads(text)
    except ValueError:
        return text
    if isinstance(obj, dict):
        for k in TIMING:
            obj.pop(k, None)
    return obj


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("logs", nargs="*", type=Path)
    ap.add_argument("--before", default="main", help="git revision to compare with [main]")
    ap.add_argument(
        "--quick", action="store_true", help="a few seconds: on the log of a fast s-motion run"
    )
    args = ap.parse_args()
    if not args.logs and not args.quick:
        ap.error("give LOG files, or --quick")
    same = True
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        if args.quick and not args.logs:
            demo = tmp / "s-motion.mcap"
            r = subprocess.run(
                [PY, "-m", "armctl", "run", str(ROOT / "protocols" / "s-motion.yaml"),
                 "--time-scale", "0.005", "--rate", "200", "--tracker", "fake", "--out",
                 str(demo), "-q"],
                capture_output=True, text=True, cwd=ROOT,
            )  # fmt: skip
            if r.returncode != 0:
                print(f"the demo run failed: {r.stderr.strip()[:300]}")
                return 1
            args.logs = [demo]
        before = tmp / "before"
        before.mkdir()
        arch = subprocess.run(
            ["git", "-C", str(ROOT), "archive", args.before, "armctl"],
            capture_output=True,
            check=True,
        ).stdout
        subprocess.run(["tar", "-x", "-C", str(before)], input=arch, check=True)
        for log in args.logs:
            log = log.resolve()
            cal = tmp / "cal.yaml"
            for name, argv in (
                ("analyze", ["analyze", str(log), "--json"]),
                ("calibrate", ["calibrate", str(log), "-o", str(cal), "--force", "--json"]),
            ):
                got = {}
                for tag, tree in (("before", before), ("after", ROOT)):
                    cal.unlink(missing_ok=True)
                    rc, out, err = _run(tree, argv)
                    yaml = cal.read_bytes() if cal.exists() else None
                    got[tag] = (rc, _json(out), err.strip(), yaml)
                ok = got["before"] == got["after"]
                same &= ok
                print(
                    f"{log.name}: {name}: {'same' if ok else 'DIFFERENT'} (exit {got['after'][0]})"
                )
                if not ok:
                    for part, a, b in zip(
                        ("exit", "json", "stderr", "yaml"), got["before"], got["after"], strict=True
                    ):
                        if a != b:
                            print(
                                f"  {part}: before {str(a)[:300]!r}\n  {part}: after  "
                                f"{str(b)[:300]!r}"
                            )
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main())
