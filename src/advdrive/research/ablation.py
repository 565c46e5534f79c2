"""The learner ablation's arms (docs/learning.md): each a set of learner options against the paper's
preset, run as a sweep on the **validation** seeds, and its summary over training seeds. The tuned
preset (:data:`advdrive.agents.PRESETS`) is the combination this ablation chose.
``scripts/learner_ablation.py`` runs the arms.
"""

from __future__ import annotations

import json
from pathlib import Path

from ..config import ScenarioConfig
from ..stats import PERCENT, compare_over_seeds, describe, format_mean

# arm -> DQNConfig overrides; "baseline" is the paper's preset
ARMS: dict[str, dict] = {
    "baseline": {},
    "interval4": {"decision_interval": 4},
    "interval8": {"decision_interval": 8},
    "double": {"double_dqn": True},
    "dueling": {"dueling": True},
    "n_step3": {"n_step": 3},
    "polyak": {"target_polyak": 0.005},
    "combo": {"decision_interval": 4, "double_dqn": True, "dueling": True, "n_step": 3},
    "interval8_nstep3": {"decision_interval": 8, "n_step": 3},
    "batch128": {"batch_size": 128},
    "train_freq1": {"train_frequency": 1},
    # optimisation, capacity and exploration (the other candidate causes)
    "lr3e-4": {"learning_rate": 3e-4},
    "wide": {"hidden_sizes": (256, 256, 256)},
    "epsilon_low": {"epsilon_start": 0.02, "epsilon_end": 0.005},
    # the discount: gamma is per decision, so interval 8 also stretches the horizon 8x in seconds;
    # these arms separate the two (0.99 ** (1 / 8) = 0.99874, 0.99 ** 8 = 0.92274)
    "gamma999": {"gamma": 0.999},
    "gamma9987": {"gamma": 0.99874},
    "interval8_gamma923": {"decision_interval": 8, "gamma": 0.92274},
    "interval8_nstep3_gamma999": {"decision_interval": 8, "n_step": 3, "gamma": 0.999},
    # the observation: a second grid channel with each vehicle's lateral direction (the ego's own
    # lane change is invisible in the speed grid for its first steps)
    # (buffer 500,000: the grid is twice as large; 3,000 episodes store under 500,000 transitions, so the
    # buffer never fills and behaves as the paper's 10^6, in half the memory the check reserves)
    "motion": {"buffer_size": 500_000, "scenario": {"grid_motion_channel": True}},
    "motion_nstep3": {"n_step": 3, "buffer_size": 500_000, "scenario": {"grid_motion_channel": True}},
    "motion_interval8_nstep3": {"decision_interval": 8, "n_step": 3, "scenario": {"grid_motion_channel": True}},
    # prioritised replay (Schaul et al.'s proportional variant, alpha 0.6, beta 0.4 -> 1)
    "per": {"prioritized_replay": True},
    "interval8_nstep3_per": {"decision_interval": 8, "n_step": 3, "prioritized_replay": True},
    # on top of the best combination so far (motion channel + interval 8 + 3-step returns)
    "motion_interval8_nstep3_select": {"decision_interval": 8, "n_step": 3, "snapshot_every": 250,
                                       "buffer_size": 500_000, "scenario": {"grid_motion_channel": True}},
    "motion_interval8_nstep3_per": {"decision_interval": 8, "n_step": 3, "prioritized_replay": True,
                                    "buffer_size": 500_000, "scenario": {"grid_motion_channel": True}},
    # checkpoint selection: a snapshot every 250 episodes, the best on the selection seeds is tested
    "select": {"snapshot_every": 250},
    # the lane-change duration: 20 and 40 simulator steps instead of 10 (ego and adversaries alike)
    "lateral20": {"scenario": {"lateral_speed_mps": 11.25}},
    "lateral40": {"scenario": {"lateral_speed_mps": 5.625}},
    # issue 19: one decision per simulator step (the paper's 16 ms) with the motion channel; returns over a
    # horizon that spans a lane change (10 steps) and action-gap-increasing targets (advantage learning)
    "motion_nstep8": {"n_step": 8, "buffer_size": 500_000, "scenario": {"grid_motion_channel": True}},
    "motion_nstep24_gamma999": {"n_step": 24, "gamma": 0.999, "buffer_size": 500_000,
                                "scenario": {"grid_motion_channel": True}},
    "motion_nstep3_al": {"n_step": 3, "advantage_alpha": 0.9, "buffer_size": 500_000,
                         "scenario": {"grid_motion_channel": True}},
    "motion_nstep8_al": {"n_step": 8, "advantage_alpha": 0.9, "buffer_size": 500_000,
                         "scenario": {"grid_motion_channel": True}},
}
DEFAULT_ARMS = "baseline,interval4,interval8,double,dueling,n_step3,polyak,combo"
METRICS = ("collision", "success", "safety", "timeout")


