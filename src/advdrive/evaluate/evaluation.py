"""Run held-out episodes of any policy on the batched env and compute outcome rates: the one place
metrics live. It names no policy: the registry (:mod:`advdrive.agents.policies`) sits above it.

**Paired episodes.** Episode ``i`` starts from env seed ``seed + i`` (:mod:`advdrive.core.seeds`), whatever
the number of envs it runs on and whichever policy drives it: envs take the next episode as they
finish one, and results are kept by episode, so two policies, or two training seeds, meet the same
episodes and can be compared episode by episode, and a result does not depend on ``num_envs``.
Several agents that act through the same env wrappers are tested together on one batched env, each
on its own block of envs, their networks evaluated as one stack (:func:`run_episodes_together`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from tqdm.auto import tqdm

from advdrive.core import pretrained, seeds
from advdrive.core.config import ScenarioConfig
from advdrive.core.ledger import note_read_once, note_test_read
from advdrive.core.provenance import code_version
from advdrive.envs.decisions import step_watching
from advdrive.envs.env import ENV_ID
from advdrive.envs.episodes import EpisodeBook
from advdrive.evaluate.stats import OUTCOMES, Rate

# A batch policy maps (observations (n, 5, 100), infos, rng) to actions (n,) in 0..3. Which policies
# exist is the registry's business (advdrive.agents.policies); evaluation takes any.
Policy = Callable[[np.ndarray, dict, np.random.Generator], np.ndarray]
EPISODE_FIELDS = ("seed", "outcome", "length", "mean_speed_kmh", "return")


@dataclass
class EvaluationResult:
    policy: str
    episodes: int
    seed: int  # env seed of episode 0: episode i ran from seed + i
    num_envs: int
    rates: dict[str, Rate]
    mean_speed_kmh: float  # mean over episodes of each episode's time-averaged ego speed
    mean_speed_ci: tuple[float, float]
    mean_length_steps: float
    mean_return: float
    # share of simulator steps each action was chosen for, for agents ({"accelerate": 0.1, ..., "p1": 0.6})
    chosen_actions: dict[str, float] | None = None
    config: dict[str, Any] = field(default_factory=dict)  # the scenario the episodes ran in
    split: str | None = None  # the seed split of the episodes (advdrive.core.seeds)
    policy_settings: dict[str, Any] | None = None  # a trained agent's DQNConfig (its training scenario within)
    code: dict[str, Any] = field(default_factory=dict)  # the code that ran them (advdrive.core.provenance)
    per_episode: dict[str, list] = field(default_factory=dict)  # EPISODE_FIELDS, by episode

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> EvaluationResult:
        """The inverse of :meth:`to_dict` (results that come back from a worker as plain data)."""
        d = dict(d)
        d["rates"] = {k: Rate(**v) for k, v in d["rates"].items()}
        d["mean_speed_ci"] = tuple(d["mean_speed_ci"])
        return cls(**d)


def run_episodes(policy: Policy, episodes: int, *, seed: int = seeds.VALIDATION.base, num_envs: int = seeds.EVAL_ENVS,
                 config: ScenarioConfig | None = None, policy_name: str = "policy",
                 progress: bool = True, reread: str | None = None) -> EvaluationResult:
    """Run ``episodes`` held-out episodes of ``policy`` (episode i from env seed ``seed + i``) and
    summarise them.

    A policy with ``wrap_env`` (a trained agent, :class:`advdrive.agents.GreedyAgent`) acts in the
    env it makes of the batched env: its options and decision interval, as in training. Lengths and
    speeds count simulator steps. A policy with ``action_names`` and ``last_chosen`` also gets the
    share of simulator steps each action was chosen for. On the confirmation split a trained agent's
    reading is claimed in its ledger first (:func:`claim_read_once`; ``reread``: the reason to read it again),
    and on the test split noted first (:func:`note_test_reads`). The episodes stay in the split of ``seed``
    (:func:`advdrive.core.seeds.check_episode_range`)."""
    return run_episodes_together([policy], episodes, seed=seed, num_envs=num_envs, config=config,
                                 names=[policy_name], progress=progress, reread=reread)[0]


def run_episodes_together(policies: Sequence[Policy], episodes: int, *, seed: int = seeds.VALIDATION.base,
                          num_envs: int = seeds.EVAL_ENVS, config: ScenarioConfig | None = None,
                          names: Sequence[str] | None = None, progress: bool = True,
                          reread: str | None = None) -> list[EvaluationResult]:
    """The same ``episodes`` for each of ``policies``, in one pass: policy g drives envs
    ``g * num_envs .. (g + 1) * num_envs - 1`` of one batched env. Several policies must act through
    the same env wrappers (agents of one config); several agents are evaluated as one stack. On a
    read-once split every trained agent's reading is in its ledger before the first episode runs
    (:func:`claim_read_once`)."""
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    seeds.check_episode_range(seed, episodes)
    claim_read_once(policies, episodes, seed, "confirmation episodes", reread)
    note_test_reads(policies, episodes, seed, "test episodes")  # before the first episode: an interrupted one counts
    config = config or ScenarioConfig()
    names = list(names or [getattr(p, "name", "policy") for p in policies])
    num_envs = max(1, min(num_envs, episodes))
    policy = stack_policies(policies)
    env = gym.make_vec(ENV_ID, num_envs=num_envs * len(policies), vectorization_mode="vector_entry_point",
                       config=config, vehicle_list=True)
    if hasattr(policy, "wrap_env"):
        env = policy.wrap_env(env)
    episodes_run = _Episodes(len(policies), num_envs, episodes, seed, getattr(policy, "action_names", None),
                             progress, names)
    obs, infos = env.reset(seed=episodes_run.first_seeds())
    rng = np.random.default_rng(seed)
    while not episodes_run.finished:
        obs, _, _, _, infos = step_watching(env, policy(obs, infos, rng), episodes_run.count(policy))
        episodes_run.start_next(env.unwrapped)
    episodes_run.close()
    env.close()
    return [summarise(episodes_run.records[g], names[g], seed, num_envs, config, episodes_run.shares(g),
                      getattr(p, "settings", None)) for g, p in enumerate(policies)]


def note_test_reads(policies: Sequence[Policy], episodes: int, seed: int, what: str) -> None:
    """Episodes of the test split driven by trained agents: a line in each run's ledger (advdrive.core.ledger),
    written before the first episode runs, so a reading that is interrupted is on record and a run whose
    ledger cannot be written fails before any episode is read."""
    if seeds.split_of(seed) != "test":
        return
    for run_dir in _runs_of(policies):
        if run_dir is not None and not pretrained.is_pretrained(run_dir):  # shipped read-only
            note_test_read(run_dir, what, episodes, seed)


def _runs_of(policies: Sequence[Policy]) -> list:
    """The run folders behind ``policies``, each once: variants of one model driven in one pass (a lab rule at
    several margins) read its episodes once."""
    found: dict = {}
    for policy in policies:
        for run_dir in getattr(policy, "run_dirs", ()):
            # a model with no run folder stays, each one: claim_read_once refuses it by name
            found.setdefault(object() if run_dir is None else Path(run_dir).resolve(), run_dir)
    return list(found.values())


def claim_read_once(policies: Sequence[Policy], episodes: int, seed: int, what: str,
                    reread: str | None = None) -> None:
    """Before the first episode of a read-once split (the confirmation split, ``seeds.READ_ONCE``): a line
    in each trained agent's ledger, or a refusal (a run that has read it already, unless ``reread`` gives
    the reason; a shipped model; :func:`advdrive.core.ledger.note_read_once`). Planners and scripted
    policies have no run and no ledger: they read it freely. Episodes that run into a read-once split
    from outside it are refused: it is asked for by name, from its own seeds."""
    last = seed + episodes - 1
    for name in seeds.READ_ONCE:
        split = seeds.SPLITS[name]
        if seed not in split and split.base <= last and seed < split.end:
            raise ValueError(f"episodes from env seed {seed:,} to {last:,} run into the {name} split (from "
                             f"{split.base:,}): it is read only when asked for by name, from its own seeds")
    if reread is not None and seeds.split_of(seed) not in seeds.READ_ONCE:
        raise ValueError(f"a reason to read again goes with a read-once split ({', '.join(seeds.READ_ONCE)}); "
                         f"env seed {seed:,} is of the {seeds.split_of(seed)} split")
    if seeds.split_of(seed) not in seeds.READ_ONCE:
        return
    run_dirs = _runs_of(policies)
    if run_dirs:
        note_read_once(run_dirs, seeds.split_of(seed), what, episodes, seed, reread)


def stack_policies(policies: Sequence[Policy]) -> Policy:
    """One policy over the blocks of envs of ``policies``: itself when alone, else a stack of agents."""
    if len(policies) == 1:
        return policies[0]
    if not all(hasattr(p, "stacked_with") for p in policies):
        raise ValueError("only trained agents of one config are evaluated together; run other policies one by one")
    return policies[0].stacked_with(policies[1:])


class EpisodeSchedule:
    """Which episode each env runs: episode i of block g (the envs ``g * num_envs ..``) runs from env
    seed ``seed + i``, and an env that finishes one takes the next its block has not started."""

    def __init__(self, blocks: int, num_envs: int, episodes: int, seed: int):
        self.num_envs, self.episodes, self.seed = num_envs, episodes, seed
        self.running = np.tile(np.where(np.arange(num_envs) < episodes, np.arange(num_envs), -1), blocks)
        self.started = np.full(blocks, min(num_envs, episodes))

    @property
    def running_any(self) -> np.ndarray:
        """(rows,) bool: the envs running one of the episodes (the others drive on, uncounted)."""
        return self.running >= 0

    def first_seeds(self) -> list[int]:
        """The seeds to reset the batch with: each env's first episode (spare envs: episode 0's)."""
        return [self.seed + max(i, 0) for i in self.running.tolist()]

    def finish(self, row: int) -> int:
        """Env ``row``'s episode ended: its index; the env is free."""
        i, self.running[row] = int(self.running[row]), -1
        return i

    def start_next(self, base_env) -> None:
        """Envs whose next step starts an episode take the next one of their block (its seed)."""
        rows, episode_seeds = [], []
        for row in np.flatnonzero(base_env.autoresetting & (self.running < 0)).tolist():
            g = row // self.num_envs
            if self.started[g] < self.episodes:
                self.running[row], self.started[g] = self.started[g], self.started[g] + 1
                rows.append(row)
                episode_seeds.append(self.seed + int(self.running[row]))
        if rows:
            base_env.seed_next_episodes(np.array(rows), episode_seeds)


