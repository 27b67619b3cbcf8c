"""An exit 2 leaves no new file, for every command that writes one (issue 24 §2): every
check that can refuse runs before any file is created. Each case runs the real CLI (its
main(), in pytest's process: armctl_here) in a scratch folder (default output names land
there too) and compares the folder before and after, file by file, sizes and modification
times included."""

from __future__ import annotations

from pathlib import Path

import pytest
from _analysis_helpers import synthetic_log
from _run_helpers import PROTOCOLS, armctl_here


def _snapshot(root: Path) -> dict[str, tuple[int, int]]:
    return {
        str(p.relative_to(root)): (p.stat().st_size, p.stat().st_mtime_ns)
        for p in sorted(root.rglob("*"))
    }


@pytest.fixture(scope="module")
def inputs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("inputs")
    synthetic_log(d / "sine.mcap", n_samples=300)
    synthetic_log(d / "jump.mcap", n_samples=300, shape="jump")
    (d / "bad.yaml").write_text("name: bad\nrate_hz: 100\nsteps:\n  - {kind: ramp}\n")
    (d / "not-a-log.mcap").write_text("this is not an MCAP file\n")
    (d / "markers.csv").write_text("time_s,marker,x_mm\n0.1,tip,nope\n")
    (d / "existing.json").write_text("{}\n")
    (d / "cam0").mkdir()
    (d / "cam1").mkdir()
    return d


DEMO = str(PROTOCOLS / "demo.yaml")
# (case id, argv with {in} for the inputs folder); outputs are relative: the scratch folder
CASES = [
    ("run-bad-protocol", ["run", "{in}/bad.yaml", "--out", "out.mcap"]),
    ("run-missing-port", ["run", DEMO, "--backend", "itv0030", "--port", "/dev/armctl-none"]),
    ("run-fast-on-hardware", ["run", DEMO, "--backend", "itv0030", "--time-scale", "0.5"]),
    ("goto-bad-tolerance", ["goto", "0", "0", "150", "--tolerance-mm", "-1", "--out", "g.mcap"]),
    ("replay-over-slew", ["replay", "{in}/jump.mcap", "--out", "r.mcap"]),
    ("replay-over-slew-default-name", ["replay", "{in}/jump.mcap"]),
    (
        "replay-fast-on-hardware",
        ["replay", "{in}/sine.mcap", "--rate", "2", "--backend", "itv0030", "--port", "/dev/null"],
    ),
    ("replay-missing-port", ["replay", "{in}/sine.mcap", "--backend", "itv0030"]),
    (
        "predict-only-missing-arm",
        ["replay", "{in}/sine.mcap", "--predict-only", "--arm", "no.yaml"],
    ),
    (
        "calibrate-no-markers",
        [
            "calibrate",
            "{in}/sine.mcap",
            "-o",
            "arm.yaml",
            "--lengths-csv",
            "len.csv",
            "--plot",
            "cal.png",
        ],
    ),
    (
        "import-markers-bad-csv",
        ["import-markers", "{in}/sine.mcap", "{in}/markers.csv", "-o", "m.mcap"],
    ),
    ("analyze-not-a-log", ["analyze", "{in}/not-a-log.mcap", "--plot", "err.png"]),
    ("workspace-bad-samples", ["workspace", "--samples", "-5", "--plot", "ws.png"]),
    ("stereo-board-bad-squares", ["stereo", "board", "-o", "board.png", "--squares", "1x1"]),
    (
        "stereo-calibrate-missing-board",
        ["stereo", "calibrate", "--board", "no.yaml", "{in}/cam0", "{in}/cam1", "-o", "s.yaml"],
    ),
    ("track-missing-stereo", ["track", "{in}/sine.mcap", "--stereo", "no.yaml", "-o", "t.mcap"]),
    ("schema-existing-output", ["protocol", "schema", "-o", "{in}/existing.json"]),
]


@pytest.mark.parametrize("argv", [c[1] for c in CASES], ids=[c[0] for c in CASES])
def test_an_exit_2_leaves_no_new_file(tmp_path: Path, inputs: Path, argv: list[str]) -> None:
    args = [a.replace("{in}", str(inputs)) for a in argv]
    before_in, before = _snapshot(inputs), _snapshot(tmp_path)
    r = armctl_here(*args, cwd=tmp_path)
    assert r.returncode == 2, (r.returncode, r.stderr[-2000:])
    assert r.stderr.startswith("armctl: error:") and r.stderr.count("\n") == 1, r.stderr
    assert _snapshot(tmp_path) == before, f"{args} left files behind"
    assert _snapshot(inputs) == before_in, f"{args} changed its inputs"
