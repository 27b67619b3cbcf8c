"""The output-file rule (armctl/outputs.py) for every writer: an existing file is exit 2 and
untouched, --force replaces it atomically, missing folders are handled before any work."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from _run_helpers import PROTOCOLS, PY, armctl, armctl_here

from armctl.errors import InputError
from armctl.outputs import OutputFile, check_output, open_output, write_output

SENTINEL = b"precious data, never to be replaced\n"


# ---------------------------------------------------------------- the helper itself
def test_existing_file_is_refused_and_untouched(tmp_path: Path) -> None:
    p = tmp_path / "a.txt"
    p.write_bytes(SENTINEL)
    with pytest.raises(InputError, match="already exists.*--force") as ei:
        check_output(p, "--out")
    assert str(p) in str(ei.value) and "--out" in str(ei.value)
    with pytest.raises(InputError, match="already exists"):
        write_output(p, "other")
    assert p.read_bytes() == SENTINEL
    write_output(p, "other", force=True)
    assert p.read_text() == "other"
    assert sorted(os.listdir(tmp_path)) == ["a.txt"]  # no temporary file left


def test_missing_folders_are_created_and_bad_parents_refused(tmp_path: Path) -> None:
    write_output(tmp_path / "x" / "y" / "z.csv", b"1\n")
    assert (tmp_path / "x" / "y" / "z.csv").read_bytes() == b"1\n"
    (tmp_path / "file").write_text("")
    with pytest.raises(InputError, match="is not a directory"):
        check_output(tmp_path / "file" / "sub" / "p.png", "--plot")
    with pytest.raises(InputError, match="is a directory"):
        check_output(tmp_path / "x", "--out", force=True)
    with pytest.raises(InputError, match=r"\.png"):
        check_output(tmp_path / "p.jpg", "--plot", suffix=(".png",))


def test_a_failing_block_leaves_nothing(tmp_path: Path) -> None:
    p = tmp_path / "p.csv"
    p.write_bytes(SENTINEL)
    with pytest.raises(RuntimeError), open_output(p, force=True, text=True) as f:
        f.write("half a ")
        raise RuntimeError("crash")
    assert p.read_bytes() == SENTINEL and os.listdir(tmp_path) == ["p.csv"]


def test_a_file_appearing_after_the_check_is_not_replaced(tmp_path: Path) -> None:
    p = tmp_path / "race.bin"
    out = OutputFile(p)  # no force: checked ... then someone else creates the file
    out.file.write(b"mine")
    p.write_bytes(SENTINEL)
    with pytest.raises(InputError, match="already exists"):
        out.commit()
    assert p.read_bytes() == SENTINEL and os.listdir(tmp_path) == ["race.bin"]


def test_streaming_output_is_exclusive(tmp_path: Path) -> None:
    p = tmp_path / "log.mcap"
    a = OutputFile(p, streaming=True)
    with pytest.raises(InputError, match="already exists"):
        OutputFile(p, streaming=True)
    a.file.write(b"x")
    a.commit()
    b = OutputFile(p, streaming=True, force=True)  # beside, renamed on commit
    b.file.write(b"new")
    assert p.read_bytes() == b"x"
    b.commit()
    assert p.read_bytes() == b"new"


_SLOW_WRITER = r"""
import sys, time
from armctl.outputs import open_output
with open_output(sys.argv[1], force=True) as f:
    for i in range(10_000):
        f.write(b"N" * 65536)
        f.flush()
        if i == 3:
            print("writing", flush=True)
        time.sleep(0.01)
"""


@pytest.mark.parametrize("log", [False, True])
def test_kill_9_mid_write_keeps_the_old_file(tmp_path: Path, log: bool) -> None:
    p = tmp_path / ("x.mcap" if log else "x.png")
    p.write_bytes(SENTINEL)
    code = _SLOW_WRITER
    if log:  # a forced log replacement: the run's LogWriter, killed mid-run
        code = r"""
import sys, time
from armctl.log.writer import LogWriter
w = LogWriter(sys.argv[1], force=True, flush_interval_s=0.05)
w.register("/log", "foxglove.Log")
for i in range(100_000):
    w.write("/log", {"timestamp": {"sec": 0, "nsec": 0}, "level": 2, "message": "m" * 500,
                     "name": "t", "file": "", "line": 0}, i)
    if i == 200:
        print("writing", flush=True)
    time.sleep(0.001)
