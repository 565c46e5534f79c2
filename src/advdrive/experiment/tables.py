"""The paper's Table 1 and Figure 2, rendered from test results and training logs with our figures
beside the paper's. Running the experiment is the sweep's (:mod:`advdrive.experiment.reproduce`).
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from advdrive.agents import AGENTS
from advdrive.agents.policies import methods
from advdrive.core import seeds
from advdrive.core.files import read_bytes_or_gz, save_figure_atomic
from advdrive.evaluate import crossed
from advdrive.evaluate.evaluation import EvaluationResult
from advdrive.evaluate.stats import OUTCOMES, format_mean, format_rate_bound, pooled
from advdrive.planners import PLANNERS

# Table 1 of the paper: collision %, success %, average speed (km/h)
PAPER_TABLE1: dict[str, tuple[float, float, float]] = {
    "ours-p1": (2.1, 85.0, 54.7), "ours-p3": (2.4, 81.3, 51.5), "primitive": (6.0, 70.1, 57.6),
    "human": (16.0, 79.2, 48.0), "p1": (14.2, 69.4, 55.2), "p2": (11.6, 69.6, 54.1), "p3": (9.9, 71.7, 58.0),
}
PLANNER_METHODS = tuple(sorted(PLANNERS))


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


def learner_tag(preset_name: str, hp: dict[str, Any]) -> str:
    """The preset's name, and a short hash of the --hp overrides on top of it: other overrides train in
    another folder rather than being refused by (or mixed into) the preset's runs."""
    if not hp:
        return preset_name
    digest = hashlib.sha256(json.dumps(hp, sort_keys=True).encode()).hexdigest()[:8]
    return f"{preset_name}+hp{digest}"


# ---- Table 1 -----------------------------------------------------------------------------
def human_row(path: str | Path | None) -> dict[str, Any] | None:
    """The human column, from recorded sessions (``advdrive play``) when there are any."""
    if path is None or not Path(path).exists():
        return None
    from advdrive.human import human_index_row

    return human_index_row(path)


def over_seeds_and_episodes(evaluations: list[dict[str, Any]]) -> dict[str, Any] | None:
    """Each figure of a method with several training seeds on the same test episodes, with its 95% interval over
    both (the two-way bootstrap, :func:`advdrive.evaluate.crossed.rate`): the seeds and the episodes are both
    samples, and pooling a method's 10 x 1,000 episodes as 10,000 independent ones leaves out the seeds' spread.
    None for one run, or runs on different episodes: the pooled interval over episodes is then the right one."""
    if len(evaluations) < 2:
        return None
    runs = []  # each run's episodes in env-seed order, whatever order it drove them in
    for e in evaluations:
        per = e["per_episode"]
        order = np.argsort(per["seed"], kind="stable")
        runs.append({k: np.asarray(per[k])[order] for k in ("seed", "outcome", "mean_speed_kmh")})
    if any(len(r["seed"]) != len(runs[0]["seed"]) or np.any(r["seed"] != runs[0]["seed"]) for r in runs):
        return None
    outcomes = np.array([r["outcome"] for r in runs])
    speeds = np.array([r["mean_speed_kmh"] for r in runs], dtype=float)
    found = {name: crossed.rate(outcomes == name) for name in OUTCOMES}
    found["speed"] = crossed.rate(speeds, scale=1.0)
    return {k: {"mean": v["mean"], "low": v["low"], "high": v["high"]} for k, v in found.items()}


def table1(evals: dict[str, list[EvaluationResult]], human: dict[str, Any] | None, budget: Budget) -> dict[str, Any]:
    rows = {}
    for m in (m for m in methods() if m in evals):
        dicts = [r.to_dict() for r in evals[m]]
        rows[m] = pooled(dicts)
        two_way = over_seeds_and_episodes(dicts)
        rows[m]["interval"] = "over episodes" if two_way is None else "over training seeds and episodes"
        for key, found in (two_way or {}).items():  # the figure stays pooled's (the same, as it was computed)
            rows[m][key].update(low=found["low"], high=found["high"])
    if human is not None:
        rows["human"] = human
    return {"budget": budget.name, "train_episodes": budget.train_episodes, "test_episodes": budget.test_episodes,
            "test_seed": seeds.TEST.base, "methods": {m: rows[m] for m in methods() if m in rows},
            "paper": {m: dict(zip(("collision", "success", "speed"), v, strict=True)) for m, v in PAPER_TABLE1.items()}}


