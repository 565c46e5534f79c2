#!/usr/bin/env python3
"""The thirteenth round (H28): the relative-speed grid channel, judged by the rule written before the runs
(lab/notebook/single-step.md, "Thirteenth round").

    .venv/bin/python lab/scripts/relspeed.py runs/relspeed/base runs/relspeed/channel --out lab/results/relspeed

Reads each sweep's per-episode validation outcomes (results/<method>/p<rate>/seed<k>.json), builds each
agent's seeds x episodes outcome matrices, and compares with the two-way bootstrap over seeds and episodes
(advdrive.evaluate.crossed): the channel against no channel per agent, and each arm's agents against P3 on
the same episodes, Holm over the six agent-against-P3 tests of the channel arm. Writes summary.md, and
summary.json with every comparison and the outcome of every episode of every model.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
from advdrive_lab.arguments import ScriptParser

from advdrive.core.files import write_text_atomic
from advdrive.evaluate.crossed import compare_agents, compare_to_planner
from advdrive.evaluate.stats import holm

AGENTS = ("primitive", "ours-p1", "ours-p3")
MEASURES = ("collision", "success")


def outcomes(sweep: Path, method: str) -> tuple[list[list[str]], list[int]]:
    """Per seed, the outcome of each validation episode, in episode order; and the episodes' env seeds."""
    files = sorted((sweep / "results" / method).glob("p*/seed*.json"), key=lambda p: int(p.stem[4:]))
    if not files:
        raise ValueError(f"{sweep}: no results of {method} (is the sweep finished?)")
    rows, env_seeds = [], None
    for f in files:
        ev = json.loads(f.read_text())["evaluation"]
        if ev["split"] != "validation":
            raise ValueError(f"{f}: split {ev['split']!r}; this round reads validation episodes only")
        if env_seeds is None:
            env_seeds = ev["per_episode"]["seed"]
        elif ev["per_episode"]["seed"] != env_seeds:
            raise ValueError(f"{f}: other episodes than the first seed's (the comparison is paired)")
        rows.append(ev["per_episode"]["outcome"])
    return rows, env_seeds


def indicator(rows: list[list[str]], measure: str) -> np.ndarray:
    return np.array([[o == measure for o in row] for row in rows], dtype=float)


