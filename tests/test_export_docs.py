"""docs/analysis.md "Your own analysis in Python": its Python blocks run as written, in order,
in a folder holding what they name (runs/demo.mcap, its export in exported/, a folder export
of three runs in lab/), and give what the text says."""

from __future__ import annotations

import os
import re
import sys
from pathlib import Path

from _export_helpers import ROOT, demo_run, tiny_log

from armctl.cli.export_cmd import export_logs


def _blocks() -> list[str]:
    text = (ROOT / "docs" / "analysis.md").read_text()
    section = text.split("## Your own analysis in Python", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"```python\n(.*?)```", section, re.S)


def test_the_recipes_run(tmp_path, monkeypatch, capsys) -> None:
    blocks = _blocks()
    assert len(blocks) == 4
    (tmp_path / "runs").mkdir()
    log = demo_run(tmp_path / "runs" / "demo.mcap")
    export_logs([log], tmp_path / "exported", "parquet", force=False)
    src = tmp_path / "src"
    src.mkdir()
    logs = [
        tiny_log(src / "a.mcap", protocol="s-motion", n=30),
        tiny_log(src / "b.mcap", protocol="identification", n=20),
        tiny_log(src / "c.mcap", protocol="s-motion", n=25),
    ]
    export_logs(logs, tmp_path / "lab", "parquet", force=False, folder=True)
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("PATH", f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}")
    ns: dict = {}
    exec(blocks[0], ns)
    assert len(ns["cols"]["t_s"]) > 0 and ns["cols"]["s1c1_kpa"]
    exec(blocks[1], ns)
    assert [(r, n) for r, n, _ in ns["per_run"]] == [("a", 30), ("c", 25)]
    assert ns["per_run"][0][2] == max(float(i) / 4 for i in range(30))
    exec(blocks[2], ns)
    joined = ns["joined"]
    trials = ns["report"]["trials"]
    assert len(joined) == len({(t["label"], t["error_mm"]) for t in trials}) > 0
    import numpy as np
    import pyarrow.parquet as pq

    pm = pq.read_table(tmp_path / "exported" / "pressure_measured.parquet")
    sample = np.asarray(pm["sample"])
    s1c1 = np.asarray(pm["s1c1_kpa"])
    for t in trials:  # one trial per label here: each row is that trial's samples
        row = next(j for j in joined if j[0] == t["label"] and j[1] == t["error_mm"])
        inside = (sample >= t["samples"][0]) & (sample <= t["samples"][1])
        assert row[2] == inside.sum() > 0
        assert abs(row[3] - s1c1[inside].mean()) < 1e-9
    exec(blocks[3], ns)  # polars, the same folder
    got = ns["per_run_pl"]
    assert got["run"].to_list() == ["a", "b", "c"]
    assert got["samples"].to_list() == [30, 20, 25]
    assert got["peak_s1c1_kpa"].to_list() == [
        max(float(i) / 4 for i in range(n)) for n in (30, 20, 25)
    ]
    capsys.readouterr()