def table1_markdown(table: dict[str, Any]) -> str:
    def cell(x: dict) -> str:  # a rate's bounds finely enough not to round onto 0 or 100 (the speed's are far)
        return f"{x['rate']:.1f} [{format_rate_bound(x['low'])}, {format_rate_bound(x['high'])}]"

    reads = table.get("test_reads", {})
    read_note = (f" The test split of each run has been read {min(reads.values())}-{max(reads.values())} time(s), "
                 "this table included (its test-reads.jsonl)." if reads else "")
    lines = [f"Table 1 ({table['budget']} budget: {table.get('seeds', 1)} training seed(s) per agent, "
             f"{table['train_episodes']:,} training episodes each, the same {table['test_episodes']:,} test episodes "
             f"for every method and seed (episode i from env seed {table['test_seed']:,} + i)). "
             "Ours: value [95% interval: over training seeds and test episodes (two-way bootstrap) for an agent with "
             f"several seeds, over test episodes for a planner or one run]; paper in parentheses.{read_note}", "",
             "| method | collision % | success % | avg. speed km/h | safety breaking % | timeout % "
             "| test episodes | chosen actions |",
             "|---|---|---|---|---|---|---:|---|"]
    for method in methods():
        paper = table["paper"].get(method, {"collision": "—", "success": "—", "speed": "—"})  # not in the paper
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
        lines += ["", "Over training seeds: mean [95% Student t interval over seeds] (IQM); one value per seed, "
                  "each over the same test episodes (paired).", "",
                  "| method | seeds | collision % | success % | safety breaking % | avg. speed km/h |",
                  "|---|---:|---|---|---|---|"]
        for method, row in seeded.items():
            stats = row["over_seeds"]
            cells = " | ".join(f"{format_mean(stats[k])} ({stats[k]['iqm']:.1f})"
                               for k in ("collision", "success", "safety", "speed"))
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
                        table["paper"].get(method, {}).get(metric, ""), row["episodes"]])
    return buf.getvalue()


# ---- Figure 2 ----------------------------------------------------------------------------
def figure2(curves: list[dict[str, Any]], path: Path, budget: Budget) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4), constrained_layout=True)
    draw_curves(axes, curves)
    fig.suptitle(f"Learning curves ({budget.name} budget; the paper's Figure 2)")
    save_figure_atomic(fig, path)


def draw_curves(axes, curves: list[dict[str, Any]]) -> None:
    """Figure 2's two panels on ``axes``: collision rate and mean reward per block of 50 training episodes,
    per agent, the mean over seeds (faint), its running mean over 10 blocks and the seeds' range."""
    styles = {"ours-p1": ("tab:blue", "-"), "primitive": ("tab:red", "-"), "ours-p3": ("tab:green", ":")}
    others = [a for a in AGENTS if a not in styles]  # agents added since: the next colours of the cycle
    styles.update({a: (f"C{4 + i}", "--") for i, a in enumerate(others)})
    for agent in ("ours-p1", "primitive", "ours-p3", *others):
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
        if ax.get_legend_handles_labels()[0]:  # no curve yet under one block of episodes
            ax.legend()


CURVE_FIELDS = ("agent", "seed", "block", "episodes", "collision_rate", "mean_reward", "planner_fraction")


def curves_csv(curves: list[dict[str, Any]]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(CURVE_FIELDS))
    w.writeheader()
    w.writerows(curves)
    return buf.getvalue()


def read_curves_csv(path: Path) -> list[dict[str, Any]]:
    """``figure2.csv`` back as the curve rows :func:`curves_csv` wrote; a clear error for another file."""
    rows = []
    try:
        with Path(path).open(encoding="utf-8", newline="") as f:
            for line, r in enumerate(csv.DictReader(f), start=2):
                row = {"agent": r["agent"], "seed": int(r["seed"]), "block": int(r["block"]),
                       "episodes": int(r["episodes"]), "collision_rate": float(r["collision_rate"]),
                       "mean_reward": float(r["mean_reward"]), "planner_fraction": float(r["planner_fraction"])}
                problem = _curve_row_problem(row)
                if problem:
                    raise ValueError(f"{path}, line {line}: {problem}")
                rows.append(row)
    except OSError as err:
        raise ValueError(f"{path}: cannot read it ({err.strerror})") from None
    except UnicodeDecodeError as err:
        raise ValueError(f"{path}: not a Figure 2 curve file (a byte that is not UTF-8 at {err.start})") from None
    except (KeyError, TypeError, ValueError, csv.Error) as err:
        message = str(err)
        raise ValueError(message if message.startswith(f"{path}, line") else
                         f"{path}: not a Figure 2 curve file ({err})") from None
    return rows


