"""The paper's two claims, read from a ``reproduce`` output directory (issue 11, docs/results.md).

Claim 1 ("learns much faster"): each agent's training collision rate per block of 1,000 episodes (mean over
seeds), and per seed the mean training collision rate over all episodes (the area under its Figure 2 curve;
lower = learned sooner or better) with a 95% bootstrap interval over seeds. Claim 2: the test rates of each
agent against each planner, with the intervals over seeds (agents) and Wilson intervals (planners), and whether
they are apart.

    .venv/bin/python scripts/claims.py results/tuned [--out results/tuned/claims.md]
"""

from __future__ import annotations

import argparse
import csv
import json
from collections import defaultdict
from pathlib import Path

import numpy as np

from advdrive.files import write_text_atomic
from advdrive.stats import describe

AGENTS = ("ours-p1", "ours-p3", "primitive")
PLANNERS = ("p1", "p2", "p3")


def training_curves(path: Path) -> dict[str, dict[int, list[tuple[int, float]]]]:
    """agent -> seed -> [(episodes so far, collision rate of the block)]."""
    curves: dict = defaultdict(lambda: defaultdict(list))
    with path.open() as f:
        for row in csv.DictReader(f):
            curves[row["agent"]][int(row["seed"])].append((int(row["episodes"]), float(row["collision_rate"])))
    return curves


def claim1(curves) -> list[str]:
    lines = ["## Claim 1: training collision rate per 1,000 episodes (mean over seeds, %)", ""]
    agents = [a for a in AGENTS if a in curves]
    last = max(e for a in agents for s in curves[a].values() for e, _ in s)
    edges = list(range(0, last, 1000))
    lines += ["| agent | " + " | ".join(f"{e:,}-" for e in edges) + " | mean over training [95% CI over seeds] |",
              "|---|" + "---|" * len(edges) + "---|"]
    for agent in agents:
        cells = []
        for lo in edges:
            per_seed = [np.mean([c for e, c in s if lo < e <= lo + 1000]) for s in curves[agent].values()]
            cells.append(f"{100 * np.mean(per_seed):.1f}")
        area = describe([100 * np.mean([c for _, c in s]) for s in curves[agent].values()])
        lines.append(f"| {agent} | " + " | ".join(cells) +
                     f" | {area['mean']:.1f} [{area['mean_low']:.1f}, {area['mean_high']:.1f}] |")
    return lines


def _interval(row: dict, metric: str) -> tuple[float, float, float]:
    seeds = row.get("over_seeds")
    if seeds and seeds[metric]["n"] > 1:
        d = seeds[metric]
        return d["mean"], d["mean_low"], d["mean_high"]
    d = row[metric]
    return d["rate"], d["low"], d["high"]


def claim2(methods: dict) -> list[str]:
    lines = ["## Claim 2: test collision and success (%), agent against each method", "",
             "| agent | against | collision: agent vs other | apart? | success: agent vs other | apart? |",
             "|---|---|---|---|---|---|"]
    for agent in (a for a in ("ours-p1", "ours-p3") if a in methods):
        for other in (m for m in (*AGENTS, *PLANNERS) if m in methods and m != agent):
            cells = []
            for metric, better in (("collision", -1), ("success", 1)):
                a, b = _interval(methods[agent], metric), _interval(methods[other], metric)
                apart = a[1] > b[2] or a[2] < b[1]
                verdict = ("better" if (a[0] - b[0]) * better > 0 else "worse") if apart else "no"
                cells += [f"{a[0]:.1f} [{a[1]:.1f}, {a[2]:.1f}] vs {b[0]:.1f} [{b[1]:.1f}, {b[2]:.1f}]", verdict]
            lines.append(f"| {agent} | {other} | " + " | ".join(cells) + " |")
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("results")
    parser.add_argument("--out")
    args = parser.parse_args()
    results = Path(args.results)
    table = json.loads((results / "table1.json").read_text())
    lines = [f"# The paper's claims on `{results}` ({table.get('seeds', 1)} seeds, preset "
             f"{table.get('preset', {}).get('name', 'paper')}; made by scripts/claims.py)", "",
             *claim1(training_curves(results / "figure2.csv")), "",
             "Agents: mean over seeds [95% bootstrap over seeds]; planners: one run, Wilson interval. "
             "\"apart\": the intervals do not overlap.", "", *claim2(table["methods"])]
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out:
        write_text_atomic(Path(args.out), text)


if __name__ == "__main__":
    main()
