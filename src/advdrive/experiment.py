"""The paper's experiment end to end (``advdrive reproduce``): train the agents, test them and the
planners on held-out seeds, and write Table 1 and Figure 2 with our figures beside the paper's.

Runs live in ``runs_dir/<budget>/<agent>-seed<S>/`` and resume when rerun, so an interrupted
reproduce picks up where it stopped and a finished one only re-evaluates.
"""

from __future__ import annotations

import csv
import io
import json
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .agents.dqn import AGENTS, DQNConfig, preset, preset_scenario
from .agents.groups import DEFAULT_GROUP_SIZE, check_concurrent_memory, seed_groups, train_group
from .config import ScenarioConfig
from .curves import learning_curves
from .evaluation import OUTCOMES, EvaluationResult, Rate, run_episodes
from .files import save_figure_atomic, write_text_atomic
from .policies import METHOD_ORDER, TEST_SEED, load_agent, planner_policy

# Table 1 of the paper: collision %, success %, average speed (km/h)
PAPER_TABLE1: dict[str, tuple[float, float, float]] = {
    "ours-p1": (2.1, 85.0, 54.7), "ours-p3": (2.4, 81.3, 51.5), "primitive": (6.0, 70.1, 57.6),
    "human": (16.0, 79.2, 48.0), "p1": (14.2, 69.4, 55.2), "p2": (11.6, 69.6, 54.1), "p3": (9.9, 71.7, 58.0),
}
PLANNER_METHODS = ("p1", "p2", "p3")


@dataclass(frozen=True)
class Budget:
    """How much to train and test. ``quick`` finishes in under 20 minutes on 2 cores and already
    separates the learning curves; ``full`` is the paper's protocol."""

    name: str
    train_episodes: int
    test_episodes: int

    @classmethod
    def named(cls, full: bool) -> Budget:
        return cls("full", 10_000, 1_000) if full else cls("quick", 3_000, 500)


def run_dir_of(runs_dir: Path, budget: Budget, agent: str, seed: int, preset_name: str = "paper") -> Path:
    """``runs/<budget>/<agent>-seed<S>`` for the paper's preset, ``runs/<budget>-<preset>/...`` otherwise."""
    folder = budget.name if preset_name == "paper" else f"{budget.name}-{preset_name}"
    return Path(runs_dir) / folder / f"{agent}-seed{seed}"


def train_and_test(agents: list[str], planners: list[str], budget: Budget, seeds: list[int], runs_dir: Path,
                   scenario: ScenarioConfig, workers: int, progress: bool = True,
                   group_size: int = DEFAULT_GROUP_SIZE,
                   preset_name: str = "paper") -> tuple[dict[tuple[str, int], Path],
                                                                  dict[str, list[EvaluationResult]]]:
    """Train every (agent, seed) and test it, and test every planner, as jobs of the sweep's local
    backend, ``workers`` processes at a time (one core each). The seeds of an agent train stacked in
    one job, at most ``group_size`` at a time (:mod:`advdrive.agents.groups`), and that job tests them
    too; training resumes finished work. A failed job does not stop the others; the first failure is
    raised once they have finished. Returns the run directories and one test result per seed."""
    from .sweep.backends import JobFailure, LocalBackend, TrainingProgress

    keys = [(a, s) for a in agents for s in seeds]
    run_dirs = {k: run_dir_of(runs_dir, budget, *k, preset_name) for k in keys}
    cfgs = {k: DQNConfig(**preset(preset_name), agent=k[0], seed=k[1], episodes=budget.train_episodes,
                         scenario=scenario) for k in keys}
    groups = seed_groups([a for a, _ in keys], group_size)
    if groups:
        check_concurrent_memory(cfgs[keys[0]], groups, workers)
    groups.sort(key=len, reverse=True)  # the longest jobs first: the pool then waits least at the end
    tasks = [{"agent": keys[g[0]][0], "cfgs": [cfgs[keys[i]].to_dict() for i in g],
              "run_dirs": [str(run_dirs[keys[i]]) for i in g]} for g in groups]
    tasks += [{"planner": p} for p in planners]
    common = {"episodes": budget.test_episodes, "scenario": scenario.to_dict()}
    bar = TrainingProgress(budget.train_episodes * len(keys), enabled=progress,
                           desc=f"training {len(keys)} runs in {len(groups)} job(s)")
    failures: list[JobFailure] = []
    tested: dict[int, list[dict]] = {}
    for index, outcome in LocalBackend(workers).run(_train_and_test_job, [({**t, **common},) for t in tasks],
                                                    on_progress=bar):
        if isinstance(outcome, JobFailure):
            failures.append(outcome)
        else:
            tested[index] = outcome
    bar.close()
    if failures:
        first = failures[0]
        if first.exception is not None:
            raise first.exception from RuntimeError(f"in the worker:\n{first.traceback}")
        raise RuntimeError(f"training or testing failed: {first.error}\n{first.traceback}")
    evals: dict[tuple[str, int], EvaluationResult] = {}
    for index, task in enumerate(tasks):
        names = [(task["agent"], c["seed"]) for c in task["cfgs"]] if "agent" in task else [(task["planner"], 0)]
        evals.update({name: EvaluationResult.from_dict(r) for name, r in zip(names, tested[index], strict=True)})
    by_method: dict[str, list[EvaluationResult]] = {}
    for (method, _), result in sorted(evals.items(), key=lambda kv: kv[0][1]):
        by_method.setdefault(method, []).append(result)
    return run_dirs, {m: by_method[m] for m in [*agents, *planners]}


