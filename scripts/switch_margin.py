"""H18 (issue 19): a margin on the agent's own switch right (advdrive.research.margin). Every run's selected
network drives the same episodes at each margin; per margin, collision, success and safety breaking over
seeds, and each margin against margin 0 paired over the shared episodes (per seed the difference, a t-test
over seeds; McNemar over all episode pairs beside it). The selection split by default: the margin is a
choice, made on the episodes that choose checkpoints; the validation split then reports the chosen one, and
the test split, asked for by name, gives its final row.

    .venv/bin/python scripts/switch_margin.py runs/headline-i1-p0/full-*/primitive-seed* --margins 0,1,2,4 \
        --split selection --episodes 200 --set adversary_lane_change_prob=0 --out results/margin/primitive.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from advdrive.evaluation import run_episodes_together
from advdrive.files import write_text_atomic
from advdrive.policies import agent_scenario, load_agent
from advdrive.research.margin import SwitchMarginAgent
from advdrive.research.variants import METRICS, add_run_arguments, hits
from advdrive.seeds import SPLITS
from advdrive.stats import PERCENT, compare_paired, describe, format_mean


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_run_arguments(parser, split_help="test only for a final table, with a margin chosen on the other two "
                                         "(the runs' test-reads.jsonl records the read)")
    parser.add_argument("--margins", default="0,1,2,4", help="comma-separated Q-units, 0 first (the plain greedy)")
    args = parser.parse_args()
    margins = [float(m) for m in args.margins.split(",")]
    if margins[0] != 0.0:
        raise SystemExit(f"--margins must start with 0 (the plain greedy policy the others are set against), "
                         f"got {args.margins}")
    agents = [load_agent(run) for run in args.runs]
    config = agent_scenario(agents[0].cfg.scenario, args.set, args.runs[0])
    policies = [SwitchMarginAgent.of(a, [m]) for a in agents for m in margins]  # block r * len(margins) + k
    seed = SPLITS[args.split].base
    results = run_episodes_together(policies, args.episodes, seed=seed, config=config, progress=False)
    by_margin = [[results[r * len(margins) + k] for r in range(len(agents))] for k in range(len(margins))]
    report = {"runs": args.runs, "split": args.split, "seed": seed, "episodes": args.episodes, "set": args.set,
              "margins": [_margin_row(m, rows, by_margin[0]) for m, rows in zip(margins, by_margin, strict=True)]}
    for row in report["margins"]:
        print(_line(row))
    write_text_atomic(Path(args.out), json.dumps(report, indent=1))


def _margin_row(margin: float, rows: list, plain: list) -> dict:
    out = {"margin": margin, "per_run": [{m: 100.0 * r.rates[m].rate for m in METRICS} for r in rows],
           "own_switch_share": describe([100.0 * (r.chosen_actions or {}).get("switch right", 0.0) for r in rows])}
    for m in METRICS:
        out[m] = describe([100.0 * r.rates[m].rate for r in rows], PERCENT)
        if margin:
            out[f"{m}_vs_0"] = compare_paired([hits(r, m) for r in rows], [hits(r, m) for r in plain])
    return out


def _line(row: dict) -> str:
    text = f"margin {row['margin']:g}: " + ", ".join(f"{m} {format_mean(row[m])}" for m in METRICS)
    text += f"; own switch right {row['own_switch_share']['mean']:.1f}% of decisions"
    for m in ("collision", "success"):
        if f"{m}_vs_0" in row:
            c = row[f"{m}_vs_0"]
            text += (f"; {m} against 0: {c['difference']:+.2f} [{c['low']:+.2f}, {c['high']:+.2f}], "
                     f"p = {c['p']:.2g} (McNemar {c['mcnemar']['p']:.2g})")
    return text


if __name__ == "__main__":
    main()