def _curve_row_problem(row: dict[str, Any]) -> str | None:
    """What is wrong with one row of ``figure2.csv``, or None: rates as stored, proportions in [0, 1]."""
    if not row["agent"]:
        return "no agent"
    if min(row["seed"], row["block"], row["episodes"]) < 0:
        return "a negative seed, block or episode count"
    if not np.isfinite(row["mean_reward"]):
        return f"mean_reward must be finite, got {row['mean_reward']}"
    for key in ("collision_rate", "planner_fraction"):
        if not (np.isfinite(row[key]) and 0.0 <= row[key] <= 1.0):
            return f"{key} must be a proportion in [0, 1], got {row[key]}"
    return None


def read_results_json(path: Path) -> Any:
    """A JSON file ``advdrive reproduce`` wrote (``table1.json``, ``evaluations.json``, or that file gzipped
    beside where it would be: ``evaluations.json.gz``); a clear error else."""
    try:
        return json.loads(read_bytes_or_gz(path).decode())
    except OSError as err:
        raise ValueError(f"{path}: cannot read it ({err.strerror}); give a folder `advdrive reproduce` wrote") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ValueError(f"{path}: not JSON ({err})") from None


def _refuse(path: Path, what: str) -> ValueError:
    return ValueError(f"{path}: {what}; give a folder `advdrive reproduce` wrote")


def read_table1(path: Path) -> dict[str, Any]:
    """``table1.json`` as :func:`read_results_json` reads it, checked for what ``claims`` and ``figures`` read
    of it (an object; ``seeds`` a count; ``preset``, ``code``, ``scenario``, ``learners`` and ``methods``
    objects where present); a clear error naming the file else."""
    table = read_results_json(path)
    if not isinstance(table, dict):
        raise _refuse(path, f"not a Table 1 file (a JSON {type(table).__name__}, not an object)")
    seeds_ = table.get("seeds")
    if seeds_ is not None and not (isinstance(seeds_, int) and not isinstance(seeds_, bool) and seeds_ >= 1):
        raise _refuse(path, f"'seeds' must be a count of training seeds (>= 1), got {seeds_!r}")
    for key in ("preset", "code", "scenario", "learners", "methods"):
        absent = table.get(key) is None and key in ("code", "scenario")  # older tables: no code, no scenario
        if key in table and not absent and not isinstance(table[key], dict):
            raise _refuse(path, f"{key!r} must be an object, got {table[key]!r:.40}")
    preset = table.get("preset") or {}
    if preset.get("hp") is not None and not isinstance(preset["hp"], dict):
        raise _refuse(path, f"'preset' 'hp' must be an object, got {preset['hp']!r:.40}")
    return table


def read_evaluations(path: Path) -> dict[str, list[dict[str, Any]]]:
    """``evaluations.json``: per method a non-empty list of evaluations, each with ``per_episode`` outcomes
    (one of OUTCOMES an episode) and, where recorded, the env seed of each episode (as many, whole numbers);
    a clear error naming the file, the method and the evaluation else."""
    from advdrive.evaluate.stats import OUTCOMES

    evaluations = read_results_json(path)
    if not isinstance(evaluations, dict) or not evaluations:
        raise _refuse(path, "not an evaluations file (an object of methods, each a list of evaluations)")
    for method, runs in evaluations.items():
        if not isinstance(runs, list) or not runs:
            raise _refuse(path, f"{method!r} must be a non-empty list of evaluations")
        for i, run in enumerate(runs):
            where = f"{method!r} evaluation {i}"
            per_episode = run.get("per_episode") if isinstance(run, dict) else None
            if not isinstance(per_episode, dict):
                raise _refuse(path, f"{where} has no 'per_episode' object")
            outcome = per_episode.get("outcome")
            if not isinstance(outcome, list) or not outcome:
                raise _refuse(path, f"{where}: 'per_episode' 'outcome' must be a non-empty list")
            bad = [o for o in outcome if not (isinstance(o, str) and o in OUTCOMES)]
            if bad:
                raise _refuse(path, f"{where}: an outcome must be one of {', '.join(OUTCOMES)}, got {bad[0]!r:.40}")
            episode_seeds = per_episode.get("seed")
            if episode_seeds is not None and (
                    not isinstance(episode_seeds, list) or len(episode_seeds) != len(outcome)
                    or any(not isinstance(s, int) or isinstance(s, bool) or s < 0 for s in episode_seeds)):
                raise _refuse(path, f"{where}: 'per_episode' 'seed' must be one whole env seed (>= 0) per "
                                    f"outcome ({len(outcome)})")
    return evaluations


