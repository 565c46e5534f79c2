"""``scripts/carry_runs.py``: finished jobs are kept outside the repository (runs are never committed,
docs/development.md), so ``keep`` refuses a target inside it and writes nothing there."""

from __future__ import annotations

import runpy
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parent.parent / "scripts" / "carry_runs.py"
REPOSITORY = SCRIPT.parent.parent


def _run(monkeypatch, *argv):
    monkeypatch.setattr(sys, "argv", [str(SCRIPT), *argv])
    runpy.run_path(str(SCRIPT), run_name="__main__")


def _runs_with_a_finished_job(tmp_path: Path) -> Path:
    runs = tmp_path / "runs"
    (runs / "sweep" / "results" / "p3" / "p0").mkdir(parents=True)
    (runs / "sweep" / "results" / "p3" / "p0" / "seed0.json").write_text('{"id": "p3/p0/seed0"}')
    return runs


@pytest.mark.parametrize("target", ["results/carried/new-study", "lab/kept", "."])
def test_keep_refuses_a_target_inside_the_repository_and_writes_nothing(monkeypatch, tmp_path, capsys, target):
    runs = _runs_with_a_finished_job(tmp_path)
    inside = REPOSITORY / target
    existed = inside.exists()
    with pytest.raises(SystemExit) as stopped:
        _run(monkeypatch, "keep", str(runs), str(inside))
    assert stopped.value.code == 2
    err = capsys.readouterr().err
    assert "inside the repository" in err and str(inside) in err and "outside it" in err
    assert inside.exists() == existed  # nothing was created


def test_keep_refuses_a_relative_target_that_resolves_into_the_repository(monkeypatch, tmp_path, capsys):
    runs = _runs_with_a_finished_job(tmp_path)
    monkeypatch.chdir(REPOSITORY / "scripts")
    with pytest.raises(SystemExit):
        _run(monkeypatch, "keep", str(runs), "../results/carried/x")
    assert "inside the repository" in capsys.readouterr().err
    assert not (REPOSITORY / "results" / "carried" / "x").exists()


def test_keep_outside_the_repository_and_restore_work(monkeypatch, tmp_path, capsys):
    runs = _runs_with_a_finished_job(tmp_path)
    kept = tmp_path / "advdrive-carried" / "study"
    if kept.resolve().is_relative_to(REPOSITORY):
        pytest.skip(f"pytest's temporary folder {tmp_path} is inside the repository")
    _run(monkeypatch, "keep", str(runs), str(kept))
    assert "kept 1 finished job(s)" in capsys.readouterr().out
    assert (kept / "sweep" / "results" / "p3" / "p0" / "seed0.json").is_file()
    _run(monkeypatch, "restore", str(kept), str(tmp_path / "fresh"))  # restore reads from anywhere
    assert (tmp_path / "fresh" / "sweep" / "results" / "p3" / "p0" / "seed0.json").is_file()


def _sweep_with_a_trained_run(tmp_path: Path, ledger: list[str]) -> Path:
    runs = tmp_path / "runs"
    folder = runs / "sweep"
    (folder / "results" / "primitive" / "p0").mkdir(parents=True)
    (folder / "results" / "primitive" / "p0" / "seed0.json").write_text('{"id": "primitive/p0/seed0"}')
    run = folder / "runs" / "primitive" / "p0" / "seed0"
    run.mkdir(parents=True)
    (run / "config.json").write_text("{}")
    (run / "test-reads.jsonl").write_text("".join(f"{line}\n" for line in ledger))
    return runs


def test_keep_again_carries_the_readings_made_since_and_restore_keeps_them(tmp_path):
    """Issue 37, item 3: a run read 4 times, kept after the first, lost 3 of its readings on restore."""
    from advdrive.experiment.carry import keep, restore

    runs = _sweep_with_a_trained_run(tmp_path, ['{"read": 1}'])
    ledger = runs / "sweep" / "runs" / "primitive" / "p0" / "seed0" / "test-reads.jsonl"
    archive = tmp_path / "kept"
    assert keep(runs, archive) == ["sweep/primitive/p0/seed0"]
    with ledger.open("a") as f:
        f.write('{"read": 2}\n{"read": 3}\n{"read": 4}\n{"cut sh')  # three later readings; a line a crash cut
    assert keep(runs, archive) == ["sweep/primitive/p0/seed0 (its ledger: 3 later reading(s))"]
    kept_ledger = archive / "sweep" / "runs" / "primitive" / "p0" / "seed0" / "test-reads.jsonl"
    assert kept_ledger.read_text().splitlines() == [f'{{"read": {i}}}' for i in (1, 2, 3, 4)]
    assert keep(runs, archive) == []  # nothing new: nothing said, nothing written
    fresh = tmp_path / "fresh"
    restore(archive, fresh)
    restored = fresh / "sweep" / "runs" / "primitive" / "p0" / "seed0" / "test-reads.jsonl"
    assert restored.read_text().splitlines() == [f'{{"read": {i}}}' for i in (1, 2, 3, 4)]
    # a run already back there that lacks kept readings gains them; its own later ones stay
    restored.write_text('{"read": 1}\n{"read": 5}\n')
    restore(archive, fresh)
    assert restored.read_text().splitlines() == ['{"read": 1}', '{"read": 5}', '{"read": 2}', '{"read": 3}',
                                                 '{"read": 4}']
