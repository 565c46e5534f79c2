"""The ``advdrive`` command line."""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import tempfile
import time
from pathlib import Path

from .config import ScenarioConfig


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


def write_atomic(path: Path, text: str) -> None:
    """Write, then rename over the target: a crash never leaves half a file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    with os.fdopen(fd, "w") as f:
        f.write(text)
    os.replace(tmp, path)


def write_json_atomic(path: Path, data: dict) -> None:
    write_atomic(path, json.dumps(data, indent=2))


def cmd_simulate(args: argparse.Namespace) -> int:
    from .evaluation import SCRIPTED_POLICIES, format_table, run_episodes

    config = parse_overrides(args.set)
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


def policy_by_name(name: str, config: ScenarioConfig):
    """A batch policy (obs, infos, rng) -> actions for a scripted policy or a planner name."""
    from .evaluation import SCRIPTED_POLICIES
    from .planners import PLANNERS, make_planner

    if name in SCRIPTED_POLICIES:
        return SCRIPTED_POLICIES[name]
    if name in PLANNERS:
        planner = make_planner(name, config)
        return lambda obs, infos, rng: planner.batch(obs, infos)
    raise ValueError(f"unknown policy {name!r}; choose from {sorted(SCRIPTED_POLICIES) + sorted(PLANNERS)}")


def cmd_evaluate(args: argparse.Namespace) -> int:
    from .evaluation import format_table, run_episodes

    config = parse_overrides(args.set)
    names = [n.strip() for n in args.policy.split(",") if n.strip()]
    policies = {name: policy_by_name(name, config) for name in names}  # unknown names fail before any run
    results = [run_episodes(policy, args.episodes, seed=args.seed, num_envs=args.num_envs, config=config,
                            policy_name=name) for name, policy in policies.items()]
    print(format_table(results))
    print(f"\n{args.episodes} test episodes each, env seeds {args.seed}..{args.seed + results[0].num_envs - 1}")
    if args.out:
        data = results[0].to_dict() if len(results) == 1 else {r.policy: r.to_dict() for r in results}
        write_json_atomic(Path(args.out), data)
        write_atomic(Path(args.out).with_suffix(".md"), format_table(results) + "\n")
        print(f"wrote {args.out} and {Path(args.out).with_suffix('.md')}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    from .evaluation import SCRIPTED_POLICIES

    parser = argparse.ArgumentParser(prog="advdrive", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    sim = sub.add_parser("simulate", help="run episodes with a scripted policy and print outcome rates and speed")
    sim.add_argument("--policy", choices=sorted(SCRIPTED_POLICIES), default="random")
    sim.add_argument("--episodes", type=_positive_int, default=500)
    sim.add_argument("--seed", type=int, default=0)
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
    ev.add_argument("--seed", type=int, default=10_000, help="first env seed (test seeds, apart from training's)")
    ev.add_argument("--num-envs", type=_positive_int, default=64)
    ev.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a ScenarioConfig field")
    ev.add_argument("--out", help="write the results (rates, intervals, config, seeds, per-episode) as JSON")
    ev.set_defaults(func=cmd_evaluate)
    return parser


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text}")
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
