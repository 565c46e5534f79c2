"""Claim 1 on learner ablation arms: each seed's training collision rate over its first training episodes,
from its ``episodes.csv`` (docs/single-step.md, ninth round; ``scripts/early_training.py``). It trains and tests
nothing."""

from __future__ import annotations

import csv
from pathlib import Path


def early_rates(runs: Path, episodes: int) -> dict[tuple[str, str, str], list[float]]:
    """``(arm, agent, "p0")`` -> per seed (in seed order) the collision % of its first ``episodes`` episodes;
    seeds that have not trained that far are left out."""
    rates: dict[tuple[str, str, str], list[float]] = {}
    for log in sorted(runs.glob("*/runs/*/p*/seed*/episodes.csv"), key=lambda p: (str(p.parent.parent), _seed(p))):
        arm, agent, prob = log.parts[-6], log.parts[-4], log.parts[-3]
        with open(log, newline="") as f:  # by episode number: a row written again after a resume counts once
            outcome = {int(r["episode"]): r["outcome"] for r in csv.DictReader(f) if int(r["episode"]) < episodes}
        if len(outcome) == episodes:
            collided = list(outcome.values()).count("collision")
            rates.setdefault((arm, agent, prob), []).append(100.0 * collided / episodes)
    return rates


def _seed(log: Path) -> int:
    return int(log.parent.name.removeprefix("seed"))