def _train_and_test_job(task: dict[str, Any], report=None) -> list[dict[str, Any]]:
    """A backend job: train a seed group and test each of its runs, or test one planner. Every
    method meets the same test episodes (env seeds from TEST_SEED)."""
    scenario = ScenarioConfig.from_dict(task["scenario"])
    if "planner" in task:
        policies = [planner_policy(task["planner"], scenario)]
        method = task["planner"]
    else:
        train_group(task["cfgs"], task["run_dirs"], report)
        policies = [load_agent(d, expect_agent=task["agent"]) for d in task["run_dirs"]]
        method = task["agent"]
    episodes = task["episodes"]
    return [run_episodes(p, episodes, seed=TEST_SEED, num_envs=min(64, episodes), config=scenario,
                         policy_name=method, progress=False).to_dict() for p in policies]


# ---- Table 1 -----------------------------------------------------------------------------
def pooled(results: list[EvaluationResult]) -> dict[str, Any]:
    """One method's figures over all its test episodes (all seeds pooled) with 95% intervals."""
    outcomes = [o for r in results for o in r.per_episode["outcome"]]
    speeds = np.array([v for r in results for v in r.per_episode["mean_speed_kmh"]])
    n = len(outcomes)
    sem = speeds.std(ddof=1) / np.sqrt(n) if n > 1 else float("nan")
    row = {"episodes": n, "seeds": len(results)}
    for outcome in OUTCOMES:
        rate = Rate.of(outcomes.count(outcome), n)
        row[outcome] = {"rate": 100 * rate.rate, "low": 100 * rate.low, "high": 100 * rate.high}
    mean = float(speeds.mean())
    row["speed"] = {"rate": mean, "low": mean - 1.96 * sem, "high": mean + 1.96 * sem}
    shares = [r.chosen_actions for r in results if r.chosen_actions]
    if shares:
        row["chosen_actions"] = {k: float(np.mean([s[k] for s in shares])) for k in shares[0]}
    row["over_seeds"] = over_seeds(results)
    return row


def over_seeds(results: list[EvaluationResult]) -> dict[str, dict[str, Any]]:
    """Each metric per seed, with its mean and IQM over seeds and their bootstrap intervals (as the
    sweep reports them: the spread between training runs, which pooling episodes hides)."""
    from .sweep.stats import describe

    out = {o: describe([100 * r.rates[o].rate for r in results]) for o in OUTCOMES}
    out["speed"] = describe([r.mean_speed_kmh for r in results])
    return out


