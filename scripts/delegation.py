"""Which learned agents hand their lane changes to the planner, and how often each group collides
(docs/single-step.md, seventh round): every ours-p1 / ours-p3 validation result under the runs folders given,
its share of greedy decisions that were its own switch right, and its collision rate; per decision interval
and adversary probability, the models that *delegate* (own switch under ``--under`` of their decisions)
against the rest, with a two-sided Mann-Whitney test.

    .venv/bin/python scripts/delegation.py runs/learner19 runs/learner19-10k --out results/learner19/delegation.md
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from scipy import stats

from advdrive.files import write_text_atomic


def models(folders: list[Path]) -> list[dict]:
    """One row per validation result of an agent with a planner option."""
    rows = []
    for folder in folders:
        for path in sorted(folder.glob("*/results/ours-p*/p*/seed*.json")):
            result = json.loads(path.read_text())
            if result["spec"].get("split") != "validation":
                continue
            evaluation = result["evaluation"]
            actions = evaluation["chosen_actions"]
            rows.append({"arm": path.relative_to(folder).parts[0], "runs": str(folder),
                         "agent": result["spec"]["method"], "p": result["spec"]["adversary_prob"],
                         "seed": result["spec"]["seed"],
                         "interval": evaluation["policy_settings"]["decision_interval"],
                         "own_switch": actions["switch right"],
                         "planner": sum(v for k, v in actions.items() if k.startswith("p")),
                         "collision": 100 * evaluation["rates"]["collision"]["rate"]})
    return rows


def groups_markdown(rows: list[dict], under: float) -> list[str]:
    lines = [f"| interval, p | delegating (own switch < {100 * under:g}% of decisions): collision % | the others | "
             "Mann-Whitney p |", "|---|---|---|---:|"]
    for interval, p in sorted({(r["interval"], r["p"]) for r in rows}):
        cell = [r for r in rows if (r["interval"], r["p"]) == (interval, p)]
        delegating = sorted(r["collision"] for r in cell if r["own_switch"] < under)
        others = sorted(r["collision"] for r in cell if r["own_switch"] >= under)
        test = (f"{stats.mannwhitneyu(delegating, others, alternative='two-sided').pvalue:.2g}"
                if delegating and others else "")
        lines.append(f"| {interval}, {p:g} | {_group(delegating)} | {_group(others)} | {test} |")
    return lines


def _group(values: list[float]) -> str:
    if not values:
        return "none"
    return f"{len(values)} models, mean {np.mean(values):.2f} ({min(values):.1f} to {max(values):.1f})"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--under", type=float, default=0.005, help="own-switch share below which a model delegates")
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    rows = models(args.runs)
    head = [f"# Delegation of lane changes ({len(rows)} validation models; `scripts/delegation.py`)", "",
            "Models of one training seed under different arms are not independent, so the p-values overstate.", "",
            *groups_markdown(rows, args.under)]
    lines = [*head, "",
             "| runs | arm | agent | p | seed | interval | own switch % | planner % | collision % |",
             "|---|---|---|---:|---:|---:|---:|---:|---:|",
             *[f"| {r['runs']} | {r['arm']} | {r['agent']} | {r['p']:g} | {r['seed']} | {r['interval']} | "
               f"{100 * r['own_switch']:.2f} | {100 * r['planner']:.1f} | {r['collision']:.1f} |" for r in rows]]
    text = "\n".join(lines) + "\n"
    if args.out:
        write_text_atomic(args.out, text)
    print("\n".join(head))


if __name__ == "__main__":
    main()
