"""The ``advdrive`` command line."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from advdrive.core.arguments import (
    add_split,
    check_utf8,
    checkpoint_path,
    env_count,
    episode_seed,
    int_in,
    non_negative_int,
    positive_int,
    seed_count,
    seed_list,
)
from advdrive.core.config import ScenarioConfig
from advdrive.core.files import check_writable, write_text_atomic

RESUMING = ("train", "reproduce", "sweep", "confirm")  # the commands whose finished work a rerun resumes from


def write_json_atomic(path: Path, data: dict) -> None:
    write_text_atomic(path, json.dumps(data, indent=2))


def cmd_evaluate(args: argparse.Namespace) -> int:
    from advdrive.agents.policies import agent_scenario, load_agent, resolve
    from advdrive.evaluate.evaluation import format_table, run_episodes

    if args.out and Path(args.out).suffix == ".md":
        raise ValueError(f"--out {args.out}: --out names the JSON results and the Markdown table goes beside it "
                         f"with .md, so this one file would be written twice; give --out a .json name")
    if args.out:
        check_writable(args.out)
        check_writable(Path(args.out).with_suffix(".md"))
    names = [n.strip() for n in args.policy.split(",") if n.strip()]
    if not names:
        from advdrive.agents.policies import names as policy_names

        raise ValueError(f"--policy {args.policy!r} names no policy; choose from {', '.join(policy_names())}")
    if args.checkpoint and len(names) != 1:
        raise ValueError("--checkpoint goes with exactly one --policy (the agent it holds)")
    trained = load_agent(args.checkpoint, expect_agent=names[0]).cfg if args.checkpoint else None
    # an agent drives in the scenario of its run, with --set on top for all but what it observes
    config = agent_scenario(trained.scenario, args.set, args.checkpoint) if trained else \
        ScenarioConfig.from_overrides(args.set)
    policies = {name: resolve(name, config, args.checkpoint) for name in names}  # fail before any run
    if args.decision_interval is not None:
        if trained is None:
            raise ValueError("--decision-interval asks a trained agent (--checkpoint RUN_DIR) for its decision every "
                             "K simulator steps; a planner or scripted policy already acts every step")
        policies = {name: p.at_interval(args.decision_interval) for name, p in policies.items()}
    seed = episode_seed(args)
    started = time.perf_counter()
    results = [run_episodes(policy, args.episodes, seed=seed, num_envs=args.num_envs, config=config,
                            policy_name=name, reread=args.reread) for name, policy in policies.items()]
    seconds = time.perf_counter() - started
    print(format_table(results))
    print(f"\n{args.episodes} {args.split} episodes each, the same for every policy: episode i from env seed "
          f"{seed} + i")
    steps = sum(sum(r.per_episode["length"]) for r in results)  # simulator steps (the speed; not in the JSON)
    print(f"{sum(r.episodes for r in results)} episodes, {steps:,} counted steps in {seconds:.1f} s")
    if args.out:
        data = results[0].to_dict() if len(results) == 1 else {r.policy: r.to_dict() for r in results}
        if trained is not None:  # what the agent was trained on, beside what it was tested on ("config")
            data["trained"] = {"checkpoint": str(args.checkpoint), "scenario": trained.scenario.to_dict(),
                               "decision_interval": trained.decision_interval}
        write_json_atomic(Path(args.out), data)
        write_text_atomic(Path(args.out).with_suffix(".md"), format_table(results) + "\n")
        print(f"wrote {args.out} and {Path(args.out).with_suffix('.md')}")
    return 0


def cmd_train(args: argparse.Namespace) -> int:
    from advdrive.agents import AGENTS, DQNConfig, learner_settings, parse_hp, seed_dirs
    from advdrive.agents.selection import train_and_select

    seeds = args.seeds if args.seeds is not None else [args.seed]
    hp = parse_hp(args.hp)
    others = [agent for agent in AGENTS if agent in hp and agent != args.agent]
    if others:
        raise ValueError(f"--hp {others[0]}:KEY=VALUE: this run trains {args.agent}; give its settings as KEY=VALUE "
                         f"or {args.agent}:KEY=VALUE")
    own = {"agent": "--agent", "episodes": "--episodes", "seed": "--seed or --seeds", "scenario": "--set"}
    for key in sorted((set(hp) | set(hp.get(args.agent, {}))) & set(own)):
        raise ValueError(f"--hp {key}=...: give it with {own[key]}, not --hp")
    base = {**learner_settings(args.preset, hp, args.set, agent=args.agent), "agent": args.agent,
            "episodes": args.episodes}
    cfgs = [DQNConfig.from_dict({**base, "seed": s}) for s in seeds]
    check_writable(args.out, directory=True)
    _check_run_kind(Path(args.out), several=args.seeds is not None)
    run_dirs = seed_dirs(args.out, seeds) if args.seeds is not None else [Path(args.out)]
    started = time.perf_counter()
    try:
        logs = train_and_select(cfgs, run_dirs, folder=args.out)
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
    chosen = " and selected.safetensors (checkpoint selection)" if cfgs[0].snapshot_every else ""
    print(f"wrote {where}episodes.csv, {where}checkpoint/{chosen} ({seconds:.0f} s this call)")
    return 0


def _check_run_kind(out: Path, several: bool) -> None:
    """A folder holds one run (``--seed``) or the runs of several seeds (``--seeds``: ``seed<s>/``), not both."""
    seed_runs = sorted(p.name for p in out.glob("seed[0-9]*") if (p / "config.json").is_file())
    if not several and seed_runs:
        raise ValueError(f"--out {out} holds the runs of several seeds ({', '.join(seed_runs[:3])}...): give one of "
                         "them as --out, or train with --seeds")
    if several and (out / "config.json").is_file():
        raise ValueError(f"--out {out} holds one run (trained with --seed): train --seeds into another folder")


def cmd_reproduce(args: argparse.Namespace) -> int:
    from advdrive.agents import preset_scenario
    from advdrive.experiment.backends import make_backend
    from advdrive.experiment.reproduce import reproduce, reproduce_hp
    from advdrive.experiment.tables import table1_markdown

    if args.pretrained:
        return _reproduce_pretrained(args)
    out = args.out or ("outputs/full" if args.full else "outputs/quick")
    check_writable(out, directory=True)
    check_writable(args.runs, directory=True, option="--runs")
    scenario = ScenarioConfig.from_overrides(args.set, base=preset_scenario(args.preset))
    hp = reproduce_hp(args.hp)
    backend = make_backend(ray=True, address=args.address, workers=args.workers) if args.ray else None
    try:
        table = reproduce(full=args.full, seeds=list(range(args.seeds)), out_dir=out, runs_dir=args.runs,
                          workers=args.workers, human_records=args.human, scenario=scenario,
                          group_size=args.group_size, preset_name=args.preset, hp=hp, backend=backend)
    finally:
        if backend is not None:
            backend.close()
    print(table1_markdown(table))
    print(f"wrote {out}/table1.md (.csv, .json), {out}/figure2.png (.csv) in "
          f"{table['wall_s']['total'] / 60:.1f} min")
    return 0


def _reproduce_pretrained(args: argparse.Namespace) -> int:
    """``reproduce --pretrained``: Table 1 from the shipped models, on the test episodes they were published with."""
    from advdrive.experiment.shipped import reproduce_pretrained, shipped_line
    from advdrive.experiment.tables import table1_markdown

    given = [o for o, on in (("--full", args.full), ("--seeds", args.seeds != 1), ("--hp", args.hp),
                             ("--set", args.set), ("--ray", args.ray)) if on]
    if given:
        raise ValueError(f"--pretrained drives the shipped models as they were published: drop {', '.join(given)}")
    out = args.out or "outputs/pretrained"
    check_writable(out, directory=True)
    table = reproduce_pretrained(out, workers=args.workers)
    print(table1_markdown(table))
    print(shipped_line(table))
    print(f"wrote {out}/table1.md (.csv, .json), {out}/evaluations.json, {out}/performance_profile.png and the "
          f"test-read ledger of each shipped model under {out}/test-reads/ in {table['wall_s']['total'] / 60:.1f} min")
    return 0 if table["shipped"]["exact"] == table["shipped"]["models"] else 1


def cmd_claims(args: argparse.Namespace) -> int:
    from advdrive.experiment.claims import against, against_markdown, claims, markdown

    if Path(args.results).is_file():  # a protocol: its pre-registered family, from the study's cell files
        return _claims_of_protocol(args)
    out = args.out or args.results
    try:  # before the tests: a results folder that cannot be written is named, with the way out
        check_writable(out, directory=True, option="--out" if args.out else "RESULTS_DIR")
    except ValueError as err:
        raise ValueError(f"{err}{'' if args.out else '; give --out DIR to write the claims elsewhere'}") from None
    if args.against:
        found = against(args.results, args.against, out)
        print(against_markdown(found))
        print(f"wrote {out}/against-{Path(args.against).resolve().name}.md and .json")
        return 0
    found = claims(args.results, out)
    print(markdown(found))
    print(f"wrote {out}/claims.md and claims.json")
    return 0


def _claims_of_protocol(args: argparse.Namespace) -> int:
    """``advdrive claims PROTOCOL``: the confirmatory study's analysis again, from its committed cell files alone
    (``advdrive confirm PROTOCOL --analyse-only``; ``--out``: the study's folder, default results/confirm/<name>)."""
    from advdrive.experiment.confirm import confirm, default_out, load_protocol, markdown

    if args.against:
        raise ValueError(f"--against compares two reproduce folders; {args.results} is a file (a confirmatory "
                         "protocol), whose claims are its family of tests")
    out = Path(args.out) if args.out else default_out(load_protocol(args.results))
    found = confirm(args.results, out=out, analyse_only=True, progress=False)
    print(markdown(found))
    print(f"wrote {out}/confirmation.md and confirmation.json")
    return 0


def build_parser() -> argparse.ArgumentParser:
    from advdrive.agents.policies import names

    parser = _Parser(prog="advdrive", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    ev = sub.add_parser("evaluate", help="held-out episodes of a policy (scripted, planner or trained "
                       "agent): outcome rates with 95%% intervals and the speed")
    ev.add_argument("--policy", required=True,
                    help=f"one or more, comma-separated, of {', '.join(names())}")
    ev.add_argument("--episodes", type=positive_int, default=1000)
    add_split(ev)
    ev.add_argument("--num-envs", type=env_count, default=64)
    ev.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a ScenarioConfig field")
    ev.add_argument("--out", help="write the results (rates, intervals, config, seeds, per-episode) as JSON")
    ev.add_argument("--checkpoint", type=checkpoint_path, metavar="RUN_DIR",
                    help="the training run of an agent policy (primitive, ours-p1, ours-p3): its directory or "
                    "model.safetensors, or pretrained:NAME for a model shipped with the package")
    ev.add_argument("--decision-interval", type=positive_int, metavar="K",
                    help="ask the trained agent every K simulator steps (1: every 16 ms) instead of at the interval "
                    "it was trained at; its observation does not depend on the interval (docs/agents.md)")
    ev.set_defaults(func=cmd_evaluate)

    from advdrive.agents import AGENTS, PRESETS, preset_help
    from advdrive.experiment.groups import DEFAULT_GROUP_SIZE

    tr = sub.add_parser("train", help="train a DQN agent (resumes when RUN_DIR holds a checkpoint)")
    tr.add_argument("--agent", required=True, choices=list(AGENTS))
    tr.add_argument("--episodes", type=positive_int, default=10_000)
    which = tr.add_mutually_exclusive_group()
    which.add_argument("--seed", type=non_negative_int, default=0, help="one seed, trained in RUN_DIR")
    which.add_argument("--seeds", type=seed_list, metavar="0-4|0,3,7",
                       help="several seeds stacked in one process, each in RUN_DIR/seed<s>/")
    tr.add_argument("--out", required=True, metavar="RUN_DIR")
    tr.add_argument("--preset", choices=list(PRESETS), default="paper", help=preset_help())
    tr.add_argument("--hp", action="append", default=[], metavar="KEY=VALUE",
                    help="override a DQNConfig field, e.g. --hp batch_size=64 (see docs/agents.md); AGENT:KEY=VALUE "
                    "applies to that agent only, as in reproduce")
    tr.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a ScenarioConfig field")
    tr.set_defaults(func=cmd_train)

    rp = sub.add_parser("reproduce", help="the paper's experiment: train the agents, test them and the planners, "
                        "write Table 1 and Figure 2")
    rp.add_argument("--full", action="store_true",
                    help="the paper's protocol: 10,000 training episodes per agent, 1,000 test episodes per method")
    rp.add_argument("--seeds", type=seed_count, default=1, help="training seeds per agent (seeds 0..K-1)")
    rp.add_argument("--pretrained", action="store_true",
                    help="no training: Table 1 from the models shipped with the package and the planners, on the "
                    "test episodes the models were published with, checking each drives them as published (minutes)")
    rp.add_argument("--out", help="where Table 1 and Figure 2 go (default outputs/quick/, with --full outputs/full/, "
                    "with --pretrained outputs/pretrained/)")
    rp.add_argument("--runs", default="runs", help="where training runs live (resumed when rerun)")
    rp.add_argument("--workers", type=int_in(1, 1024), help="training processes at a time (default: the cores)")
    rp.add_argument("--preset", choices=list(PRESETS), default="paper",
                    help=preset_help("of every agent"))
    rp.add_argument("--hp", action="append", default=[], metavar="KEY=VALUE",
                    help="override a DQNConfig field of every agent, e.g. --hp decision_interval=1 (docs/agents.md), "
                    "or of one agent, e.g. --hp ours-p1:option_prior=1; the runs go to their own folder, "
                    "RUNS/<budget>-<preset>+hp<hash>")
    rp.add_argument("--group-size", type=int_in(1, 1024), default=DEFAULT_GROUP_SIZE,
                    help=f"seeds of an agent stacked in one process, at most (default {DEFAULT_GROUP_SIZE})")
    rp.add_argument("--ray", action="store_true", help="run the jobs as Ray tasks (pip install 'advdrive[ray]')")
    rp.add_argument("--address", help="the Ray cluster to join (with --ray; default: $RAY_ADDRESS, else a Ray "
                    "instance started here)")
    rp.add_argument("--human", default="outputs/human/sessions.jsonl",
                    help="recorded human sessions (advdrive play), if any")
    rp.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a ScenarioConfig field")
    rp.set_defaults(func=cmd_reproduce)

    cl = sub.add_parser("claims", help="test the paper's claims on a reproduce output folder: each claim, the "
                        "comparison, the test, its p-value, the verdict (claims.md, claims.json)")
    cl.add_argument("results", metavar="RESULTS_DIR", help="where reproduce wrote table1.json (e.g. results/full); "
                    "or a confirmatory protocol file (protocols/NAME.json): its family of tests, from the study's "
                    "cell files (as advdrive confirm PROTOCOL --analyse-only)")
    cl.add_argument("--against", metavar="OTHER_DIR", help="instead: each agent against the same agent of another "
                    "reproduce output on the same test episodes (another decision interval or preset)")
    cl.add_argument("--out", metavar="DIR", help="write claims.md and .json (or against-*) here, not in RESULTS_DIR "
                    "(e.g. for a results folder you cannot write)")
    cl.set_defaults(func=cmd_claims)

    from advdrive.cli.human import register as register_human

    register_human(sub)
    from advdrive.cli.media import register as register_media

    register_media(sub)
    from advdrive.cli.sweep import register as register_sweep

    register_sweep(sub)
    from advdrive.cli.confirm import register as register_confirm

    register_confirm(sub)
    return parser


class _Parser(argparse.ArgumentParser):
    """Usage errors as one line naming the option (sub-commands' parsers are of this class too)."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def main(argv: list[str] | None = None) -> int:
    try:
        check_utf8(sys.argv[1:] if argv is None else argv)  # before any work: a path that is not UTF-8 is named
    except ValueError as e:
        print(f"advdrive: error: {e}", file=sys.stderr)
        return 2
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except ValueError as e:
        print(f"advdrive: error: {e}", file=sys.stderr)
        return 2
    except OSError as e:  # a full disk, a file-size limit: what was written before stays whole
        resumes = args.command in RESUMING  # the others keep nothing to resume from
        print(f"advdrive: error: {e}" + (" (finished work is kept; rerun the same command once it can write, and "
                                         "it resumes)" if resumes else ""), file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