def table1(evals: dict[str, list[EvaluationResult]], human: dict[str, Any] | None, budget: Budget) -> dict[str, Any]:
    rows = {m: pooled(evals[m]) for m in METHOD_ORDER if m in evals}
    if human is not None:
        rows["human"] = human
    return {"budget": budget.name, "train_episodes": budget.train_episodes, "test_episodes": budget.test_episodes,
            "test_seed": TEST_SEED, "methods": {m: rows[m] for m in METHOD_ORDER if m in rows},
            "paper": {m: dict(zip(("collision", "success", "speed"), v, strict=True)) for m, v in PAPER_TABLE1.items()}}


def table1_markdown(table: dict[str, Any]) -> str:
    def cell(x: dict) -> str:
        return f"{x['rate']:.1f} [{x['low']:.1f}, {x['high']:.1f}]"

    lines = [f"Table 1 ({table['budget']} budget: {table.get('seeds', 1)} training seed(s) per agent, "
             f"{table['train_episodes']:,} training episodes each, "
             f"{table['test_episodes']:,} test episodes per method and seed, test seeds from {table['test_seed']}). "
             "Ours: value [95% interval] over all test episodes of all seeds; paper in parentheses.", "",
             "| method | collision % | success % | avg. speed km/h | safety breaking % | timeout % "
             "| test episodes | chosen actions |",
             "|---|---|---|---|---|---|---:|---|"]
    for method in METHOD_ORDER:
        paper = table["paper"][method]
        row = table["methods"].get(method)
        if row is None:
            lines.append(f"| {method} | — ({paper['collision']}) | — ({paper['success']}) | — ({paper['speed']}) "
                         "| — | — | 0 | no records |")
            continue
        shares = ", ".join(f"{k} {100 * v:.0f}%" for k, v in row.get("chosen_actions", {}).items())
        lines.append(f"| {method} | {cell(row['collision'])} ({paper['collision']}) "
                     f"| {cell(row['success'])} ({paper['success']}) | {cell(row['speed'])} ({paper['speed']}) "
                     f"| {cell(row['safety'])} | {cell(row['timeout'])} | {row['episodes']:,} | {shares} |")
    seeded = {m: r for m, r in table["methods"].items() if "over_seeds" in r and r["seeds"] > 1}
    if seeded:
        lines += ["", "Over training seeds: mean [95% bootstrap interval over seeds] (IQM); one value per seed, "
                  "each from its own test episodes.", "",
                  "| method | seeds | collision % | success % | safety breaking % | avg. speed km/h |",
                  "|---|---:|---|---|---|---|"]
        for method, row in seeded.items():
            stats = row["over_seeds"]
            cells = " | ".join(f"{stats[k]['mean']:.1f} [{stats[k]['mean_low']:.1f}, {stats[k]['mean_high']:.1f}] "
                               f"({stats[k]['iqm']:.1f})" for k in ("collision", "success", "safety", "speed"))
            lines.append(f"| {method} | {row['seeds']} | {cells} |")
    return "\n".join(lines) + "\n"


def table1_csv(table: dict[str, Any]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["method", "metric", "ours", "low95", "high95", "paper", "test_episodes"])
    for method, row in table["methods"].items():
        for metric in ("collision", "success", "speed", "safety", "timeout"):
            x = row[metric]
            w.writerow([method, metric, f"{x['rate']:.4f}", f"{x['low']:.4f}", f"{x['high']:.4f}",
                        table["paper"][method].get(metric, ""), row["episodes"]])
    return buf.getvalue()


