"""The paper's experiment end to end (``advdrive reproduce``), as a sweep: train the three agents, test
them and the planners on the same held-out episodes, then write Table 1 and Figure 2
(:mod:`advdrive.experiment.tables`).

Each (agent, seed) and each planner is a :class:`~advdrive.experiment.jobs.JobSpec`, run by the sweep's
runner on its backends (a local pool, or Ray). Every job tests on the test split's first episodes,
whatever its seed (paired episodes, :mod:`advdrive.core.seeds`). Its sweep folder is
``runs_dir/<budget>[-<preset>[+hp<hash>]]/``, laid out as any sweep's: runs in ``runs/<id>/``, results in
``results/<id>.json`` (``<id>`` is ``<agent>/p<prob>/seed<S>``): an interrupted reproduce resumes, a finished
one only redraws. Runs of the layout before (``<agent>-seed<S>/`` beside ``results/``) are moved into it first.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from advdrive.agents import AGENTS, learner_settings, parse_hp, preset, preset_agents, preset_scenario
from advdrive.core.config import ScenarioConfig
from advdrive.core.files import read_bytes_or_gz, write_text_atomic
from advdrive.core.ledger import test_reads
from advdrive.core.locks import LOCK_FILE, folder_lock
from advdrive.core.provenance import code_version
from advdrive.evaluate.evaluation import EvaluationResult
from advdrive.experiment.backends import Backend, LocalBackend
from advdrive.experiment.carry import OLD_RUN
from advdrive.experiment.groups import DEFAULT_GROUP_SIZE, seed_groups
from advdrive.experiment.jobs import JobSpec, group_key, make_specs
from advdrive.experiment.runner import read_result, result_path, run_path, run_sweep
from advdrive.experiment.tables import (
    PLANNER_METHODS,
    Budget,
    curves_csv,
    figure2,
    human_row,
    learner_tag,
    performance_profile_figure,
    sample_efficiency_csv,
    sample_efficiency_figure,
    selection_curves,
    table1,
    table1_csv,
    table1_markdown,
)

# What ``advdrive claims`` reads beside table1.json: table1.json, written last, names each by its SHA-256 (None:
# this run made none), so that a folder holding files of two runs is refused (:func:`check_one_run`)
CHECKED_INPUTS = ("evaluations.json", "figure2.csv", "sample_efficiency.csv")
# What a reproduce writes or what is made from its outputs, removed before it writes (an earlier run's would
# stay beside this one's): table1.json first, so that a folder whose writing stopped part way has none
STALE_OUTPUTS = ("table1.json", "claims.md", "claims.json", "sample_efficiency.csv", "sample_efficiency.png",
                 "against-*.md", "against-*.json")


def reproduce_folder(runs_dir: str | Path, budget: Budget, learner: str = "paper") -> Path:
    """The sweep folder of a reproduce: ``runs/<budget>`` for the paper's preset, ``runs/<budget>-<learner>``
    otherwise (``learner``: a preset's name, with ``+hp<hash>`` when --hp changed it: :func:`learner_tag`)."""
    return Path(runs_dir) / (budget.name if learner == "paper" else f"{budget.name}-{learner}")


def run_dir_of(runs_dir: str | Path, budget: Budget, agent: str, seed: int, learner: str = "paper",
               prob: float | None = None) -> Path:
    """The training run of ``agent`` seed ``seed``: the sweep's ``runs/<id>/`` in :func:`reproduce_folder`,
    e.g. ``runs/full/runs/ours-p1/p0.01/seed0`` (``prob``: the adversary probability, the scenario's default
    if None)."""
    prob = ScenarioConfig().adversary_lane_change_prob if prob is None else prob
    return run_path(reproduce_folder(runs_dir, budget, learner), JobSpec(agent, seed, float(prob), 1))


def migrate_runs(folder: Path, prob: float) -> list[tuple[Path, Path]]:
    """Move every run of the layout before (``FOLDER/<agent>-seed<S>/``) to the sweep's (``FOLDER/runs/<id>/``),
    at the probability its ``config.json`` was trained with (``prob`` where it has none); returns the moves.
    Where both layouts hold a run of one job, nothing is moved: that is refused, naming both. The caller holds
    the folder's lock."""
    moves = []
    for old in sorted(Path(folder).glob("*-seed*")):
        match = OLD_RUN.fullmatch(old.name)
        if not match or match["agent"] not in AGENTS or not old.is_dir():
            continue
        try:
            trained = float(json.loads((old / "config.json").read_text())["scenario"]["adversary_lane_change_prob"])
        except (OSError, ValueError, KeyError, TypeError):  # no config yet: the run had barely started
            trained = prob
        new = run_path(folder, JobSpec(match["agent"], int(match["seed"]), trained, 1))
        if new.exists():
            raise ValueError(f"{old} and {new} both hold the training run of {match['agent']} seed {match['seed']}: "
                             f"the first in reproduce's layout before, <agent>-seed<S>/, the second in today's, "
                             f"runs/<agent>/p<prob>/seed<S>/; keep one (remove or move the other away) and rerun")
        moves.append((old, new))
    for old, new in moves:
        new.parent.mkdir(parents=True, exist_ok=True)
        os.replace(old, new)
    return moves


# ``--hp`` of ``reproduce``: ``KEY=VALUE`` for every agent, ``AGENT:KEY=VALUE`` for one agent (the name callers know)
reproduce_hp = parse_hp


def reproduce_specs(budget: Budget, seeds: list[int], scenario: ScenarioConfig, preset_name: str,
                    hp: dict[str, Any] | None = None, *, split: str = "test", agents: Sequence[str] | None = None,
                    planners: Sequence[str] | None = None, probs: Sequence[float] | None = None) -> list[JobSpec]:
    """The agents' jobs for every seed (each agent's learner as :func:`~advdrive.agents.learner_settings`
    makes it from the preset and ``hp``, :func:`reproduce_hp`) and the planners' for one (they do not learn: every seed
    would give the same result), all on the same test episodes. ``advdrive confirm`` asks for its own ``split``
    (the confirmation split), ``agents``, ``planners`` (none: an empty list) and adversary ``probs``; by default
    every agent and planner at the scenario's probability, on the test split, as ``reproduce`` runs them."""
    common = dict(train_episodes=budget.train_episodes, test_episodes=budget.test_episodes, scenario=scenario,
                  split=split)
    probs = [scenario.adversary_lane_change_prob] if probs is None else list(probs)
    learners = [spec for agent in (AGENTS if agents is None else agents)
                for spec in make_specs([agent], seeds, probs, dqn=learner_settings(preset_name, hp or {}, agent=agent),
                                       **common)]
    planners = list(PLANNER_METHODS if planners is None else planners)
    return learners + (make_specs(planners, [0], probs, **common) if planners else [])


def reproduce(*, full: bool = False, seeds: list[int] | None = None, out_dir: str | Path = "results",
              runs_dir: str | Path = "runs", workers: int | None = None, budget: Budget | None = None,
              human_records: str | Path | None = None, scenario: ScenarioConfig | None = None,
              progress: bool = True, group_size: int = DEFAULT_GROUP_SIZE, preset_name: str = "paper",
              hp: dict[str, Any] | None = None, backend: Backend | None = None) -> dict[str, Any]:
    """Train the three agents (with the learner preset ``preset_name``, the DQNConfig overrides ``hp``
    on top), test them and P1-P3, write Table 1 and Figure 2 under ``out_dir``."""
    started = time.monotonic()
    budget = budget or Budget.named(full)
    seeds = seeds or [0]
    scenario = scenario or ScenarioConfig()
    out_dir = Path(out_dir)
    hp = dict(hp or {})
    specs = reproduce_specs(budget, seeds, scenario, preset_name, hp)
    learner = learner_tag(preset_name, hp)
    folder = reproduce_folder(runs_dir, budget, learner).resolve()
    if backend is None:
        n_jobs = len(seed_groups([group_key(s) for s in specs], group_size))
        backend = LocalBackend(workers or min(n_jobs, os.cpu_count() or 1))
    made = not out_dir.exists()
    try:
        with folder_lock(out_dir, "output folder"):  # one writer per output folder, for the whole reproduce
            with folder_lock(folder, "sweep folder"):  # the sweep's own lock: nobody runs while runs move
                migrate_runs(folder, scenario.adversary_lane_change_prob)
                report = run_sweep(specs, folder, backend, progress=progress, group_size=group_size)
            return _write_outputs(report, specs, folder, out_dir, budget, seeds, scenario, preset_name, hp,
                                  human_records, started)
    except BaseException:
        if made:  # refused or failed before any output: the folder its lock made goes too
            _remove_if_only_the_lock(out_dir)
        raise


def _remove_if_only_the_lock(folder: Path) -> None:
    try:
        if [p.name for p in folder.iterdir()] == [LOCK_FILE]:
            (folder / LOCK_FILE).unlink()
            folder.rmdir()
    except OSError:
        pass


def _write_outputs(report, specs: list[JobSpec], folder: Path, out_dir: Path, budget: Budget, seeds: list[int],
                   scenario: ScenarioConfig, preset_name: str, hp: dict[str, Any],
                   human_records: str | Path | None, started: float) -> dict[str, Any]:
    """Table 1, Figure 2 and the rest from the sweep's results; the caller holds ``out_dir``'s lock."""
    if report.failed:
        first = next(iter(report.failed.values()))
        if first.exception is not None:
            raise first.exception from RuntimeError(f"in the worker:\n{first.traceback}")
        raise RuntimeError(f"training or testing failed: {first.error}\n{first.traceback}")
    results = {spec.id: read_result(folder, spec) for spec in specs}
    evals: dict[str, list[EvaluationResult]] = {}
    for spec in sorted(specs, key=lambda s: s.seed):
        evals.setdefault(spec.method, []).append(EvaluationResult.from_dict(results[spec.id]["evaluation"]))
    evals = {m: evals[m] for m in [*AGENTS, *PLANNER_METHODS]}
    table = table1(evals, human_row(human_records), budget)
    table["seeds"] = len(seeds)
    table["preset"] = {"name": preset_name, "overrides": preset(preset_name), "scenario": preset_scenario(preset_name),
                       "hp": hp}
    if preset_agents(preset_name):  # a preset with settings of one agent only (the tables before had none)
        table["preset"]["agents"] = preset_agents(preset_name)
    table.update(_provenance(specs, scenario, folder, budget, results))
    table["wall_s"] = {"train_and_test": time.monotonic() - started}
    curves = [row for spec in sorted(specs, key=lambda s: (s.method, s.seed)) if spec.learns
              for row in results[spec.id]["curve"]]
    out_dir.mkdir(parents=True, exist_ok=True)
    remove_stale_outputs(out_dir)
    write_text_atomic(out_dir / "table1.md", table1_markdown(table))
    write_text_atomic(out_dir / "table1.csv", table1_csv(table))
    write_text_atomic(out_dir / "figure2.csv", curves_csv(curves))
    write_text_atomic(out_dir / "evaluations.json",  # every test episode, for checking the table
                      json.dumps({m: [r.to_dict() for r in rs] for m, rs in evals.items()}))
    figure2(curves, out_dir / "figure2.png", budget)
    _profile_figures(evals, specs, folder, out_dir, results)
    table["inputs"] = input_digests(out_dir)
    write_text_atomic(out_dir / "table1.json", json.dumps(table, indent=2))  # last: it names the files above
    table["wall_s"]["total"] = time.monotonic() - started
    return table


def remove_stale_outputs(out_dir: Path) -> None:
    """Remove :data:`STALE_OUTPUTS` from ``out_dir`` (those names only): what an earlier run wrote, or what was
    made from it, is not left beside this run's outputs."""
    for pattern in STALE_OUTPUTS:
        for path in sorted(out_dir.glob(pattern)):
            if path.is_file() or path.is_symlink():
                path.unlink()


def _sha256(path: Path) -> str | None:
    """The digest of the file as written (a committed copy gzipped to ``path.gz`` has the same one)."""
    try:
        return hashlib.sha256(read_bytes_or_gz(path)).hexdigest()
    except FileNotFoundError:
        return None


def input_digests(out_dir: Path) -> dict[str, str | None]:
    """The SHA-256 of each of :data:`CHECKED_INPUTS` in ``out_dir`` (None where there is none)."""
    return {name: _sha256(Path(out_dir) / name) for name in CHECKED_INPUTS}


def check_one_run(results_dir: str | Path, table: dict[str, Any]) -> None:
    """Refuse a reproduce output folder whose files are not all of one run: each of :data:`CHECKED_INPUTS`
    must be the very file its ``table1.json`` (``table``) names by digest, or absent where it names none. A
    table1.json written before digests (no ``inputs``) is not checked. For ``advdrive claims``."""
    inputs = table.get("inputs") if isinstance(table, dict) else None
    if inputs is None:
        return
    table_file = Path(results_dir) / "table1.json"
    if not isinstance(inputs, dict):
        raise ValueError(f"{table_file}: its inputs are garbled; rerun advdrive reproduce to write the folder again")
    for name in CHECKED_INPUTS:
        path = Path(results_dir) / name
        named, found = inputs.get(name), _sha256(path)
        if named != found:
            what = ("is not there" if found is None else "was not made with it" if named is None
                    else "is another run's (its SHA-256 differs)")
            raise ValueError(f"{path} {what}: {table_file} was made with {'no such file' if named is None else 'it'}"
                             f"; the folder holds outputs of more than one run (or a write stopped part way). "
                             f"Rerun advdrive reproduce with the same options to write the folder again")


def _selection_of(folder: Path, spec: JobSpec, result: dict[str, Any]) -> dict[str, Any] | None:
    """The run's checkpoint selection: from its job's result (none: None), else, for a result written before
    results carried it, from its ``selection.json`` (none there: None); a garbled one is named."""
    if "selection" in result:
        return result["selection"]
    path = run_path(folder, spec) / "selection.json"
    if not path.exists():
        return None
    try:
        summary = json.loads(path.read_text())
        ok = isinstance(summary, dict) and isinstance(summary["candidates"], list) and all(
            isinstance(row, dict) and isinstance(row["episodes"], int) and isinstance(row["score"], (int, float))
            for row in summary["candidates"])
    except (OSError, ValueError, KeyError, TypeError, RecursionError) as err:
        ok, detail = False, f" ({err})"
    else:
        detail = ""
    if not ok:
        raise ValueError(f"{path}: garbled{detail}; remove {result_path(folder, spec)} and rerun the same command: "
                         "the run's checkpoint selection is made again and its test episodes driven again")
    return summary


def _profile_figures(evals, specs: list[JobSpec], folder: Path, out_dir: Path,
                     results: dict[str, dict[str, Any]]) -> None:
    """The performance profile, and the sample-efficiency curve where the runs selected among snapshots."""
    selections: dict[str, list[dict[str, Any]]] = {}
    for spec in sorted((s for s in specs if s.learns), key=lambda s: (s.method, s.seed)):
        summary = _selection_of(folder, spec, results[spec.id])
        if summary is not None:
            selections.setdefault(spec.method, []).append(summary)
    performance_profile_figure(evals, out_dir / "performance_profile.png")
    curves = selection_curves(selections)
    if curves:
        write_text_atomic(out_dir / "sample_efficiency.csv", sample_efficiency_csv(curves))
        sample_efficiency_figure(curves, out_dir / "sample_efficiency.png")


def _test_read_count(folder: Path, spec: JobSpec, result: dict[str, Any]) -> int:
    """How often the run's test split has been read: its ledger where the run folder is here, else (Ray without
    shared storage, a run folder moved away) the count its job returned."""
    run = run_path(folder, spec)
    return len(test_reads(run)) if run.exists() or "test_reads" not in result else int(result["test_reads"])


def _provenance(specs: list[JobSpec], scenario: ScenarioConfig, folder: Path, budget: Budget,
                results: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """What the table was made from: the scenario, each agent's learner settings, the test episodes and
    how often each run's test split has been read (its ledger, this reading included), the code."""
    learners = {s.method: s.dqn_config().to_dict() for s in specs if s.learns and s.seed == min(x.seed for x in specs)}
    for settings in learners.values():
        settings.pop("seed")
    reads = {f"{s.method}-seed{s.seed}": _test_read_count(folder, s, results[s.id]) for s in specs if s.learns}
    return {"scenario": scenario.to_dict(), "learners": learners,
            "episodes": {"split": "test", "first_seed": specs[0].test_seed, "count": budget.test_episodes,
                         "paired": "episode i from env seed first_seed + i, for every method and training seed"},
            "test_reads": reads, "code": code_version()}