def arm_options(arm: str) -> dict:
    """make_specs' ``dqn`` overrides and ``scenario`` of an arm (observation options live in the scenario)."""
    hp = dict(ARMS[arm])
    return {"dqn": hp, "scenario": ScenarioConfig(**hp.pop("scenario", {}))}


def summarise(runs: Path, arms: list[str]) -> dict:
    """Every finished job of every arm so far (all probabilities run, whichever call ran them)."""
    rows = []
    for arm in arms:
        by_cell: dict = {}
        for path in sorted((runs / arm / "results").rglob("*.json")):
            result = json.loads(path.read_text())
            spec = result["spec"]
            if spec.get("split") != "validation":
                continue
            by_cell.setdefault((spec["method"], spec["adversary_prob"]), []).append(result)
        interval = ARMS[arm].get("decision_interval", 1)
        for (method, prob), results in sorted(by_cell.items()):
            ev = [r["evaluation"] for r in results]
            row = {"arm": arm, "hp": ARMS[arm], "method": method, "adversary_prob": prob, "seeds": len(ev),
                   "train_episodes": results[0]["spec"]["train_episodes"]}
            for metric in METRICS:
                row[metric] = describe([100 * e["rates"][metric]["rate"] for e in ev], PERCENT)
            row["decisions_per_episode"] = describe([e["mean_length_steps"] / interval for e in ev])
            rows.append(row)
    return with_comparisons({"split": "validation", "rows": rows})


def restate(summary: dict) -> dict:
    """A summary written with earlier statistics, restated from its per-seed values: every interval
    a Student t interval, every arm compared with the baseline (no training or evaluation rerun)."""
    rows = []
    for row in summary["rows"]:
        row = {k: v for k, v in row.items() if k != "vs_baseline"}
        for metric in METRICS:
            row[metric] = describe(row[metric]["per_seed"], PERCENT)
        row["decisions_per_episode"] = describe(row["decisions_per_episode"]["per_seed"])
        rows.append(row)
    return with_comparisons({**summary, "rows": rows})


def with_comparisons(summary: dict) -> dict:
    """Each arm's collision and success against the baseline arm of the same method and probability
    (and the same training budget): the difference, its Welch interval and p-value over seeds."""
    baseline = {(r["method"], r["adversary_prob"], r["train_episodes"]): r for r in summary["rows"]
                if r["arm"] == "baseline"}
    for row in summary["rows"]:
        base = baseline.get((row["method"], row["adversary_prob"], row["train_episodes"]))
        if base is None or row["arm"] == "baseline":
            continue
        row["vs_baseline"] = {m: compare_over_seeds(row[m]["per_seed"], base[m]["per_seed"])
                              for m in ("collision", "success")}
    return summary


def markdown(summary: dict, episodes: int, test_episodes: int) -> str:
    lines = [f"# Learner ablation (validation seeds; {episodes:,} training episodes, {test_episodes} validation "
             "episodes per seed)", "",
             "Mean over training seeds [95% Student t interval over seeds]; against the baseline arm of the same agent "
             "and p: the difference [Welch 95% interval] and Welch's two-sided p over seeds. Made by "
             "`scripts/learner_ablation.py`; read in docs/learning.md.", "",
             "| arm | method | p | seeds | collision % | vs baseline | success % | vs baseline | safety breaking % "
             "| decisions / episode |",
             "|---|---|---:|---:|---|---|---|---|---|---:|"]
    for r in summary["rows"]:
        lines.append(f"| {r['arm']} | {r['method']} | {r['adversary_prob']:g} | {r['seeds']} | "
                     f"{format_mean(r['collision'])} | {_versus(r, 'collision')} | {format_mean(r['success'])} | "
                     f"{_versus(r, 'success')} | {format_mean(r['safety'])} | "
                     f"{r['decisions_per_episode']['mean']:.0f} |")
    return "\n".join(lines) + "\n"


def _versus(row: dict, metric: str) -> str:
    test = row.get("vs_baseline", {}).get(metric)
    if test is None or test["p"] != test["p"]:  # the baseline itself, or no spread to test
        return ""
    return f"{test['difference']:+.1f} [{test['low']:+.1f}, {test['high']:+.1f}], p = {test['p']:.2g}"