# ---- Figure 2 ----------------------------------------------------------------------------
def figure2(curves: list[dict[str, Any]], path: Path, budget: Budget) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4), constrained_layout=True)
    styles = {"ours-p1": ("tab:blue", "-"), "primitive": ("tab:red", "-"), "ours-p3": ("tab:green", ":")}
    for agent in ("ours-p1", "primitive", "ours-p3"):
        mine = [c for c in curves if c["agent"] == agent]
        if not mine:
            continue
        blocks = sorted({c["block"] for c in mine})
        for ax, key in zip(axes, ("collision_rate", "mean_reward"), strict=False):
            per_block = [[c[key] for c in mine if c["block"] == b] for b in blocks]
            mean = np.array([np.mean(v) for v in per_block])
            colour, style = styles[agent]
            ax.plot(blocks, mean, style, color=colour, lw=0.8, alpha=0.35)  # raw: one point per 50 episodes
            k = min(10, len(mean))  # and a running mean over 10 blocks (500 episodes) to read the trend
            smooth = np.convolve(mean, np.ones(k) / k, mode="valid")
            ax.plot(blocks[k - 1:], smooth, style, color=colour, lw=2.0, label=f"{agent} (mean of 10 blocks)")
            if max(len(v) for v in per_block) > 1:
                ax.fill_between(blocks, [min(v) for v in per_block], [max(v) for v in per_block],
                                color=colour, alpha=0.15, lw=0)
    axes[0].set(xlabel="training episodes / 50", ylabel="collision rate in the past 50 episodes",
                title="Collision rate")
    axes[1].set(xlabel="training episodes / 50", ylabel="mean reward in the past 50 episodes", title="Reward")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend()
    fig.suptitle(f"Learning curves ({budget.name} budget; the paper's Figure 2)")
    save_figure_atomic(fig, path)


def curves_csv(curves: list[dict[str, Any]]) -> str:
    buf = io.StringIO()
    fields = ["agent", "seed", "block", "episodes", "collision_rate", "mean_reward", "planner_fraction"]
    w = csv.DictWriter(buf, fieldnames=fields)
    w.writeheader()
    w.writerows(curves)
    return buf.getvalue()


# ---- the whole job -----------------------------------------------------------------------
def reproduce(*, full: bool = False, seeds: list[int] | None = None, out_dir: str | Path = "results",
              runs_dir: str | Path = "runs", workers: int | None = None, budget: Budget | None = None,
              human_records: str | Path | None = None, scenario: ScenarioConfig | None = None,
              progress: bool = True, group_size: int = DEFAULT_GROUP_SIZE,
              preset_name: str = "paper") -> dict[str, Any]:
    """Train the three agents (with the learner preset ``preset_name``), test them and P1-P3, write
    Table 1 and Figure 2 under ``out_dir``."""
    started = time.monotonic()
    budget = budget or Budget.named(full)
    seeds = seeds or [0]
    scenario = scenario or ScenarioConfig()
    out_dir = Path(out_dir)
    n_jobs = len(seed_groups([a for a in AGENTS for _ in seeds], group_size)) + len(PLANNER_METHODS)
    workers = workers or min(n_jobs, os.cpu_count() or 1)
    run_dirs, evals = train_and_test(list(AGENTS), list(PLANNER_METHODS), budget, seeds, Path(runs_dir), scenario,
                                     workers, progress, group_size, preset_name)
    human = _human_row(human_records)
    table = table1(evals, human, budget)
    table["seeds"] = len(seeds)
    table["preset"] = {"name": preset_name, "overrides": preset(preset_name),
                       "scenario": preset_scenario(preset_name)}
    table["wall_s"] = {"train_and_test": time.monotonic() - started}
    curves = learning_curves(run_dirs)
    out_dir.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out_dir / "table1.md", table1_markdown(table))
    write_text_atomic(out_dir / "table1.csv", table1_csv(table))
    write_text_atomic(out_dir / "table1.json", json.dumps(table, indent=2))
    write_text_atomic(out_dir / "figure2.csv", curves_csv(curves))
    write_text_atomic(out_dir / "evaluations.json",  # every test episode, for checking the table
                      json.dumps({m: [r.to_dict() for r in rs] for m, rs in evals.items()}))
    figure2(curves, out_dir / "figure2.png", budget)
    table["wall_s"]["total"] = time.monotonic() - started
    return table


def _human_row(path: str | Path | None) -> dict[str, Any] | None:
    """The human column, from recorded sessions (``advdrive play``) when there are any."""
    if path is None or not Path(path).exists():
        return None
    from .human import human_index_row

    return human_index_row(path)
