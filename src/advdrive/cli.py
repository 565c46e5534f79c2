"""The ``advdrive`` command line."""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

from .config import ScenarioConfig
from .files import check_writable, write_text_atomic


def parse_overrides(pairs: list[str]) -> ScenarioConfig:
    """``["n_lanes=5", "show_ego_in_grid=false"]`` -> a validated ScenarioConfig."""
    types = {f.name: f.type for f in dataclasses.fields(ScenarioConfig)}
    values = {}
    for pair in pairs:
        key, sep, raw = pair.partition("=")
        if not sep:
            raise ValueError(f"--set takes KEY=VALUE, got {pair!r}")
        kind = types.get(key)
        if kind is None:  # let ScenarioConfig name the closest keys
            values[key] = raw
        elif kind in ("bool", bool):
            if raw.lower() not in ("true", "false", "1", "0"):
                raise ValueError(f"{key} takes true or false, got {raw!r}")
            values[key] = raw.lower() in ("true", "1")
        else:
            try:
                values[key] = int(raw) if kind in ("int", int) else float(raw)
            except ValueError:
                raise ValueError(f"{key} takes a number, got {raw!r}") from None
    return ScenarioConfig.from_dict(values)


def write_json_atomic(path: Path, data: dict) -> None:
    write_text_atomic(path, json.dumps(data, indent=2))


def cmd_simulate(args: argparse.Namespace) -> int:
    from .evaluation import SCRIPTED_POLICIES, format_table, run_episodes

    config = parse_overrides(args.set)
    if args.out:
        check_writable(args.out)
    started = time.perf_counter()
    result = run_episodes(SCRIPTED_POLICIES[args.policy], args.episodes, seed=args.seed,
                          num_envs=args.num_envs, config=config, policy_name=args.policy)
    seconds = time.perf_counter() - started
    steps = sum(result.per_episode["length"])
    print(format_table([result]))
    print(f"\n{result.episodes} episodes, {steps:,} counted steps in {seconds:.1f} s, seeds "
          f"{args.seed}..{args.seed + result.num_envs - 1}")
    if args.out:
        write_json_atomic(Path(args.out), result.to_dict())
        print(f"wrote {args.out}")
    return 0


def policy_by_name(name: str, config: ScenarioConfig, checkpoint: str | None = None):
    """A batch policy (obs, infos, rng) -> actions for a scripted policy, a planner or a trained agent."""
    from .agents import AGENTS
    from .evaluation import SCRIPTED_POLICIES
    from .planners import PLANNERS, make_planner

    if name in AGENTS:
        if checkpoint is None:
            raise ValueError(f"policy {name!r} is a trained agent: give its run directory with --checkpoint RUN_DIR")
        from .agents.policy import GreedyAgent

        agent = GreedyAgent.from_checkpoint(checkpoint, expect_agent=name)
        if agent.cfg.scenario != config:
            raise ValueError(f"{checkpoint} was trained on another scenario than the one asked for; "
                             "pass the same --set overrides as in training")
        return agent
    if name in SCRIPTED_POLICIES:
        return SCRIPTED_POLICIES[name]
    if name in PLANNERS:
        planner = make_planner(name, config)
        return lambda obs, infos, rng: planner.batch(obs, infos)
    raise ValueError(f"unknown policy {name!r}; choose from "
                     f"{sorted(SCRIPTED_POLICIES) + sorted(PLANNERS) + sorted(AGENTS)}")


def cmd_evaluate(args: argparse.Namespace) -> int:
    from .evaluation import format_table, run_episodes

    config = parse_overrides(args.set)
    if args.out and Path(args.out).suffix == ".md":
        raise ValueError(f"--out {args.out}: --out names the JSON results and the Markdown table goes beside it "
                         f"with .md, so this one file would be written twice; give --out a .json name")
    if args.out:
        check_writable(args.out)
        check_writable(Path(args.out).with_suffix(".md"))
    names = [n.strip() for n in args.policy.split(",") if n.strip()]
    if args.checkpoint and len(names) != 1:
        raise ValueError("--checkpoint goes with exactly one --policy (the agent it holds)")
    policies = {name: policy_by_name(name, config, args.checkpoint) for name in names}  # fail before any run
    results = [run_episodes(policy, args.episodes, seed=args.seed, num_envs=args.num_envs, config=config,
                            policy_name=name) for name, policy in policies.items()]
    print(format_table(results))
    print(f"\n{args.episodes} test episodes each, env seeds {args.seed}..{args.seed + results[0].num_envs - 1}")
    if args.out:
        data = results[0].to_dict() if len(results) == 1 else {r.policy: r.to_dict() for r in results}
        write_json_atomic(Path(args.out), data)
        write_text_atomic(Path(args.out).with_suffix(".md"), format_table(results) + "\n")
        print(f"wrote {args.out} and {Path(args.out).with_suffix('.md')}")
    return 0