class _Episodes:
    """Which episode each env runs, and what each episode gave: episode i of block g runs in one of
    g's envs from env seed ``seed + i``; an env that finishes one takes the next not yet started."""

    def __init__(self, blocks: int, num_envs: int, episodes: int, seed: int, action_names, progress: bool,
                 names: Sequence[str]):
        self.blocks, self.num_envs, self.episodes, self.seed = blocks, num_envs, episodes, seed
        rows = blocks * num_envs
        self.schedule = EpisodeSchedule(blocks, num_envs, episodes, seed)
        self.done = np.zeros(blocks, dtype=np.int64)
        self.book = EpisodeBook(rows)
        self.records = [{k: [None] * episodes for k in EPISODE_FIELDS} for _ in range(blocks)]
        self.chosen = np.zeros((blocks, len(action_names)), dtype=np.int64) if action_names else None
        self.names = action_names
        self.bar = tqdm(total=blocks * episodes, desc=", ".join(dict.fromkeys(names))[:40], unit="ep",
                        disable=not progress)
        self.collisions = 0

    @property
    def finished(self) -> bool:
        return bool((self.done >= self.episodes).all())

    def first_seeds(self) -> list[int]:
        return self.schedule.first_seeds()

    def count(self, policy):
        def watch(_obs, rewards, terminated, truncated, infos, counted):
            """One simulator step: its share of each running episode, and the episodes it ended."""
            counted = counted & self.schedule.running_any
            self.book.add(rewards, infos["speed_kmh"], counted=counted)
            if self.chosen is not None:
                blocks = np.flatnonzero(counted) // self.num_envs
                np.add.at(self.chosen, (blocks, np.asarray(policy.last_chosen)[counted]), 1)
            ended = (terminated | truncated) & counted
            for row in np.flatnonzero(ended):
                self._record(int(row), str(infos["outcome"][row]))
            self.book.end_step(ended)

        return watch

    def _record(self, row: int, outcome: str) -> None:
        g, i = row // self.num_envs, self.schedule.finish(row)
        episode = self.book.episode(row)
        record = self.records[g]
        record["seed"][i], record["outcome"][i] = self.seed + i, outcome
        for key in ("length", "mean_speed_kmh", "return"):
            record[key][i] = episode[key]
        self.done[g] += 1
        self.collisions += outcome == "collision"
        self.bar.update(1)
        self.bar.set_postfix(collision=f"{self.collisions / self.done.sum():.1%}", refresh=False)

    def start_next(self, base_env) -> None:
        self.schedule.start_next(base_env)

    def shares(self, g: int) -> dict[str, float] | None:
        if self.chosen is None:
            return None
        counts = self.chosen[g]
        return {n: float(c / max(counts.sum(), 1)) for n, c in zip(self.names, counts, strict=True)}

    def close(self) -> None:
        self.bar.close()