def main(argv: list[str] | None = None) -> int:
    parser = ScriptParser(description=__doc__.split("\n")[0])
    parser.add_argument("base", type=Path, help="the sweep without the channel")
    parser.add_argument("channel", type=Path, help="the sweep with --set grid_relative_speed_channel=true")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)
    try:
        arms = {arm: {m: outcomes(path, m) for m in (*AGENTS, "p3")}
                for arm, path in (("base", args.base), ("channel", args.channel))}
    except (ValueError, OSError, KeyError, json.JSONDecodeError) as e:
        print(f"relspeed.py: error: {e}", file=sys.stderr)
        return 2
    seeds0 = arms["base"]["p3"][1]
    if any(arms[a][m][1] != seeds0 for a in arms for m in arms[a]):
        print("relspeed.py: error: the arms ran other episodes", file=sys.stderr)
        return 2
    rows = []
    for agent in AGENTS:  # rule 1: the channel against no channel, per agent
        for measure in MEASURES:
            r = compare_agents(indicator(arms["channel"][agent][0], measure),
                               indicator(arms["base"][agent][0], measure))
            rows.append({"family": "channel vs none", "agent": agent, "measure": measure, **r})
    for arm in ("channel", "base"):  # rule 2: against P3 (Holm over the channel arm's six)
        for agent in AGENTS:
            for measure in MEASURES:
                r = compare_to_planner(indicator(arms[arm][agent][0], measure),
                                       indicator(arms[arm]["p3"][0], measure)[0])
                rows.append({"family": f"{arm} vs p3", "agent": agent, "measure": measure, **r})
    p3_rows = [r for r in rows if r["family"] == "channel vs p3"]
    for r, adj in zip(p3_rows, holm([r["p"] for r in p3_rows]), strict=True):
        r["p_holm"] = float(adj)

    def shown(family: str, agent: str, measure: str, sign: int, key: str = "p") -> bool:
        """The difference has the sign ``sign`` at p (or Holm p) < 0.05."""
        r = next(r for r in rows if (r["family"], r["agent"], r["measure"]) == (family, agent, measure))
        return sign * r["difference"] > 0 and r[key] < 0.05

    helps = {a: shown("channel vs none", a, "success", +1) and not shown("channel vs none", a, "collision", +1)
             for a in AGENTS}
    ahead = {a: shown("channel vs p3", a, "collision", -1, "p_holm")
             and shown("channel vs p3", a, "success", +1, "p_holm") for a in AGENTS}
    worse = [a for a in AGENTS if shown("channel vs none", a, "collision", +1)]
    take = sum(helps.values()) >= 2 and not worse
    seeds_, df = min(r["n"][0] for r in rows), int(min(r["df"] for r in rows))  # n: (agent's seeds, other's)
    lines = ["# Thirteenth round (H28): the relative-speed grid channel, tuned preset (128 ms), adversary rate 0.01",
             "", f"{seeds_} training seeds per agent and arm, {len(seeds0):,} validation episodes each (env seeds "
             f"{seeds0[0]:,}-{seeds0[-1]:,}, the same for every model and P3). Differences in percentage points "
             "[95% interval] and two-sided "
             "p-values from the two-way bootstrap over training seeds and episodes (advdrive.evaluate.crossed; "
             f"t with {df} df); Holm over the channel arm's six tests against P3. Made by lab/scripts/relspeed.py.", "",
             "| comparison | agent | measure | difference [95% interval] | p-value | Holm p-value |",
             "|---|---|---|---|---:|---:|"]
    for r in rows:
        holm_p = f"{r['p_holm']:.2g}" if "p_holm" in r else "—"
        lines.append(f"| {r['family']} | {r['agent']} | {r['measure']} % | {r['difference']:+.1f} "
                     f"[{r['low']:+.1f}, {r['high']:+.1f}] | {r['p']:.2g} | {holm_p} |")
    rates = {arm: {m: {meas: float(indicator(arms[arm][m][0], meas).mean() * 100) for meas in MEASURES}
                   for m in arms[arm]} for arm in arms}
    lines += ["", "Rates (mean over seeds and episodes, %):", "", "| arm | method | collision % | success % |",
              "|---|---|---:|---:|"]
    lines += [f"| {arm} | {m} | {v['collision']:.1f} | {v['success']:.1f} |"
              for arm in rates for m, v in rates[arm].items()]
    lines += ["", "## The rule, as written before the runs", "",
              "1. The channel helps: " + ", ".join(f"{a} {'yes' if helps[a] else 'no'}" for a in AGENTS) + ".",
              "2. A channel agent ahead of P3 on both (Holm p < 0.05): "
              + ", ".join(f"{a} {'yes' if ahead[a] else 'no'}" for a in AGENTS)
              + (" — it joins the confirmatory family." if any(ahead.values())
                 else " — none joins the confirmatory family."),
              f"3. The confirmatory recipes take the channel: {'yes' if take else 'no'}"
              + (f" (collisions rise for {', '.join(worse)})" if worse else "") + "."]
    args.out.mkdir(parents=True, exist_ok=True)
    write_text_atomic(args.out / "summary.md", "\n".join(lines) + "\n")
    write_text_atomic(args.out / "summary.json", json.dumps({
        "comparisons": rows, "rates": rates, "helps": helps, "ahead_of_p3": ahead, "recipes_take_channel": take,
        "episode_env_seeds": [seeds0[0], seeds0[-1]],
        "outcomes": {arm: {m: arms[arm][m][0] for m in arms[arm]} for arm in arms}}, separators=(",", ":")))
    print("\n".join(lines))
    print(f"wrote {args.out}/summary.md and summary.json")
    return 0


if __name__ == "__main__":
    sys.exit(main())