def cmd_train(args: argparse.Namespace) -> int:
    from .agents import DQNConfig, train_seeds
    from .agents.dqn import seed_dirs

    seeds = args.seeds if args.seeds is not None else [args.seed]
    hp = parse_hp(args.hp)
    own = {"agent": "--agent", "episodes": "--episodes", "seed": "--seed or --seeds", "scenario": "--set"}
    for key in sorted(set(hp) & set(own)):
        raise ValueError(f"--hp {key}=...: give it with {own[key]}, not --hp")
    base = {"agent": args.agent, "episodes": args.episodes, "scenario": parse_overrides(args.set), **hp}
    cfgs = [DQNConfig.from_dict({**base, "seed": s}) for s in seeds]
    check_writable(args.out, directory=True)
    run_dirs = seed_dirs(args.out, seeds) if args.seeds is not None else [Path(args.out)]
    started = time.perf_counter()
    try:
        logs = train_seeds(cfgs, run_dirs)
    except KeyboardInterrupt as stop:
        print(f"\nadvdrive: {stop or 'interrupted'}", file=sys.stderr)
        return 130
    seconds = time.perf_counter() - started
    for seed, log, run_dir in zip(seeds, logs, run_dirs, strict=True):
        last = log[-50:]
        print(f"{args.agent} seed {seed}: {len(log)} episodes, {log[-1]['env_steps']:,} env steps; last 50 episodes: "
              f"collision {sum(r['outcome'] == 'collision' for r in last) / len(last):.0%}, "
              f"success {sum(r['outcome'] == 'success' for r in last) / len(last):.0%}; {run_dir}")
    where = f"{args.out}/seed<s>/" if args.seeds is not None else f"{args.out}/"
    print(f"wrote {where}episodes.csv and {where}checkpoint/ ({seconds:.0f} s this call)")
    return 0


def parse_seeds(text: str) -> list[int]:
    """``"0-4"`` -> [0, 1, 2, 3, 4]; ``"0,3,7"`` -> [0, 3, 7]; ranges and lists mix (``"0-2,5"``)."""
    seeds: list[int] = []
    for part in text.split(","):
        part = part.strip()
        low, dash, high = part.partition("-")
        try:
            values = list(range(int(low), int(high) + 1)) if dash else [int(part)]
        except ValueError:
            raise argparse.ArgumentTypeError(f"seeds are non-negative integers like 0-4 or 0,3,7, got {text!r}") \
                from None
        if dash and int(high) < int(low):
            raise argparse.ArgumentTypeError(f"seed range {part!r} is reversed; write {high}-{low}")
        seeds += values
    if not seeds:
        raise argparse.ArgumentTypeError("the seed list is empty")
    duplicated = sorted({s for s in seeds if seeds.count(s) > 1})
    if duplicated:
        raise argparse.ArgumentTypeError(f"seed(s) {duplicated} appear more than once in {text!r}")
    return seeds


def parse_hp(pairs: list[str]) -> dict:
    """``["batch_size=64", "hidden_sizes=[64,64]"]`` -> DQNConfig overrides (JSON values, else text)."""
    out = {}
    for pair in pairs:
        key, sep, raw = pair.partition("=")
        if not sep:
            raise ValueError(f"--hp takes KEY=VALUE, got {pair!r}")
        try:
            out[key] = json.loads(raw)  # numbers, lists, true/false
        except json.JSONDecodeError:
            out[key] = raw
    return out


def cmd_reproduce(args: argparse.Namespace) -> int:
    from .experiment import reproduce

    out = args.out or ("results/full" if args.full else "results")
    check_writable(out, directory=True)
    check_writable(args.runs, directory=True, option="--runs")
    table = reproduce(full=args.full, seeds=list(range(args.seeds)), out_dir=out, runs_dir=args.runs,
                      workers=args.workers, human_records=args.human, scenario=parse_overrides(args.set),
                      group_size=args.group_size)
    from .experiment import table1_markdown

    print(table1_markdown(table))
    print(f"wrote {out}/table1.md (.csv, .json), {out}/figure2.png (.csv) in "
          f"{table['wall_s']['total'] / 60:.1f} min")
    return 0


