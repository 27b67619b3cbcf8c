"""armctl.cli.collector: a fast-path command's start-up without collections, its objects
frozen once imported, the collector as it was for a caller that goes on."""

from __future__ import annotations

import gc

import pytest
from _export_helpers import tiny_log

from armctl.cli import collector


@pytest.fixture
def collecting():
    """The collector on and nothing frozen by the test, before and after it."""
    was, frozen = gc.isenabled(), gc.get_freeze_count()
    gc.enable()
    yield frozen
    collector.resume()
    if gc.get_freeze_count() > frozen:
        gc.unfreeze()
    if was:
        gc.enable()
    else:
        gc.disable()


def _gc_seen_by(monkeypatch, module, name: str) -> list[tuple[bool, int]]:
    """The collector's state (on, objects frozen) each time ``module.name`` is called."""
    seen: list[tuple[bool, int]] = []
    real = getattr(module, name)

    def spy(*a, **k):
        seen.append((gc.isenabled(), gc.get_freeze_count()))
        return real(*a, **k)

    monkeypatch.setattr(module, name, spy)
    return seen


def test_pause_then_settled_freezes_and_collects_again(collecting) -> None:
    collector.pause()
    assert not gc.isenabled()
    made = [{"n": i} for i in range(1000)]  # start-up's objects
    collector.settled()
    assert gc.isenabled() and gc.get_freeze_count() >= len(made)
    collector.resume()  # unfrozen, still collecting
    assert gc.isenabled() and gc.get_freeze_count() == collecting


def test_a_collector_the_caller_stopped_stays_stopped(collecting) -> None:
    gc.disable()
    collector.pause()
    collector.settled()  # not paused by us: nothing frozen, not turned on
    assert not gc.isenabled() and gc.get_freeze_count() == collecting
    collector.resume()
    assert not gc.isenabled()


def test_an_export_reads_with_start_up_frozen_and_main_restores_it(
    collecting, tmp_path, monkeypatch
) -> None:
    from armctl.cli.main import main
    from armctl.export import job

    log = tiny_log(tmp_path / "a.mcap")
    seen = _gc_seen_by(monkeypatch, job, "run_export")
    with pytest.raises(SystemExit) as done:
        main(["export", str(log), "-o", str(tmp_path / "out"), "--format", "csv", "--json"])
    assert done.value.code == 0
    assert seen and seen[0][0] and seen[0][1] > collecting  # collecting, start-up frozen
    assert gc.isenabled() and gc.get_freeze_count() == collecting  # as before main
    assert (tmp_path / "out" / "pressure_measured.csv").is_file()


def test_runs_lists_with_the_collector_on_and_main_restores_it(
    collecting, tmp_path, monkeypatch
) -> None:
    from armctl.cli import runs_cmd
    from armctl.cli.main import main

    tiny_log(tmp_path / "a.mcap")
    seen = _gc_seen_by(monkeypatch, runs_cmd, "list_runs")
    with pytest.raises(SystemExit) as done:
        main(["runs", str(tmp_path), "--json"])
    assert done.value.code == 0 and seen and seen[0][0] and seen[0][1] > collecting
    assert gc.isenabled() and gc.get_freeze_count() == collecting
