"""Finished jobs carried from one machine to the next. A runs folder is scratch: its checkpoints hold
replay buffers (about 1 GB a learner), and a machine that is handed back takes it along. Its finished
jobs are small. :func:`keep` copies each finished job's result and the light files of its run (config,
selection, selected model, test-read ledger, the episode log gzipped) into a folder outside the repository
(runs are never committed), copied to the next machine; :func:`restore` puts them back, so the same
``reproduce`` or ``sweep`` command on a fresh machine skips those jobs and trains only the rest. A job still
training is not kept: it restarts from its beginning.

The run of job ``<id>`` is ``FOLDER/runs/<id>/``, in a sweep and in ``reproduce`` alike. Reproduce's layout
before, ``FOLDER/<agent>-seed<S>/`` (one probability per folder), is still read by :func:`keep`, and
:func:`restore` puts such a kept run back at ``FOLDER/runs/<id>/``, where ``reproduce`` reads it.
"""

from __future__ import annotations

import gzip
import re
import shutil
from pathlib import Path

from advdrive.agents import AGENTS
from advdrive.agents.checkpoint import SELECTED_FILE, SELECTION_FILE
from advdrive.core.files import write_file_atomic
from advdrive.core.ledger import LEDGER_FILE
from advdrive.experiment.runner import read_result_file

LIGHT_FILES = ("config.json", SELECTION_FILE, SELECTED_FILE, LEDGER_FILE)  # copied as they are
LOG_FILE = "episodes.csv"  # copied gzipped: the training log, a few hundred kB a run
OLD_RUN = re.compile(r"(?P<agent>.+)-seed(?P<seed>[0-9]+)")  # a reproduce run of the layout before: <agent>-seed<S>


def _finished_results(folder: Path) -> list[Path]:
    """Result files that parse: a job is finished exactly when its result does."""
    return [path for path in sorted((folder / "results").rglob("*.json")) if read_result_file(path) is not None]


def _run_of(folder: Path, job_id: str) -> Path | None:
    """The job's run folder in either layout (None for a planner, which trains nothing)."""
    method, _, seed = job_id.split("/")
    for run in (folder / "runs" / job_id, folder / f"{method}-{seed}"):
        if (run / "config.json").is_file():
            return run
    return None


def _copy(src: Path, dst: Path, *, compress: bool = False, decompress: bool = False) -> None:
    def write(tmp: Path) -> None:
        opener_in = gzip.open if decompress else open
        opener_out = gzip.open if compress else open
        with opener_in(src, "rb") as fin, opener_out(tmp, "wb") as fout:
            shutil.copyfileobj(fin, fout)
    write_file_atomic(dst, write)


def _sweep_folders(root: Path) -> list[Path]:
    """Every folder under ``root`` (itself included) that holds a ``results/`` of jobs."""
    return sorted({p.parent for p in root.rglob("results") if p.is_dir()})


def keep(runs: str | Path, archive: str | Path) -> list[str]:
    """Copy every finished job under ``runs`` (any sweep or reproduce folder below it) into ``archive``,
    mirroring its paths; returns the jobs newly kept, as ``<folder>/<id>``, and those kept before whose ledger
    has readings since (added to the kept ledger). Other files already kept are left."""
    runs, archive = Path(runs), Path(archive)
    if not runs.is_dir():
        raise ValueError(f"{runs} is not a folder of runs")
    kept = []
    for folder in _sweep_folders(runs):
        for result in _finished_results(folder):
            job_id = result.relative_to(folder / "results").with_suffix("").as_posix()
            target = archive / result.relative_to(runs)
            run = _run_of(folder, job_id)
            name = f"{folder.relative_to(runs).as_posix()}/{job_id}"
            if target.exists():  # kept before: only readings made since then are new
                kept_run = None if run is None else archive / run.relative_to(runs)
                later = kept_run is not None and _merge_ledger(run / LEDGER_FILE, kept_run / LEDGER_FILE)
                if later:
                    kept.append(f"{name} (its ledger: {later} later reading(s))")
                continue
            if run is not None:
                _keep_run(run, archive / run.relative_to(runs))
            _copy(result, target)  # last: a kept result means its run is kept whole
            kept.append(name)
    return kept


def _merge_ledger(src: Path, dst: Path) -> int:
    """Append to the ledger ``dst`` the lines of ``src`` it lacks, in ``src``'s order (a ledger only grows, so a
    run's later readings reach its kept copy and a restored run keeps the readings made after it was kept);
    returns how many. Whole lines only: a line cut short by a crash is not carried."""
    if not src.is_file():
        return 0
    have = dst.read_text().splitlines() if dst.is_file() else []
    known = set(have)
    new = [line for line in src.read_text().splitlines(keepends=True)
           if line.endswith("\n") and line.rstrip("\n") not in known]
    if new:
        text = "".join(f"{line}\n" for line in have) + "".join(new)
        write_file_atomic(dst, lambda tmp: tmp.write_text(text))
    return len(new)


def _keep_run(run: Path, target: Path) -> None:
    for name in LIGHT_FILES:
        if (run / name).is_file():
            _copy(run / name, target / name)
    if (run / LOG_FILE).is_file():
        _copy(run / LOG_FILE, target / f"{LOG_FILE}.gz", compress=True)


def _restored(archive: Path, rel: Path) -> Path:
    """Where the kept file ``rel`` goes back: a run kept in reproduce's layout before
    (``FOLDER/<agent>-seed<S>/``) to ``FOLDER/runs/<id>/``, the id of its kept result; the rest where it was."""
    for i, part in enumerate(rel.parts[:-1]):
        match = OLD_RUN.fullmatch(part)
        if match is None or match["agent"] not in AGENTS:
            continue
        folder = Path(*rel.parts[:i])
        found = sorted((archive / folder / "results" / match["agent"]).glob(f"p*/seed{int(match['seed'])}.json"))
        if len(found) == 1:  # one probability per folder in that layout
            job_id = found[0].relative_to(archive / folder / "results").with_suffix("")
            return folder / "runs" / job_id / Path(*rel.parts[i + 1:])
    return rel


def restore(archive: str | Path, runs: str | Path) -> int:
    """Put the kept files of ``archive`` back under ``runs``; returns how many files were written.
    A file already in ``runs`` is left: a run there is newer than anything kept, except that its test-read
    ledger gains the kept lines it lacks (a reading is never lost by carrying). Results go last, so an
    interrupted restore never marks a job finished whose run files are not back. A run kept in reproduce's
    layout before goes back in today's (:func:`_restored`)."""
    archive, runs = Path(archive), Path(runs)
    if not archive.is_dir():
        raise ValueError(f"{archive} is not a folder of kept runs")
    written = 0
    files = [p for p in archive.rglob("*") if p.is_file()]
    for src in sorted(files, key=lambda p: ("results" in p.relative_to(archive).parts, p)):  # results last
        rel = _restored(archive, src.relative_to(archive))
        unzip = src.name == f"{LOG_FILE}.gz"
        dst = runs / (rel.with_name(LOG_FILE) if unzip else rel)
        if not dst.exists():
            _copy(src, dst, decompress=unzip)
            written += 1
        elif src.name == LEDGER_FILE and _merge_ledger(src, dst):  # readings kept that the run there lacks
            written += 1
    return written
