"""The pre-registered confirmatory study: freeze a protocol, then confirm (``advdrive confirm PROTOCOL``).

A **protocol** (``protocols/<name>.json``, committed before the first run; docs/confirmation.md) fixes every choice
of the study in advance: the learners (``recipes``: a preset with ``hp`` and ``set`` on top), the adversary rates,
the training seeds and budget, the held-out episodes (the confirmation split, from its first seed), the agents and
planners, the claims and their comparisons, the tests, the multiplicity correction, alpha and the decision rule.
:func:`load_protocol` validates it (a :class:`ProtocolError` names the bad key and what is allowed) and
:func:`family` expands it into the ordered family of tests, each with a stable id.

:func:`confirm` refuses a protocol that is not committed as it is (:func:`committed_protocol`), then for each
**cell** (a recipe at one adversary rate) that has no ``OUT/<cell>/cell.json`` yet: trains the agents on the
protocol's seeds through the sweep's runner (:func:`advdrive.experiment.reproduce.reproduce_specs`; it resumes,
stacks seeds, runs on Ray), each job then reading its run's confirmation episodes once (the ledger line first,
:func:`advdrive.core.ledger.note_read_once`; a second reading is refused) and the planners on the same episodes; and
writes the cell's per-episode outcome matrices and training curves to ``cell.json``. A finished cell is never
trained or read again. Then :func:`analyse` runs every test of the family on the cells' files alone (claim 1 from
the training curves, Welch over seeds; claim 2 from the outcome matrices, the crossed bootstrap over seeds and
episodes), Holm's correction over the whole family and each test's verdict by the machine rule, written to
``OUT/confirmation.md`` and ``.json``. ``--analyse-only`` reruns only that, from the committed cells.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import re
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from advdrive.agents import parse_hp
from advdrive.core.files import save_figure_atomic, write_text_atomic
from advdrive.core.ledger import reads
from advdrive.core.locks import folder_lock
from advdrive.evaluate import crossed, stats
from advdrive.experiment.claims import training_collision
from advdrive.experiment.groups import DEFAULT_GROUP_SIZE, seed_groups
from advdrive.experiment.jobs import JobSpec, group_key
from advdrive.experiment.protocol import (  # noqa: F401 (also the names callers take from here)
    CELL_FILE,
    CURVE_BLOCK,
    MACHINE_RULE,
    NAME,
    OUTCOME_CODES,
    UNCOMMITTED,
    JobsFailed,
    Protocol,
    ProtocolError,
    Recipe,
    Test,
    cell_name,
    family,
    load_protocol,
    parse_protocol,
    rate_text,
)
from advdrive.experiment.reproduce import reproduce_specs
from advdrive.experiment.runner import read_result, run_path, run_sweep
from advdrive.experiment.tables import PAPER_TABLE1, Budget


# ---- the protocol as committed ------------------------------------------------------------------------
def _git(args: Sequence[str], cwd: Path) -> subprocess.CompletedProcess:
    try:
        return subprocess.run(["git", *args], cwd=cwd, capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.SubprocessError) as err:
        return subprocess.CompletedProcess(["git", *args], 128, "", str(err))


def committed_protocol(path: str | Path) -> dict[str, str]:
    """The protocol's path in its repository, the commit that holds it as it is and its sha256; refused
    (ValueError) unless git tracks it and it is as committed (``git ls-files --error-unmatch`` and ``git diff
    --quiet HEAD --``)."""
    path = Path(path).resolve()
    if not path.is_file():
        raise ValueError(f"protocol {path}: no such file")
    top = _git(["rev-parse", "--show-toplevel"], path.parent)
    if top.returncode != 0:
        raise ValueError(f"{path} is not committed as it is (it is not in a git repository): {UNCOMMITTED}")
    root = Path(top.stdout.strip()).resolve()
    rel = path.relative_to(root).as_posix()
    if _git(["ls-files", "--error-unmatch", "--", rel], root).returncode != 0:
        raise ValueError(f"{rel} is not committed as it is (git does not track it): {UNCOMMITTED}; commit it and "
                         f"rerun")
    if _git(["diff", "--quiet", "HEAD", "--", rel], root).returncode != 0:
        raise ValueError(f"{rel} is not committed as it is (it differs from the last commit): {UNCOMMITTED}; "
                         f"commit it (a new protocol, under a new name, if a run was made under the old one) and rerun")
    commit = _git(["log", "-1", "--format=%H", "--", rel], root).stdout.strip()
    return {"path": rel, "commit": commit, "sha256": hashlib.sha256(path.read_bytes()).hexdigest()}


# ---- running the cells -------------------------------------------------------------------------------
def default_runs(protocol: Protocol) -> Path:
    return Path("runs") / "confirm" / protocol.name


def default_out(protocol: Protocol) -> Path:
    return Path("results") / "confirm" / protocol.name


def cell_path(out: Path, recipe: str, rate: float) -> Path:
    return Path(out) / cell_name(recipe, rate) / CELL_FILE


def read_cell(out: Path, recipe: str, rate: float, record: dict[str, str]) -> dict[str, Any] | None:
    """A finished cell's file, or None where the cell has none; refused where it was made under another protocol."""
    path = cell_path(out, recipe, rate)
    if not path.is_file():
        return None
    try:
        cell = json.loads(path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ValueError(f"{path} does not parse ({err}): restore it from git; a cell is read once, never "
                         "remade") from None
    made = cell.get("protocol", {})
    if made.get("sha256") != record["sha256"]:
        raise ValueError(f"{path} was made under protocol {made.get('path')} sha256 {made.get('sha256')}, not "
                         f"{record['path']} sha256 {record['sha256']}: a protocol is not changed after its first run "
                         f"(a new protocol goes under a new name, and its cells to another --out)")
    return cell


def confirm(protocol_path: str | Path, *, runs: str | Path | None = None, out: str | Path | None = None,
            workers: int | None = None, ray: bool = False, address: str | None = None,
            group_size: int = DEFAULT_GROUP_SIZE, progress: bool = True, analyse_only: bool = False) -> dict[str, Any]:
    """The study: every unfinished cell trained and read once (unless ``analyse_only``), then the analysis
    written to ``out/confirmation.md`` and ``.json`` (returned)."""
    protocol = load_protocol(protocol_path)
    record = committed_protocol(protocol_path)
    out = Path(out) if out is not None else default_out(protocol)
    runs = Path(runs) if runs is not None else default_runs(protocol)
    cells = {}
    if analyse_only:
        missing = [cell_name(r.name, rate) for r, rate in protocol.cells()
                   if not cell_path(out, r.name, rate).is_file()]
        if missing:
            raise ValueError(f"--analyse-only: {out} holds no {CELL_FILE} of {', '.join(missing)}; run "
                             f"advdrive confirm {protocol_path} to make them")
    else:
        with folder_lock(runs, "confirmation runs folder"):
            for recipe in protocol.recipes:
                todo = [rate for rate in protocol.rates_of(recipe) if read_cell(out, recipe.name, rate, record) is None]
                if todo:
                    _run_cells(protocol, record, recipe, todo, runs, out, workers, ray, address, group_size, progress)
    for recipe, rate in protocol.cells():
        cells[cell_name(recipe.name, rate)] = read_cell(out, recipe.name, rate, record)
    found = analyse(protocol, record, cells)
    for name in cells:  # which cell files the analysis read
        found["cells"][name]["sha256"] = hashlib.sha256(cell_path(out, *_split_cell(protocol, name))
                                                        .read_bytes()).hexdigest()
    write_text_atomic(out / "confirmation.json", json.dumps(_json_safe(found), indent=2) + "\n")
    write_text_atomic(out / "confirmation.md", markdown(found))
    figure2(cells, out / FIGURE2)
    return found


FIGURE2 = "figure2.png"  # the training curves of every cell, beside confirmation.md


def _split_cell(protocol: Protocol, name: str) -> tuple[str, float]:
    return next((r.name, rate) for r, rate in protocol.cells() if cell_name(r.name, rate) == name)


def cell_specs(protocol: Protocol, recipe: Recipe, rates: Sequence[float]) -> list[JobSpec]:
    """The jobs of a recipe's cells at ``rates``: the agents on every training seed, the planners once, all
    tested on the protocol's confirmation episodes (the sweep's jobs: :func:`reproduce_specs`)."""
    budget = Budget(protocol.name, protocol.training_episodes, protocol.episodes)
    return reproduce_specs(budget, list(protocol.training_seeds), recipe.scenario(), recipe.preset,
                           parse_hp(list(recipe.hp)), split=protocol.split, agents=list(protocol.agents),
                           planners=list(protocol.planners), probs=list(rates))


def _run_cells(protocol, record, recipe, rates, runs, out, workers, ray, address, group_size, progress) -> None:
    from advdrive.experiment.backends import LocalBackend, make_backend

    specs = cell_specs(protocol, recipe, rates)
    folder = (Path(runs) / recipe.name).resolve()
    n_jobs = len(seed_groups([group_key(s) for s in specs], group_size))
    backend = make_backend(ray=True, address=address, workers=workers) if ray else \
        LocalBackend(workers or min(n_jobs, os.cpu_count() or 1))
    try:
        if progress:
            print(f"{recipe.name} at p = {', '.join(rate_text(r) for r in rates)}: {len(specs)} jobs "
                  f"({', '.join(protocol.agents)} x {len(protocol.training_seeds)} seeds, "
                  f"{', '.join(protocol.planners) or 'no planner'}) on {backend.describe()}; runs in {folder}",
                  file=sys.stderr)
        report = run_sweep(specs, folder, backend, progress=progress, group_size=group_size)
    finally:
        backend.close()
    failed = {s.adversary_prob for s in specs if s.id in report.failed}
    for rate in rates:
        if rate not in failed:
            _write_cell(protocol, record, recipe, rate, [s for s in specs if s.adversary_prob == rate], folder, out)
    if report.failed:
        lines = "\n".join(f"  {job}: {f.error}" for job, f in report.failed.items())
        raise JobsFailed(f"{len(report.failed)} job(s) of {recipe.name} failed (tracebacks in {folder}/failed/); "
                           f"rerun the same command to retry them:\n{lines}")


def _write_cell(protocol: Protocol, record: dict[str, str], recipe: Recipe, rate: float, specs: list[JobSpec],
                folder: Path, out: Path) -> None:
    """The cell's file: the protocol it was made under, and per agent and training seed the outcome of each
    confirmation episode (one letter each, :data:`OUTCOME_CODES`), its training curve and its ledger's
    confirmation lines; per planner its outcomes. Small enough to commit; no checkpoint."""
    results = {s.id: read_result(folder, s) for s in specs}
    missing = [i for i, r in results.items() if r is None]
    if missing:
        raise RuntimeError(f"{folder} holds no result of {', '.join(missing)}")
    first = protocol.first_seed
    codes, wall = [], {}
    agents: dict[str, Any] = {a: {"learner": None, "runs": []} for a in protocol.agents}
    planners: dict[str, Any] = {}
    for spec in specs:
        result = results[spec.id]
        evaluation = result["evaluation"]
        per_episode = evaluation["per_episode"]
        if evaluation["seed"] != first or per_episode["seed"] != list(range(first, first + protocol.episodes)):
            raise RuntimeError(f"{spec.id}: its result is not of the protocol's episodes (from env seed {first:,})")
        outcomes = "".join(OUTCOME_CODES[o] for o in per_episode["outcome"])
        codes.append(evaluation.get("code"))
        wall[spec.id] = (result.get("run") or {}).get("wall_s")
        if spec.learns:
            entry = agents[spec.method]
            if entry["learner"] is None:
                learner = spec.dqn_config().to_dict()
                learner.pop("seed")
                entry["learner"] = learner
            entry["runs"].append({"seed": spec.seed, "outcomes": outcomes,
                                  "training_collision": [row["collision_rate"] for row in result["curve"]],
                                  "confirmation_reads": reads(run_path(folder, spec), protocol.split),
                                  "chosen_actions": evaluation.get("chosen_actions")})
        else:
            planners[spec.method] = {"outcomes": outcomes}
    for entry in agents.values():
        entry["runs"].sort(key=lambda r: r["seed"])
    cell = {"protocol": record, "name": protocol.name, "cell": cell_name(recipe.name, rate), "recipe": recipe.to_dict(),
            "adversary_rate": rate, "scenario": specs[0].scenario_config().to_dict(), "split": protocol.split,
            "first_seed": first, "episodes": protocol.episodes,
            "paired": "episode i from env seed first_seed + i, for every method and training seed",
            "training_seeds": list(protocol.training_seeds), "training_episodes": protocol.training_episodes,
            "curve_block": CURVE_BLOCK, "outcome_codes": OUTCOME_CODES, "agents": agents, "planners": planners,
            "code": [c for i, c in enumerate(codes) if c not in codes[:i]], "wall_s": wall}
    write_text_atomic(cell_path(out, recipe.name, rate), _dumps(cell))


_NUMBERS = re.compile(r"\[\s*(-?[0-9][-+0-9.eE]*(?:,\s*-?[0-9][-+0-9.eE]*)*)\s*\]")


def _dumps(data: dict[str, Any]) -> str:
    """Indented JSON with each list of numbers on one line (a training curve is 200 of them)."""
    return _NUMBERS.sub(lambda m: "[" + ", ".join(x.strip() for x in m[1].split(",")) + "]",
                        json.dumps(data, indent=1)) + "\n"


# ---- the analysis ----------------------------------------------------------------------------------
def _matrix(cell: dict[str, Any], method: str, outcome: str) -> np.ndarray:
    """Seeds x episodes 0/1 (an agent's) or the episodes' 0/1 (a planner's): did each episode end in ``outcome``."""
    code = cell["outcome_codes"][outcome]
    if method in cell["agents"]:
        return np.array([[c == code for c in run["outcomes"]] for run in cell["agents"][method]["runs"]], dtype=float)
    return np.array([c == code for c in cell["planners"][method]["outcomes"]], dtype=float)


def _training(cell: dict[str, Any], method: str, upto: int | None) -> list[float]:
    block = cell["curve_block"]
    return [float(training_collision([((b + 1) * block, c) for b, c in enumerate(run["training_collision"])], upto))
            for run in cell["agents"][method]["runs"]]


def run_test(test: Test, cell: dict[str, Any]) -> dict[str, Any]:
    """One test on its cell's file: the two sides, the difference with its 95% interval and the raw p-value."""
    if test.claim == 1:
        a, b = _training(cell, test.ours, test.upto), _training(cell, test.other, test.upto)
        found = stats.compare_over_seeds(a, b)
        sides = [stats.describe(v, stats.PERCENT) for v in (a, b)]
        sides = [{"mean": s["mean"], "low": s["mean_low"], "high": s["mean_high"], "seeds": s["n"],
                  "per_seed": s["per_seed"]} for s in sides]
        detail = {"n": found["n"], "p_permutation": found.get("p_permutation")}
    else:
        a, b = _matrix(cell, test.ours, test.outcome), _matrix(cell, test.other, test.outcome)
        found = crossed.compare_agents(a, b) if b.ndim == 2 else crossed.compare_to_planner(a, b)
        sides = [crossed.rate(a), crossed.rate(b)]
        detail = {k: found[k] for k in ("se", "df", "se_analytic", "n", "episodes", "resamples", "counts")}
    return {**test.to_dict(), "ours": sides[0], "other": sides[1], "difference": found["difference"],
            "interval": [found["low"], found["high"]], "test_name": found["test"], "p": found["p"], **detail}


def verdict(difference: float, p_adjusted: float, better: int, alpha: float) -> str:
    """The machine rule (:data:`MACHINE_RULE`)."""
    if not np.isfinite(p_adjusted) or p_adjusted >= alpha:
        return "not confirmed"
    return "confirmed" if difference * better > 0 else "reversed"


def analyse(protocol: Protocol, record: dict[str, str], cells: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """Every test of :func:`family` on the cells' files, Holm's adjusted p-values over the whole family and each
    test's verdict; the cells' files alone are read (no run folder)."""
    tests = family(protocol)
    rows = [run_test(t, cells[t.cell]) for t in tests]
    adjusted = stats.holm([r["p"] if r["p"] is not None else math.nan for r in rows])
    for row, test, p in zip(rows, tests, adjusted, strict=True):
        row["p_adjusted"] = float(p)
        row["verdict"] = verdict(row["difference"], float(p), test.better, protocol.alpha)
    counts = {v: sum(r["verdict"] == v for r in rows) for v in ("confirmed", "reversed", "not confirmed")}
    cells_made = {name: {"file": f"{name}/{CELL_FILE}", "code": cell.get("code"),
                         "read": sorted({e.get("when", "?") for a in cell["agents"].values() for run in a["runs"]
                                         for e in run.get("confirmation_reads") or []})}
                  for name, cell in cells.items()}
    return {"protocol": {**record, "name": protocol.name}, "description": protocol.description,
            "split": protocol.split, "first_seed": protocol.first_seed, "episodes": protocol.episodes,
            "training_seeds": list(protocol.training_seeds), "training_episodes": protocol.training_episodes,
            "family": len(rows), "correction": protocol.correction, "alpha": protocol.alpha,
            "decision_rule": protocol.decision_rule, "machine_rule": MACHINE_RULE, "verdicts": counts,
            "tests": rows, "table1": table1(cells), "cells": cells_made}


def decision_ms(cell: dict[str, Any]) -> int:
    """The cell's time between decisions, in ms (16 ms a simulator step); its agents share it."""
    learner = next(iter(cell["agents"].values()))["learner"] or {}
    return 16 * int(learner.get("decision_interval", 1))


def table1(cells: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
    """The paper's Table 1 for each cell: every method's collision and success % on the confirmation episodes
    with its two-way 95% interval (``crossed.rate``), and beside it the paper's figure where the cell is at the
    paper's adversary rate (0.01; the paper reports no other). Descriptive: the tests are the family's."""
    rows = []
    for name, cell in cells.items():
        paper_rate = cell["adversary_rate"] == 0.01
        for method in [*cell["agents"], *cell["planners"]]:
            paper = PAPER_TABLE1.get(method) if paper_rate else None
            rows.append({"cell": name, "adversary_rate": cell["adversary_rate"], "decision_ms": decision_ms(cell),
                         "method": method,
                         **{o: crossed.rate(_matrix(cell, method, o)) for o in ("collision", "success")},
                         "paper": None if paper is None else {"collision": paper[0], "success": paper[1]}})
    return rows


# ---- the report -------------------------------------------------------------------------------------
def _interval(d: dict[str, Any]) -> str:
    low, high = d.get("low"), d.get("high")
    if low is None or high is None or not (np.isfinite(low) and np.isfinite(high)):
        return f"{d['mean']:.1f}"
    return f"{d['mean']:.1f} [{stats.format_rate_bound(low)}, {stats.format_rate_bound(high)}]"


def _p(p: float | None) -> str:
    return f"{p:.2g}" if p is not None and np.isfinite(p) else "—"


def markdown(found: dict[str, Any]) -> str:
    pr = found["protocol"]
    lines = [f"# Confirmatory study `{pr['name']}`", "",
             f"Protocol `{pr['path']}`, sha256 `{pr['sha256']}`, committed in `{pr['commit']}`.", "",
             "| recipe | rate | claim | comparison | metric | ours [95%] | other [95%] | difference [95%] | test | p | "
             "adjusted p | verdict |", "|---|---:|---:|---|---|---|---|---|---|---:|---:|---|"]
    for r in found["tests"]:
        low, high = r["interval"]
        diff = f"{r['difference']:+.1f}" + (f" [{low:+.1f}, {high:+.1f}]" if low is not None and np.isfinite(low)
                                            and high is not None and np.isfinite(high) else "")
        test = "Welch" if r["test"] == "welch" else f"crossed bootstrap, t({r['df']:g})"
        lines.append(f"| {r['recipe']} | {rate_text(r['rate'])} | {r['claim']} | {r['comparison']} | {r['metric']} | "
                     f"{_interval(r['ours'])} | {_interval(r['other'])} | {diff} | {test} | {_p(r['p'])} | "
                     f"{_p(r['p_adjusted'])} | **{r['verdict']}** |")
    v = found["verdicts"]
    seeds = found["training_seeds"]
    correction = found["correction"].title()
    lines += ["", f"{found['family']} tests in the family: {v['confirmed']} confirmed, {v['reversed']} reversed, "
              f"{v['not confirmed']} not confirmed, at alpha = {found['alpha']:g} after {correction}'s correction "
              "over the whole family.", "",
              f"Each agent trained on {len(seeds)} seeds ({', '.join(map(str, seeds))}) for "
              f"{found['training_episodes']:,} episodes; every method drove the same {found['episodes']:,} "
              f"{found['split']} episodes (episode i from env seed {found['first_seed']:,} + i), each trained run "
              "reading them once. Claim 1 (the training measures): means over seeds [95% t interval], Welch's test "
              "over seeds (each seed trains on its own episodes). Claim 2 (the confirmation episodes): rates over "
              "seeds and episodes [95% crossed-bootstrap interval; a planner's over episodes], the difference by the "
              "two-way (pigeonhole) bootstrap over training seeds and shared episodes (docs/evaluation.md).", "",
              f"**Decision rule** (the protocol's): {found['decision_rule']}", "",
              f"**Machine rule**: {found['machine_rule']}.", "",
              "Cells (each read once, its outcome matrices in its file):", ""]
    for cell in found["cells"].values():
        read = ", ".join(cell["read"]) or "not recorded"
        lines.append(f"- `{cell['file']}` (sha256 `{cell.get('sha256', '?')[:16]}`): read {read}")
    return "\n".join([*lines, "", *table1_markdown(found["table1"])]).rstrip("\n") + "\n"


def table1_markdown(rows: list[dict[str, Any]]) -> list[str]:
    """The paper's Table 1 for each cell, beside the paper's own figures (where it has them), as markdown lines."""
    if not rows:
        return []
    lines = ["## Table 1, each cell beside the paper's", "",
             "Every method on the same confirmation episodes: the rate in % [95% interval over training seeds and "
             "episodes; a planner's over episodes]. The paper's Table 1 is at adversary rate 0.01 and 16 ms; it "
             "gives no interval, and no figure at rate 0. Descriptive: the verdicts are the family's above.", "",
             "| cell | adversary rate | decision | method | collision % | paper | success % | paper |",
             "|---|---:|---:|---|---|---:|---|---:|"]
    for r in rows:
        paper = r["paper"] or {}
        lines.append(f"| {r['cell']} | {rate_text(r['adversary_rate'])} | {r['decision_ms']} ms | {r['method']} | "
                     f"{_interval(r['collision'])} | {paper.get('collision', '—')} | {_interval(r['success'])} | "
                     f"{paper.get('success', '—')} |")
    return [*lines, "", "Every cell's training curves, the paper's Figure 2 (left): [figure2.png](figure2.png).", ""]


def figure2(cells: dict[str, dict[str, Any]], path: Path) -> None:
    """The paper's Figure 2 (left) for each cell: each agent's training collision % per block of 50 episodes (the
    paper's measure), the mean over training seeds with its 95% t band; a panel per cell."""
    from advdrive.experiment.report import method_colours, pyplot

    plt = pyplot()
    fig, axes = plt.subplots(1, len(cells), figsize=(4.2 * len(cells), 3.8), squeeze=False, sharey=True,
                             layout="constrained")
    for ax, (name, cell) in zip(axes[0], cells.items(), strict=True):
        colours = method_colours(list(cell["agents"]))
        block = cell["curve_block"]
        for agent, entry in cell["agents"].items():
            curves = 100.0 * np.array([run["training_collision"] for run in entry["runs"]], dtype=float)
            x = block * np.arange(1, curves.shape[1] + 1)
            bands = np.clip([stats.mean_interval(column) for column in curves.T], 0.0, 100.0)
            ax.plot(x, curves.mean(axis=0), ".-" if len(x) < 20 else "-", color=colours[agent], lw=1.2, label=agent)
            ax.fill_between(x, bands[:, 0], bands[:, 1], color=colours[agent], alpha=0.2, lw=0)
        ax.set(title=f"{name}: rate {rate_text(cell['adversary_rate'])}, {decision_ms(cell)} ms",
               xlabel="training episodes")
        ax.set_ylim(bottom=0.0)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    axes[0][0].set_ylabel(f"collision % per block of {block} training episodes")
    fig.suptitle("Training collisions (the paper's Figure 2, left): mean over training seeds, 95% t band",
                 fontsize=10, wrap=True)
    save_figure_atomic(fig, path)


def plan(protocol: Protocol) -> str:
    """The family and the work of a protocol, in words (``advdrive confirm PROTOCOL --plan``)."""
    tests = family(protocol)
    cells = protocol.cells()
    runs = len(cells) * len(protocol.agents) * len(protocol.training_seeds)
    lines = [f"protocol {protocol.name}: {len(protocol.recipes)} recipe(s) at {len(protocol.adversary_rates)} rate(s) "
             f"= {len(cells)} cell(s) ({', '.join(cell_name(r.name, rate) for r, rate in cells)}); "
             f"{runs} training runs of "
             f"{protocol.training_episodes:,} episodes, each reading {protocol.episodes:,} confirmation episodes once; "
             f"{len(tests)} tests, {protocol.correction} over all of them at alpha = {protocol.alpha:g}", ""]
    lines += [f"{t.id}  ({t.test}, {'lower' if t.better < 0 else 'higher'} is the claim)" for t in tests]
    return "\n".join(lines)


def _json_safe(obj: Any) -> Any:
    """NaN (no interval, no test) as JSON's null."""
    if isinstance(obj, float) and obj != obj:
        return None
    if isinstance(obj, dict):
        return {k: _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_safe(v) for v in obj]
    return obj
