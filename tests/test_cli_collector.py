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
    seen: list[tuple[bool, int]] = []
    run_export = job.run_export

    def spy(*a, **k):
        seen.append((gc.isenabled(), gc.get_freeze_count()))
        return run_export(*a, **k)

    monkeypatch.setattr(job, "run_export", spy)
    with pytest.raises(SystemExit) as done:
        main(["export", str(log), "-o", str(tmp_path / "out"), "--format", "csv", "--json"])
    assert done.value.code == 0
    assert seen and seen[0][0] and seen[0][1] > collecting  # collecting, start-up frozen
    assert gc.isenabled() and gc.get_freeze_count() == collecting  # as before main
    assert (tmp_path / "out" / "pressure_measured.csv").is_file()