def summarise(record: dict[str, list], policy: str, seed: int, num_envs: int, config: ScenarioConfig,
              chosen_actions: dict[str, float] | None = None,
              policy_settings: dict[str, Any] | None = None) -> EvaluationResult:
    n = len(record["outcome"])
    speeds = np.array(record["mean_speed_kmh"])
    sem = speeds.std(ddof=1) / math.sqrt(n) if n > 1 else math.nan
    mean_speed = float(speeds.mean())
    return EvaluationResult(
        policy=policy, episodes=n, seed=seed, num_envs=num_envs,
        rates={o: Rate.of(record["outcome"].count(o), n) for o in OUTCOMES},
        mean_speed_kmh=mean_speed,
        mean_speed_ci=(mean_speed - 1.96 * sem, mean_speed + 1.96 * sem),
        mean_length_steps=float(np.mean(record["length"])),
        mean_return=float(np.mean(record["return"])),
        chosen_actions=chosen_actions,
        config=config.to_dict(),
        split=seeds.split_of(seed),
        policy_settings=policy_settings,
        code=code_version(),
        per_episode=record,
    )


def format_table(results: list[EvaluationResult]) -> str:
    """A Markdown table, one column per policy."""
    def pct(r: Rate) -> str:
        return f"{100 * r.rate:.1f}% [{100 * r.low:.1f}, {100 * r.high:.1f}]"

    header = "| metric | " + " | ".join(r.policy for r in results) + " |"
    lines = [header, "|" + "---|" * (len(results) + 1)]
    for o in OUTCOMES:
        lines.append(f"| {o} | " + " | ".join(pct(r.rates[o]) for r in results) + " |")
    lines.append("| avg. speed km/h | " + " | ".join(
        f"{r.mean_speed_kmh:.1f} [{r.mean_speed_ci[0]:.1f}, {r.mean_speed_ci[1]:.1f}]" for r in results) + " |")
    lines.append("| mean length (steps) | " + " | ".join(f"{r.mean_length_steps:.0f}" for r in results) + " |")
    lines.append("| mean return | " + " | ".join(f"{r.mean_return:.2f}" for r in results) + " |")
    lines.append("| episodes | " + " | ".join(str(r.episodes) for r in results) + " |")
    if any(r.chosen_actions for r in results):
        lines.append("| chosen actions | " + " | ".join(
            ", ".join(f"{k} {100 * v:.1f}%" for k, v in r.chosen_actions.items()) if r.chosen_actions else ""
            for r in results) + " |")
    return "\n".join(lines)