def build_parser() -> argparse.ArgumentParser:
    from .evaluation import SCRIPTED_POLICIES

    parser = argparse.ArgumentParser(prog="advdrive", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    sim = sub.add_parser("simulate", help="run episodes with a scripted policy and print outcome rates and speed")
    sim.add_argument("--policy", choices=sorted(SCRIPTED_POLICIES), default="random")
    sim.add_argument("--episodes", type=_positive_int, default=500)
    sim.add_argument("--seed", type=_non_negative_int, default=0)
    sim.add_argument("--num-envs", type=_positive_int, default=64, help="envs stepped together (batched)")
    sim.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                     help="override a ScenarioConfig field, e.g. --set adversary_lane_change_prob=0")
    sim.add_argument("--out", help="also write the results as JSON here")
    sim.set_defaults(func=cmd_simulate)

    from .planners import PLANNERS

    ev = sub.add_parser("evaluate", help="test episodes of a policy or planner: outcome rates with 95%% intervals")
    ev.add_argument("--policy", required=True,
                    help=f"one or more, comma-separated, of {', '.join(sorted(SCRIPTED_POLICIES) + sorted(PLANNERS))}")
    ev.add_argument("--episodes", type=_positive_int, default=1000)
    ev.add_argument("--seed", type=_non_negative_int, default=10_000,
                    help="first env seed (test seeds, apart from training's)")
    ev.add_argument("--num-envs", type=_positive_int, default=64)
    ev.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a ScenarioConfig field")
    ev.add_argument("--out", help="write the results (rates, intervals, config, seeds, per-episode) as JSON")
    ev.add_argument("--checkpoint", metavar="RUN_DIR", help="the training run of an agent policy "
                    "(primitive, ours-p1, ours-p3): its directory or model.safetensors")
    ev.set_defaults(func=cmd_evaluate)

    from .agents import AGENTS
    from .agents.groups import DEFAULT_GROUP_SIZE

    tr = sub.add_parser("train", help="train a DQN agent (resumes when RUN_DIR holds a checkpoint)")
    tr.add_argument("--agent", required=True, choices=list(AGENTS))
    tr.add_argument("--episodes", type=_positive_int, default=10_000)
    which = tr.add_mutually_exclusive_group()
    which.add_argument("--seed", type=_non_negative_int, default=0, help="one seed, trained in RUN_DIR")
    which.add_argument("--seeds", type=parse_seeds, metavar="0-4|0,3,7",
                       help="several seeds stacked in one process, each in RUN_DIR/seed<s>/")
    tr.add_argument("--out", required=True, metavar="RUN_DIR")
    tr.add_argument("--hp", action="append", default=[], metavar="KEY=VALUE",
                    help="override a DQNConfig field, e.g. --hp batch_size=64 (see docs/agents.md)")
    tr.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a ScenarioConfig field")
    tr.set_defaults(func=cmd_train)

    rp = sub.add_parser("reproduce", help="the paper's experiment: train the agents, test them and the planners, "
                        "write Table 1 and Figure 2")
    rp.add_argument("--full", action="store_true",
                    help="the paper's protocol: 10,000 training episodes per agent, 1,000 test episodes per method")
    rp.add_argument("--seeds", type=_positive_int, default=1, help="training seeds per agent")
    rp.add_argument("--out", help="where Table 1 and Figure 2 go (default results/, with --full results/full/)")
    rp.add_argument("--runs", default="runs", help="where training runs live (resumed when rerun)")
    rp.add_argument("--workers", type=_positive_int, help="training processes at a time (default: the cores)")
    rp.add_argument("--group-size", type=_positive_int, default=DEFAULT_GROUP_SIZE,
                    help=f"seeds of an agent stacked in one process, at most (default {DEFAULT_GROUP_SIZE})")
    rp.add_argument("--human", default="results/human/sessions.jsonl", help="recorded human sessions, if any")
    rp.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a ScenarioConfig field")
    rp.set_defaults(func=cmd_reproduce)

    from .human.cli import register as register_human

    register_human(sub)
    from .media.cli import register as register_media

    register_media(sub)
    from .sweep.cli import register as register_sweep

    register_sweep(sub)
    return parser


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text}")
    return value


def _non_negative_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a non-negative integer, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be a non-negative integer, got {text}")
    return value


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except ValueError as e:
        print(f"advdrive: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