"""
    proc = subprocess.Popen([PY, "-c", code, str(p)], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "writing"
        time.sleep(0.1)
        beside = [n for n in os.listdir(tmp_path) if n != p.name]
        assert beside and os.path.getsize(tmp_path / beside[0]) > 0  # really mid-write
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
    assert proc.returncode == -signal.SIGKILL
    assert p.read_bytes() == SENTINEL  # the good file is whole, never half a file


# ---------------------------------------------------------------- every writer, via the CLI
@pytest.fixture(scope="module")
def work(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("writers")
    r = armctl(
        "run",
        str(PROTOCOLS / "demo.yaml"),
        "--time-scale",
        "0.05",
        "--out",
        str(d / "src.mcap"),
        "-q",
    )
    assert r.returncode == 0, r.stderr
    from armctl.analysis.calibration_fit import IdentRecord, write_lengths_csv
    from armctl.model import load_arm

    arm = load_arm(None)
    seg, ch, pr, ls = [], [], [], []
    for s in (1, 2):
        for c in (1, 2, 3):
            for lv in (0.0, 20.0, 40.0, 60.0, 80.0):
                pk = np.zeros(6)
                pk[3 * (s - 1) + c - 1] = lv
                seg.append(s)
                ch.append(c if lv else 0)
                pr.append(lv)
                ls.append(arm.lengths_from_pressures(pk)[3 * (s - 1) : 3 * s])
    rec = IdentRecord(np.array(seg), np.array(ch), np.array(pr), np.array(ls), None)
    write_lengths_csv(d / "lengths.csv", rec)
    (d / "markers.csv").write_text("time_s,marker,x_mm,y_mm,z_mm\n0.0,tip,0,0,300\n")
    return d


def _cases(d: Path) -> dict[str, tuple[list[str], Path]]:
    src, arm = str(d / "src.mcap"), str(Path(__file__).parents[1] / "armctl/data/default_arm.yaml")
    ex = d / "existing"
    return {
        "run --out": (
            [
                "run",
                str(PROTOCOLS / "demo.yaml"),
                "--time-scale",
                "0.05",
                "-q",
                "--out",
                str(ex / "run.mcap"),
            ],
            ex / "run.mcap",
        ),
        "replay --out": (
            ["replay", src, "--rate", "10", "--out", str(ex / "re.mcap")],
            ex / "re.mcap",
        ),
        "replay --dry-run --out": (
            ["replay", src, "--dry-run", "--out", str(ex / "re.mcap")],
            ex / "re.mcap",
        ),
        "replay --predict-only --out": (
            ["replay", src, "--predict-only", "--arm", arm, "--out", str(ex / "pred.mcap")],
            ex / "pred.mcap",
        ),
        "import-markers -o": (
            [
                "import-markers",
                src,
                str(d / "markers.csv"),
                "--align",
                "start",
                "-o",
                str(ex / "mk.mcap"),
            ],
            ex / "mk.mcap",
        ),
        "calibrate -o": (
            ["calibrate", str(d / "lengths.csv"), "-o", str(ex / "arm.yaml")],
            ex / "arm.yaml",
        ),
        "calibrate --plot": (
            [
                "calibrate",
                str(d / "lengths.csv"),
                "-o",
                str(d / "new-arm.yaml"),
                "--plot",
                str(ex / "fig5.png"),
            ],
            ex / "fig5.png",
        ),
        "analyze --plot": (["analyze", src, "--plot", str(ex / "fig6.png")], ex / "fig6.png"),
        "workspace --plot": (
            ["workspace", "--samples", "200", "--plot", str(ex / "ws.png")],
            ex / "ws.png",
        ),
        "goto --out": ([*GOTO, "--out", str(ex / "goto.mcap")], ex / "goto.mcap"),
        "goto --learn": (
            [*GOTO, "--out", str(d / "g.mcap"), "--learn", str(ex / "learned.yaml")],
            ex / "learned.yaml",
        ),
    }


GOTO = ["goto", "0", "0", "400", "--time-scale", "0.25", "--rate", "200"]  # quick: out of reach


CASES = list(_cases(Path("/x")))


@pytest.mark.parametrize("case", CASES)
def test_no_writer_replaces_an_existing_file(work: Path, case: str) -> None:
    args, target = _cases(work)[case]
    target.parent.mkdir(exist_ok=True)
    target.write_bytes(SENTINEL)
    before = set(os.listdir(work))
    r = armctl_here(*args, "--json")  # the CLI in this process: refused before anything runs
    assert r.returncode == 2, (r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and str(target) in lines[0] and "already exists" in lines[0], lines
    assert '"ok": false' in r.stdout
    assert target.read_bytes() == SENTINEL
    assert set(os.listdir(work)) == before  # nothing else written (e.g. calibrate's -o)
    assert os.listdir(target.parent) == [target.name]
    target.unlink()


@pytest.mark.parametrize(
    "case",
    [
        "run --out",
        "replay --predict-only --out",
        "import-markers -o",
        "calibrate -o",
        "workspace --plot",
        "goto --out",
    ],
)
def test_force_replaces(work: Path, case: str) -> None:
    args, target = _cases(work)[case]
    target.parent.mkdir(exist_ok=True)
    target.write_bytes(SENTINEL)
    r = armctl(*args, "--force", "--json")
    assert r.returncode == 0, r.stderr
    assert target.read_bytes() != SENTINEL and target.stat().st_size > 100
    assert os.listdir(target.parent) == [target.name]  # no temporary file left
    target.unlink()


def test_a_plot_into_a_bad_folder_fails_before_any_work(work: Path) -> None:
    (work / "afile").write_text("")
    out = work / "never.yaml"
    r = armctl_here(
        "calibrate",
        str(work / "lengths.csv"),
        "-o",
        str(out),
        "--plot",
        str(work / "afile" / "fig.png"),
        "--json",
    )
    assert r.returncode == 2 and "afile is not a directory" in r.stderr
    assert not out.exists()  # -o was not written first
    r = armctl(
        "calibrate",
        str(work / "lengths.csv"),
        "-o",
        str(out),
        "--plot",
        str(work / "new" / "deeper" / "fig.png"),
        "--json",
    )
    assert r.returncode == 0, r.stderr  # missing folders are created, for every writer
    assert out.is_file() and (work / "new" / "deeper" / "fig.png").stat().st_size > 1000


def test_frame_files_never_land_in_an_existing_frame_folder(work: Path) -> None:
    out = work / "frames-run.mcap"
    frames = work / "frames-run" / "cameras"
    frames.mkdir(parents=True)
    (frames / "left").mkdir()
    r = armctl("run", str(PROTOCOLS / "demo.yaml"), "--time-scale", "0.05", "-q",
               "--cameras", "fake", "--out", str(out))
    assert r.returncode == 2 and "frame folder" in r.stderr and str(frames) in r.stderr
    assert not out.exists() and os.listdir(frames) == ["left"]


def test_a_derived_log_is_never_its_input(tmp_path: Path) -> None:
    from armctl.outputs import check_new_log

    src = tmp_path / "run.mcap"
    src.write_bytes(SENTINEL)
    (tmp_path / "sub").mkdir()
    for same in (src, tmp_path / "sub" / ".." / "run.mcap"):
        with pytest.raises(InputError, match="must be a new file") as ei:
            check_new_log(same, src, "-o", force=True)
        assert "-o" in str(ei.value)
    with pytest.raises(InputError, match=r"must be a \.mcap file"):
        check_new_log(tmp_path / "out.txt", src, "--out")
    assert check_new_log(tmp_path / "out.mcap", src, "--out") == (src, tmp_path / "out.mcap")
    assert src.read_bytes() == SENTINEL


def test_save_figure_closes_the_figure_saved_or_not(tmp_path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from armctl.outputs import save_figure

    out = tmp_path / "fig.png"
    fig = plt.figure()  # other tests in this process may hold figures of their own
    save_figure(fig, out)
    assert out.read_bytes().startswith(b"\x89PNG") and fig.number not in plt.get_fignums()
    fig = plt.figure()
    with pytest.raises(InputError, match="already exists"):
        save_figure(fig, out)
    assert fig.number not in plt.get_fignums()
