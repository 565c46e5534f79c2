"""H20a (issue 19): a trained agent asked for its decision at other intervals than it was trained at. Each run's
selected network drives the same episodes at each interval (its grid carries no trace of the interval, so only
how often it is asked changes); per interval, collision, success and safety breaking over seeds, and each
interval against the one the runs were trained at, paired over the shared episodes (per seed the difference, a
t-test over seeds; McNemar over all the pairs beside it). The selection split by default.

    .venv/bin/python scripts/interval_transfer.py runs/learner19-10k/tuned/runs/primitive/p0/seed? \
        --intervals 8,4,2,1 --split selection --episodes 200 --out results/curriculum/primitive-transfer.json
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

from advdrive.agents import GreedyAgent
from advdrive.evaluation import run_episodes_together
from advdrive.files import write_text_atomic
from advdrive.policies import agent_scenario, load_agent
from advdrive.seeds import SPLITS
from advdrive.stats import PERCENT, compare_paired, describe, format_mean

METRICS = ("collision", "success", "safety")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", nargs="+", help="training runs of one agent and config, one per seed")
    parser.add_argument("--intervals", default="8,4,2,1", help="comma-separated simulator steps per decision")
    parser.add_argument("--split", default="selection", choices=("selection", "validation", "test"),
                        help="test only for a final table (the runs' test-reads.jsonl records the read)")
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--set", action="append", default=[])
    parser.add_argument("--against", metavar="RESULTS", action="append", default=[],
                        help="an `advdrive reproduce` output's evaluations.json, a sweep's results folder of one "
                             "agent and p (seedN.json) or this script's --out, on the same episodes: each interval "
                             "is also set against those runs of the same agent (of this script's: at the same "
                             "interval), paired over the episodes; RESULTS@POLICY: another policy of an "
                             "evaluations.json (a planner: @p3); may be given more than once")
    parser.add_argument("--out", required=True)
    args = parser.parse_args()
    intervals = [int(k) for k in args.intervals.split(",")]
    if any(k < 1 for k in intervals):
        raise SystemExit(f"--intervals must be simulator steps >= 1, got {args.intervals}")
    agents = [load_agent(run) for run in args.runs]
    trained = agents[0].cfg.decision_interval
    config = agent_scenario(agents[0].cfg.scenario, args.set, args.runs[0])
    seed = SPLITS[args.split].base
    by_interval = {}
    for k in sorted(set(intervals) | {trained}):  # one pass per interval: the env wrappers differ
        asked = [GreedyAgent(a.q_net, dataclasses.replace(a.cfg, decision_interval=k), run_dirs=a.run_dirs)
                 for a in agents]
        by_interval[k] = run_episodes_together(asked, args.episodes, seed=seed, config=config, progress=False)
    report = {"runs": args.runs, "trained_interval": trained, "split": args.split, "seed": seed,
              "episodes": args.episodes, "set": args.set,
              "intervals": [_row(k, by_interval[k], by_interval[trained], k == trained) for k in intervals]}
    for row, k in zip(report["intervals"], intervals, strict=True):
        row["against"] = []
        for given in args.against:
            path, _, policy = given.partition("@")
            other = _other_runs(Path(path), policy or agents[0].cfg.agent, seed, args.episodes, k)
            row["against"].append({"file": given, **{m: compare_paired([_hits(r, m) for r in by_interval[k]],
                                                                       [[o == m for o in x] for x in other])
                                                    for m in METRICS}})
    for row in report["intervals"]:
        print(_line(row))
    write_text_atomic(Path(args.out), json.dumps(report, indent=1))


def _other_runs(path: Path, agent: str, seed: int, episodes: int, interval: int) -> list[list[str]]:
    """Per seed, the outcomes of ``agent``'s runs in another output, checked to be the same episodes (from this
    script's own output: its row at ``interval``)."""
    saved = {} if path.is_dir() else json.loads(path.read_text())
    if "intervals" in saved:
        if saved["seed"] != seed or saved["episodes"] != episodes:
            raise SystemExit(f"{path} drove {saved['episodes']} episodes from env seed {saved['seed']}, not these "
                             f"({episodes} from {seed})")
        rows = [r for r in saved["intervals"] if r["interval"] == interval]
        if not rows or "outcomes" not in rows[0]["per_run"][0]:
            raise SystemExit(f"{path} has no per-episode outcomes at interval {interval}")
        return [run["outcomes"] for run in rows[0]["per_run"]]
    if path.is_dir():  # a sweep's results folder of one agent and p: seedN.json, each with its "evaluation"
        files = sorted(path.glob("seed*.json"), key=lambda f: int(f.stem[4:]))
        runs = [json.loads(f.read_text())["evaluation"] for f in files]
    else:
        runs = saved.get(agent)
    if not runs:
        raise SystemExit(f"{path} holds no results of {agent!r}")
    wrong = [r["seed"] for r in runs if r["seed"] != seed or r["episodes"] != episodes]
    if wrong:
        raise SystemExit(f"{path}: {agent}'s episodes are not these ({len(runs)} runs; they start at env seed "
                         f"{runs[0]['seed']}, {runs[0]['episodes']} each; these: {seed}, {episodes})")
    return [r["per_episode"]["outcome"] for r in runs]


def _hits(result, metric: str) -> list[bool]:
    return [o == metric for o in result.per_episode["outcome"]]


def _row(interval: int, rows: list, trained: list, is_trained: bool) -> dict:
    out = {"interval": interval, "per_run": [{**{m: 100.0 * r.rates[m].rate for m in METRICS},
                                              "outcomes": list(r.per_episode["outcome"])} for r in rows]}
    for m in METRICS:
        out[m] = describe([100.0 * r.rates[m].rate for r in rows], PERCENT)
        if not is_trained:
            out[f"{m}_vs_trained"] = compare_paired([_hits(r, m) for r in rows], [_hits(r, m) for r in trained])
    return out


def _line(row: dict) -> str:
    text = f"interval {row['interval']}: " + ", ".join(f"{m} {format_mean(row[m])}" for m in METRICS)
    for m in ("collision", "success"):
        if f"{m}_vs_trained" in row:
            c = row[f"{m}_vs_trained"]
            text += (f"; {m} against the trained interval: {c['difference']:+.2f} [{c['low']:+.2f}, "
                     f"{c['high']:+.2f}], p = {c['p']:.2g} (McNemar {c['mcnemar']['p']:.2g})")
    for other in row["against"]:
        for m in ("collision", "success"):
            c = other[m]
            text += (f"; {m} against {other['file']}: {c['difference']:+.2f} [{c['low']:+.2f}, "
                     f"{c['high']:+.2f}], p = {c['p']:.2g} (McNemar {c['mcnemar']['p']:.2g})")
    return text


if __name__ == "__main__":
    main()