# ---- rliable's views (advdrive.evaluate.stats): sample efficiency (the snapshots' selection scores),
# performance profiles
def selection_curves(selections: dict[str, list[dict[str, Any]]]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per agent, from each seed's ``selection.json``: the snapshots' training episodes and a
    ``(seeds, snapshots)`` array of their scores (success % - collision % on the selection episodes).
    Seeds are cut to the snapshots they all have."""
    out = {}
    for agent, summaries in selections.items():
        rows = [sorted(s["candidates"], key=lambda r: r["episodes"]) for s in summaries]
        n = min(len(r) for r in rows) if rows else 0
        if n:
            out[agent] = (np.array([r["episodes"] for r in rows[0][:n]]),
                          np.array([[r["score"] for r in seed_rows[:n]] for seed_rows in rows]))
    return out


def sample_efficiency_figure(curves: dict[str, tuple[np.ndarray, np.ndarray]], path: Path) -> None:
    """IQM over seeds of the snapshots' greedy score against training episodes, 95% stratified-bootstrap band."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from advdrive.evaluate.stats import sample_efficiency

    bands = sample_efficiency({agent: scores for agent, (_, scores) in curves.items()})
    fig, ax = plt.subplots(figsize=(6.5, 4), constrained_layout=True)
    for i, (agent, (episodes, scores)) in enumerate(curves.items()):
        b = bands[agent]
        ax.plot(episodes, b["iqm"], color=f"C{i}", lw=2, label=f"{agent} ({len(scores)} seeds)")
        ax.fill_between(episodes, b["low"], b["high"], color=f"C{i}", alpha=0.2, lw=0)
    ax.set(xlabel="training episodes", ylabel="success % - collision % (greedy, selection episodes)",
           title="Sample efficiency: IQM over seeds, 95% bootstrap band")
    ax.grid(alpha=0.3)
    ax.legend()
    save_figure_atomic(fig, path)


def performance_profile_figure(evals: dict[str, list[EvaluationResult]], path: Path) -> None:
    """Share of runs (training seeds; one per planner) whose test success and collision-free rates exceed
    each threshold, with 95% bootstrap bands over runs (rliable's performance profiles)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from advdrive.evaluate.stats import performance_profile

    taus = np.linspace(0, 100, 201)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), constrained_layout=True)
    for ax, (outcome, label, sign) in zip(axes, (("success", "success %", 1),
                                                 ("collision", "collision-free episodes %", -1)), strict=True):
        scores = {m: [100 * (r.rates[outcome].rate if sign > 0 else 1 - r.rates[outcome].rate) for r in rs]
                  for m, rs in evals.items()}
        profiles = performance_profile(scores, taus)
        for i, (method, prof) in enumerate(profiles.items()):
            ax.plot(taus, prof["share"], color=f"C{i}", lw=2, label=f"{method} ({len(scores[method])} runs)")
            ax.fill_between(taus, prof["low"], prof["high"], color=f"C{i}", alpha=0.15, lw=0)
        ax.set(xlabel=f"threshold τ ({label})", ylabel="share of runs above τ", title=f"Performance profile: {label}")
        ax.set_xlim(max(0.0, min(min(v) for v in scores.values()) - 5), 100)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    save_figure_atomic(fig, path)


def sample_efficiency_csv(curves: dict[str, tuple[np.ndarray, np.ndarray]]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["agent", "seed_index", "episodes", "score"])
    for agent, (episodes, scores) in curves.items():
        for i, row in enumerate(scores):
            w.writerows([agent, i, int(e), f"{v:.4f}"] for e, v in zip(episodes, row, strict=True))
    return buf.getvalue()
