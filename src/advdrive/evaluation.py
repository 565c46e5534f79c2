"""Run test episodes on the batched env and compute outcome rates: the one place metrics live.

Episodes are split over ``num_envs`` envs in fixed quotas (env i runs its own episodes, seeded
``seed + i``) rather than "the first N to finish", which would over-count short episodes.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
from tqdm.auto import tqdm

from .config import ScenarioConfig
from .decisions import step_watching
from .env import ENV_ID
from .episodes import EpisodeBook
from .stats import OUTCOMES, Rate

# A batch policy maps (observations (n, 5, 100), infos, rng) to actions (n,) in 0..3. Which policies
# exist is the registry's business (advdrive.policies); evaluation takes any.
Policy = Callable[[np.ndarray, dict, np.random.Generator], np.ndarray]


@dataclass
class EvaluationResult:
    policy: str
    episodes: int
    seed: int
    num_envs: int
    env_seeds: list[int]
    rates: dict[str, Rate]
    mean_speed_kmh: float  # mean over episodes of each episode's time-averaged ego speed
    mean_speed_ci: tuple[float, float]
    mean_length_steps: float
    mean_return: float
    # share of decisions that chose each action, for agents with options ({"accelerate": 0.1, ..., "p1": 0.6})
    chosen_actions: dict[str, float] | None = None
    config: dict[str, Any] = field(default_factory=dict)
    per_episode: dict[str, list] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> EvaluationResult:
        """The inverse of :meth:`to_dict` (results that come back from a worker as plain data)."""
        d = dict(d)
        d["rates"] = {k: Rate(**v) for k, v in d["rates"].items()}
        d["mean_speed_ci"] = tuple(d["mean_speed_ci"])
        return cls(**d)


def run_episodes(
    policy: Policy,
    episodes: int,
    *,
    seed: int = 0,
    num_envs: int = 64,
    config: ScenarioConfig | None = None,
    policy_name: str = "policy",
    progress: bool = True,
) -> EvaluationResult:
    """Run ``episodes`` test episodes of ``policy`` and summarise them.

    A policy with ``wrap_env`` (a trained agent, :class:`advdrive.agents.GreedyAgent`) acts in the
    env it makes of the batched env: its options and decision interval, as in training. Lengths and
    speeds count simulator steps. A policy with ``action_names`` and ``last_chosen`` also gets the
    share of simulator steps each action was chosen for."""
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    config = config or ScenarioConfig()
    num_envs = max(1, min(num_envs, episodes))
    quota = np.full(num_envs, episodes // num_envs)
    quota[: episodes % num_envs] += 1
    env = gym.make_vec(ENV_ID, num_envs=num_envs, vectorization_mode="vector_entry_point",
                       config=config, vehicle_list=True)
    if hasattr(policy, "wrap_env"):
        env = policy.wrap_env(env)
    rng = np.random.default_rng(seed)
    obs, infos = env.reset(seed=seed)
    done_count = np.zeros(num_envs, dtype=np.int64)
    book = EpisodeBook(num_envs)
    record: dict[str, list] = {"env": [], "outcome": [], "length": [], "mean_speed_kmh": [], "return": []}
    names = getattr(policy, "action_names", None)
    chosen = np.zeros(len(names), dtype=np.int64) if names else None
    bar = tqdm(total=episodes, desc=f"{policy_name}", unit="ep", disable=not progress)

    def count(_obs, rewards, terminated, truncated, step_infos, counted):
        """One simulator step: its share of each counted row's episode, and the episodes it ended."""
        nonlocal chosen
        book.add(rewards, step_infos["speed_kmh"], counted=counted)
        if chosen is not None:
            chosen += np.bincount(policy.last_chosen[counted & (done_count < quota)], minlength=len(chosen))
        finished = (terminated | truncated) & counted
        ended = finished & (done_count < quota)
        for i in np.nonzero(ended)[0]:
            episode = book.episode(i)
            record["env"].append(int(i))
            record["outcome"].append(str(step_infos["outcome"][i]))
            for key in ("length", "mean_speed_kmh", "return"):
                record[key].append(episode[key])
            bar.update(1)
        done_count[:] += ended
        book.end_step(finished)

    while (done_count < quota).any():
        obs, _, _, _, infos = step_watching(env, policy(obs, infos, rng), count)
        if bar.n:
            collided = record["outcome"].count("collision") / bar.n
            bar.set_postfix(collision=f"{collided:.1%}", refresh=False)
    bar.close()
    env.close()
    shares = None
    if chosen is not None:
        shares = {n: float(c / max(chosen.sum(), 1)) for n, c in zip(names, chosen, strict=True)}
    return summarise(record, policy_name, seed, num_envs, config, shares)


def summarise(record: dict[str, list], policy: str, seed: int, num_envs: int,
              config: ScenarioConfig, chosen_actions: dict[str, float] | None = None) -> EvaluationResult:
    n = len(record["outcome"])
    speeds = np.array(record["mean_speed_kmh"])
    sem = speeds.std(ddof=1) / math.sqrt(n) if n > 1 else math.nan
    mean_speed = float(speeds.mean())
    return EvaluationResult(
        policy=policy, episodes=n, seed=seed, num_envs=num_envs,
        env_seeds=[seed + i for i in range(num_envs)],
        rates={o: Rate.of(record["outcome"].count(o), n) for o in OUTCOMES},
        mean_speed_kmh=mean_speed,
        mean_speed_ci=(mean_speed - 1.96 * sem, mean_speed + 1.96 * sem),
        mean_length_steps=float(np.mean(record["length"])),
        mean_return=float(np.mean(record["return"])),
        chosen_actions=chosen_actions,
        config=config.to_dict(),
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
