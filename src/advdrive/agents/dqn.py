"""DQN with single-step options (paper, sec. 3 and 4.2), readable top to bottom.

Everything that decides how the agents learn lives in this module: the hyperparameters
(:class:`DQNConfig`), the Q-network, the replay buffer, the epsilon schedule, the TD update and
the training loop. The files a run writes are :mod:`advdrive.agents.checkpoint`'s.

The three agents differ only in their action set: ``primitive`` has the 4 primitive actions,
``ours-p1`` and ``ours-p3`` one more, the planner as a single-step option
(:class:`advdrive.options.VectorSingleStepOptions`).

Training runs K independent learners (seeds) in one process: their networks, targets and Adam
moments are stacked along a leading learner axis and updated by one batched update, their envs are
rows of one batched env. Learners share neither data nor gradients; a single-seed run is K = 1.
"""

from __future__ import annotations

import dataclasses
import difflib
import json
import math
import signal
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
import torch.nn.functional as F
from torch import nn
from tqdm.auto import tqdm

from .. import ENV_ID
from ..config import ScenarioConfig
from ..decisions import VectorDecisionInterval
from ..episodes import EpisodeBook
from ..options import VectorSingleStepOptions
from ..planners import make_planner
from ..sim.layout import ACTION_NAMES, N_ACTIONS, OUTCOME_NAMES
from . import checkpoint
from .checkpoint import read_log  # noqa: F401  (re-exported: the log of a run)
from .priorities import SumTree

# agent name -> the planners it has as single-step options, in action order (4, 5, ...)
AGENTS: dict[str, tuple[str, ...]] = {"primitive": (), "ours-p1": ("p1",), "ours-p3": ("p3",)}
TRAIN_SEED_BASE = 1_000_000  # training env seeds start here: far from the test seeds (10,000 + i)
__all__ = ["ACTION_NAMES", "AGENTS", "DQNConfig", "Trainer", "train", "train_seeds"]


# Named sets of DQNConfig overrides (``--preset``), with the observation fields of the scenario they set under
# "scenario". "paper" is the paper's preset (the defaults). "tuned" is the learner ablation's choice on validation
# seeds (docs/learning.md): one decision per 8 simulator steps, 3-step returns, the motion channel, checkpoint
# selection; buffer 500,000 because the grid is twice as large and 10,000 episodes at this interval store fewer
# transitions than that (the buffer never fills, as the paper's 10^6 never would).
PRESETS: dict[str, dict[str, Any]] = {
    "paper": {},
    "tuned": {"decision_interval": 8, "n_step": 3, "snapshot_every": 500, "buffer_size": 500_000,
              "scenario": {"grid_motion_channel": True}},
}


def preset(name: str) -> dict[str, Any]:
    """The preset's DQNConfig overrides (its observation settings apart: :func:`preset_scenario`)."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; choose from {sorted(PRESETS)}")
    return {k: v for k, v in PRESETS[name].items() if k != "scenario"}


def preset_scenario(name: str) -> dict[str, Any]:
    """The ScenarioConfig fields a preset sets (what the agent observes); ``--set`` goes on top."""
    preset(name)
    return dict(PRESETS[name].get("scenario", {}))


@dataclass(frozen=True)
class DQNConfig:
    """Every number that decides training. Defaults: the paper's where it gives one (marked
    "paper"), else our choice, with the reason in docs/agents.md."""

    agent: str = "primitive"  # primitive | ours-p1 | ours-p3
    episodes: int = 10_000  # paper: training finishes in 10,000 episodes
    seed: int = 0
    learning_rate: float = 1e-4  # paper
    buffer_size: int = 1_000_000  # paper: replay buffer of 10^6 transitions
    gamma: float = 0.99  # paper
    target_update_steps: int = 100  # paper: target network update frequency 100 (env steps)
    epsilon_start: float = 0.1  # paper
    epsilon_end: float = 0.02  # paper
    hidden_sizes: tuple[int, ...] = (128, 128, 128)  # paper: three hidden layers of 128, tanh
    exploration_fraction: float = 0.1  # epsilon decays over this fraction of the training episodes
    batch_size: int = 32
    learning_starts: int = 1_000  # env steps of experience before the first update
    train_frequency: int = 4  # env steps per gradient step
    max_grad_norm: float = 10.0  # gradient norm clipping
    num_envs: int = 8  # envs stepped together to collect experience (per learner)
    torch_threads: int = 1  # a 500-128-128-128 MLP on batches of 32 is fastest on one thread
    checkpoint_minutes: float = 5.0
    # learner options (issue 11), all off in the paper's preset; sources in docs/agents.md
    double_dqn: bool = False  # van Hasselt et al. 2016: the online net picks a', the target net values it
    dueling: bool = False  # Wang et al. 2016: Q = V + A - mean(A)
    target_polyak: float = 0.0  # tau of target <- tau * online + (1 - tau) * target per update; 0: hard copies
    n_step: int = 1  # Sutton 1988, Hessel et al. 2018: n-step returns from the replay buffer
    decision_interval: int = 1  # simulator steps per decision (action repeat; an option asks its planner each step)
    prioritized_replay: bool = False  # Schaul et al. 2016: replay in proportion to |TD error| ** priority_alpha
    priority_alpha: float = 0.6  # Schaul et al.'s proportional variant
    priority_beta: float = 0.4  # importance-sampling exponent at the start, annealed linearly to 1 at the end
    snapshot_every: int = 0  # training episodes between snapshots of the weights for checkpoint selection; 0: none
    select_episodes: int = 200  # episodes per snapshot on the selection seeds (agents/selection.py)
    scenario: ScenarioConfig = field(default_factory=ScenarioConfig)

    def __post_init__(self):
        self._check_types()
        checks = {
            "agent": (self.agent in AGENTS, f"one of {sorted(AGENTS)}"),
            "episodes": (self.episodes >= 1, ">= 1"),
            "seed": (self.seed >= 0, ">= 0"),
            "learning_rate": (0.0 < self.learning_rate <= 1.0, "in (0, 1]"),
            "buffer_size": (self.batch_size <= self.buffer_size <= 100_000_000, ">= batch_size and <= 10^8"),
            "gamma": (0.0 <= self.gamma <= 1.0, "in [0, 1]"),
            "target_update_steps": (self.target_update_steps >= 1, ">= 1"),
            "epsilon_start": (0.0 <= self.epsilon_start <= 1.0, "in [0, 1]"),
            "epsilon_end": (0.0 <= self.epsilon_end <= 1.0, "in [0, 1]"),
            "hidden_sizes": (len(self.hidden_sizes) >= 1 and min(self.hidden_sizes) >= 1, "positive layer sizes"),
            "exploration_fraction": (0.0 < self.exploration_fraction <= 1.0, "in (0, 1]"),
            "batch_size": (self.batch_size >= 1, ">= 1"),
            "learning_starts": (self.learning_starts >= 0, ">= 0"),
            "train_frequency": (self.train_frequency >= 1, ">= 1"),
            "max_grad_norm": (self.max_grad_norm > 0.0, "> 0"),
            "num_envs": (1 <= self.num_envs <= 1000, "in [1, 1000]"),
            "torch_threads": (self.torch_threads >= 1, ">= 1"),
            "checkpoint_minutes": (self.checkpoint_minutes > 0.0, "> 0"),
            "target_polyak": (0.0 <= self.target_polyak <= 1.0, "in [0, 1]"),
            "n_step": (1 <= self.n_step <= 100, "in [1, 100]"),
            "decision_interval": (1 <= self.decision_interval <= 100, "in [1, 100]"),
            "priority_alpha": (0.0 <= self.priority_alpha <= 1.0, "in [0, 1]"),
            "priority_beta": (0.0 <= self.priority_beta <= 1.0, "in [0, 1]"),
            "snapshot_every": (self.snapshot_every >= 0, ">= 0 (0: no snapshots)"),
            "select_episodes": (self.select_episodes >= 1, ">= 1"),
        }
        for name, (ok, allowed) in checks.items():
            if not ok:
                raise ValueError(f"DQNConfig.{name} must be {allowed}, got {getattr(self, name)!r}")

    def _check_types(self) -> None:
        """Each field's value is of its declared kind (so --hp episodes=2.5 or seed=abc fails here, by name)."""
        for f in dataclasses.fields(self):
            value, kind = getattr(self, f.name), f.type
            if kind == "int":
                ok, allowed = isinstance(value, int) and not isinstance(value, bool), "an integer"
            elif kind == "float":
                ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
                allowed = "a finite number"
            elif kind == "bool":
                ok, allowed = isinstance(value, bool), "true or false"
            elif kind == "str":
                ok, allowed = isinstance(value, str), "a string"
            elif f.name == "hidden_sizes":
                ok = isinstance(value, tuple) and all(isinstance(h, int) and not isinstance(h, bool) for h in value)
                allowed = "a list of layer sizes, e.g. [128, 128, 128]"
            else:
                continue
            if not ok:
                raise ValueError(f"DQNConfig.{f.name} must be {allowed}, got {value!r}")

    @property
    def planners(self) -> tuple[str, ...]:
        return AGENTS[self.agent]

    @property
    def n_actions(self) -> int:
        return N_ACTIONS + len(self.planners)

    @property
    def obs_size(self) -> int:
        return int(np.prod(self.scenario.grid_shape))

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["hidden_sizes"] = list(self.hidden_sizes)
        d["scenario"] = self.scenario.to_dict()
        return d

    @staticmethod
    def overrides_from(pairs: list[str]) -> dict[str, Any]:
        """``["batch_size=64", "hidden_sizes=[64,64]"]`` (``--hp`` options) -> field overrides (JSON
        values, else text); :meth:`from_dict` checks them."""
        out: dict[str, Any] = {}
        for pair in pairs:
            key, sep, raw = pair.partition("=")
            if not sep:
                raise ValueError(f"--hp takes KEY=VALUE, got {pair!r}")
            try:
                out[key] = json.loads(raw)  # numbers, lists, true/false
            except json.JSONDecodeError:
                out[key] = raw
        return out

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> DQNConfig:
        if not isinstance(d, dict):
            raise ValueError(f"a DQNConfig is a JSON object of fields, got {type(d).__name__}")
        d = dict(d)
        known = {f.name for f in dataclasses.fields(cls)}
        for key in sorted(set(d) - known):
            close = difflib.get_close_matches(key, known, n=3)
            hint = f"did you mean {' or '.join(close)}? " if close else ""
            raise ValueError(f"unknown DQNConfig field {key!r}; {hint}allowed: {sorted(known)}")
        if isinstance(d.get("hidden_sizes"), list):  # JSON has lists; anything else fails the type check
            d["hidden_sizes"] = tuple(d["hidden_sizes"])
        if "scenario" in d:
            d["scenario"] = ScenarioConfig.coerce(d["scenario"])
        return cls(**d)


# ---- the network and the exploration schedule --------------------------------------------
class DuelingCombine(nn.Module):
    """The dueling head's last step: the final layer's outputs are A advantages and one value."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return dueling_q(x)


def dueling_q(x: torch.Tensor) -> torch.Tensor:
    advantages, value = x[..., :-1], x[..., -1:]
    return value + advantages - advantages.mean(dim=-1, keepdim=True)


def q_network(n_inputs: int, n_actions: int, hidden_sizes=(128, 128, 128), dueling: bool = False) -> nn.Sequential:
    """The paper's MLP: the flattened grid in, tanh hidden layers, one Q-value per action out.
    One learner's network, as evaluation and the model file hold it. ``dueling``: the last layer
    has one more output, the state's value, and Q = V + A - mean(A) (its two heads share the trunk)."""
    layers: list[nn.Module] = []
    for width in hidden_sizes:
        layers += [nn.Linear(n_inputs, width), nn.Tanh()]
        n_inputs = width
    layers.append(nn.Linear(n_inputs, n_actions + int(dueling)))
    if dueling:
        layers.append(DuelingCombine())
    return nn.Sequential(*layers)


class StackedQ:
    """K copies of :func:`q_network`, weights ``(K, in, out)`` and biases ``(K, 1, out)`` per layer,
    evaluated for all learners at once with ``torch.baddbmm``; learner k only ever touches slice k."""

    def __init__(self, weights: list[torch.Tensor], biases: list[torch.Tensor], dueling: bool = False):
        self.weights = [w.detach().clone().requires_grad_(True) for w in weights]
        self.biases = [b.detach().clone().requires_grad_(True) for b in biases]
        self.dueling = dueling

    @classmethod
    def from_networks(cls, nets: Sequence[nn.Sequential]) -> StackedQ:
        linears = [[m for m in net if isinstance(m, nn.Linear)] for net in nets]
        weights = [torch.stack([layers[i].weight.detach().T for layers in linears]) for i in range(len(linears[0]))]
        biases = [torch.stack([layers[i].bias.detach()[None] for layers in linears]) for i in range(len(linears[0]))]
        return cls(weights, biases, dueling=isinstance(nets[0][-1], DuelingCombine))

    @property
    def parameters(self) -> list[torch.Tensor]:
        return self.weights + self.biases

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        """(K, B, inputs) -> (K, B, actions)."""
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            x = torch.baddbmm(b, x, w)
            if i < last:
                x = torch.tanh(x)
        return dueling_q(x) if self.dueling else x

    def state_dict(self, k: int) -> dict[str, torch.Tensor]:
        """Learner k's weights in :func:`q_network`'s layout (``"0.weight"`` is (out, in))."""
        out = {}
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            out[f"{2 * i}.weight"] = w[k].detach().T.contiguous()
            out[f"{2 * i}.bias"] = b[k, 0].detach().clone()
        return out

    def load_state_dict(self, k: int, tensors: dict[str, torch.Tensor]) -> None:
        with torch.no_grad():
            for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
                w[k] = tensors[f"{2 * i}.weight"].T
                b[k, 0] = tensors[f"{2 * i}.bias"]

    def copy_from(self, other: StackedQ) -> None:
        with torch.no_grad():
            for mine, theirs in zip(self.parameters, other.parameters, strict=True):
                mine.copy_(theirs)

    def keep(self, rows: list[int]) -> StackedQ:
        """The learners ``rows`` only, as a new stack."""
        return StackedQ([w[rows] for w in self.weights], [b[rows] for b in self.biases], self.dueling)

    def blend_from(self, other: StackedQ, tau: float) -> None:
        """Polyak averaging: self <- tau * other + (1 - tau) * self."""
        with torch.no_grad():
            torch._foreach_lerp_(self.parameters, other.parameters, tau)


def fresh_networks(cfgs: Sequence[DQNConfig]) -> list[nn.Sequential]:
    """Each learner's initial network, seeded by ``torch.manual_seed(seed)`` as a single-seed run is."""
    nets = []
    for cfg in cfgs:
        torch.manual_seed(cfg.seed)
        nets.append(q_network(cfg.obs_size, cfg.n_actions, cfg.hidden_sizes, cfg.dueling))
    return nets


def epsilon_at(episode: int, cfg: DQNConfig) -> float:
    """Linear from epsilon_start at episode 0 to epsilon_end after exploration_fraction of the
    training episodes, then constant; constant within an episode."""
    span = cfg.exploration_fraction * cfg.episodes
    frac = min(1.0, episode / span) if span > 0 else 1.0
    return cfg.epsilon_start + frac * (cfg.epsilon_end - cfg.epsilon_start)


# ---- replay ------------------------------------------------------------------------------
class ReplayBuffer:
    """Transitions of ``num_envs`` envs (one learner's), each grid stored once.

    Row ``t`` holds the observation every env saw at vector step ``t`` and what followed it:
    the action, reward, whether the episode ended and whether the row is a transition at all.
    With Gymnasium's NEXT_STEP autoreset, the next observation of row ``t`` is row ``t + 1``
    of the same env; the step that resets a finished env is not a transition (``valid`` False).
    The row being written has no successor yet and is never sampled (as SB3's
    ``optimize_memory_usage``). Capacity is ``buffer_size`` transitions, rounded up to whole rows.
    """

    def __init__(self, buffer_size: int, num_envs: int, obs_size: int, prioritized: bool = False):
        self.rows = self.rows_for(buffer_size, num_envs)
        self.priorities = SumTree(self.rows * num_envs) if prioritized else None  # leaf row * num_envs + env
        self.obs = np.zeros((self.rows, num_envs, obs_size), dtype=np.float32)  # pages committed as filled
        self.actions = np.zeros((self.rows, num_envs), dtype=np.int64)
        self.rewards = np.zeros((self.rows, num_envs), dtype=np.float32)
        self.dones = np.zeros((self.rows, num_envs), dtype=np.bool_)
        self.valid = np.zeros((self.rows, num_envs), dtype=np.bool_)
        self.pos = 0  # the row holding the newest observation
        self.filled = 1  # rows holding data

    @staticmethod
    def rows_for(buffer_size: int, num_envs: int) -> int:
        return max(2, math.ceil(buffer_size / num_envs) + 1)

    @staticmethod
    def bytes_needed(buffer_size: int, num_envs: int, obs_size: int, prioritized: bool = False) -> int:
        """Memory of a full buffer: a grid, an action, a reward and two flags per transition (and
        with priorities, a sum tree of at most 4 doubles per transition)."""
        each = 4 * obs_size + 8 + 4 + 2 + (32 if prioritized else 0)
        return ReplayBuffer.rows_for(buffer_size, num_envs) * num_envs * each

    def start(self, obs: np.ndarray) -> None:
        self.obs[self.pos] = obs

    def add(self, actions, rewards, dones, valid, next_obs) -> None:
        p = self.pos
        self.actions[p], self.rewards[p], self.dones[p], self.valid[p] = actions, rewards, dones, valid
        self.pos = (p + 1) % self.rows
        self.filled = min(self.filled + 1, self.rows)
        self.obs[self.pos] = next_obs
        self.valid[self.pos] = False  # no successor yet
        if self.priorities is not None:  # new transitions first at the highest priority; the head row at 0
            n = self.obs.shape[1]
            tree = self.priorities
            tree.set(np.concatenate([p * n + np.arange(n), self.pos * n + np.arange(n)]),
                     np.concatenate([np.where(self.valid[p], tree.max_priority, 0.0), np.zeros(n)]))

    def __len__(self) -> int:
        return int(self.valid[: self.filled].sum())

    def sample_indices(self, batch_size: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """(rows, envs) of ``batch_size`` stored transitions, uniform (invalid draws are redrawn)."""
        n_envs = self.obs.shape[1]
        rows = np.empty(batch_size, dtype=np.int64)
        envs = np.empty(batch_size, dtype=np.int64)
        todo = np.arange(batch_size)
        oldest = (self.pos + 1) % self.rows if self.filled == self.rows else 0
        while todo.size:
            r = (oldest + rng.integers(0, self.filled - 1, size=todo.size)) % self.rows
            e = rng.integers(0, n_envs, size=todo.size)
            rows[todo], envs[todo] = r, e
            todo = todo[~self.valid[r, e]]
        return rows, envs

    def sample_prioritized(self, batch_size: int, rng: np.random.Generator,
                           beta: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(rows, envs, importance weights) of ``batch_size`` transitions drawn in proportion to their
        priorities, one from each of ``batch_size`` equal slices of the total (Schaul et al.'s
        stratified draw); weights (N P(i)) ** -beta, scaled so the largest is 1."""
        tree, n_envs = self.priorities, self.obs.shape[1]
        total = tree.total
        index = tree.find((np.arange(batch_size) + rng.random(batch_size)) * (total / batch_size))
        bad = np.nonzero(tree.values(index) <= 0.0)[0]  # rounding at a slice's edge can land on an empty leaf
        while bad.size:
            index[bad] = tree.find(rng.random(bad.size) * total)
            bad = bad[tree.values(index[bad]) <= 0.0]
        weights = (len(self) * tree.values(index) / total) ** -beta
        return index // n_envs, index % n_envs, (weights / weights.max()).astype(np.float32)

    def update_priorities(self, rows: np.ndarray, envs: np.ndarray, td_abs: np.ndarray, alpha: float) -> None:
        priority = (np.asarray(td_abs, dtype=np.float64) + 1e-6) ** alpha
        self.priorities.set(rows * self.obs.shape[1] + envs, priority)
        self.priorities.max_priority = max(self.priorities.max_priority, float(priority.max()))

    def n_step(self, rows: np.ndarray, envs: np.ndarray, n: int, gamma: float):
        """Returns of up to ``n`` steps from transitions (rows, envs): (discounted reward sum, ended,
        row of the observation to bootstrap from, its discount gamma^k). A return stops early at the
        end of an episode (no bootstrap) or where the buffer has no next transition yet."""
        total = np.zeros(len(rows))
        discount = np.ones(len(rows))
        ended = np.zeros(len(rows), dtype=bool)
        alive = np.ones(len(rows), dtype=bool)
        cur = rows.copy()
        for i in range(n):
            total += np.where(alive, discount * self.rewards[cur, envs], 0.0)
            done = self.dones[cur, envs]
            ended |= alive & done
            discount = np.where(alive, discount * gamma, discount)
            cur = np.where(alive, (cur + 1) % self.rows, cur)
            alive &= ~done
            if i < n - 1:
                alive &= self.valid[cur, envs]
        return total, ended, cur, discount

    def sample(self, batch_size: int, rng: np.random.Generator) -> dict[str, torch.Tensor]:
        rows, envs = self.sample_indices(batch_size, rng)
        nxt = (rows + 1) % self.rows
        return {"obs": torch.from_numpy(self.obs[rows, envs]), "actions": torch.from_numpy(self.actions[rows, envs]),
                "rewards": torch.from_numpy(self.rewards[rows, envs]),
                "dones": torch.from_numpy(self.dones[rows, envs].astype(np.float32)),
                "next_obs": torch.from_numpy(self.obs[nxt, envs])}

    def state_arrays(self) -> dict[str, np.ndarray]:
        n = self.filled
        arrays = {"replay.obs": self.obs[:n], "replay.actions": self.actions[:n], "replay.rewards": self.rewards[:n],
                  "replay.dones": self.dones[:n], "replay.valid": self.valid[:n],
                  "replay.cursor": np.array([self.pos, self.filled], dtype=np.int64)}
        if self.priorities is not None:  # the leaves; the sums are rebuilt on load
            arrays["replay.priority"] = self.priorities.values(np.arange(n * self.obs.shape[1]))
            arrays["replay.max_priority"] = np.array([self.priorities.max_priority])
        return arrays

    def load_state_arrays(self, arrays: dict[str, np.ndarray]) -> None:
        self.pos, self.filled = (int(v) for v in arrays["replay.cursor"])
        n = self.filled
        for name in ("obs", "actions", "rewards", "dones", "valid"):
            getattr(self, name)[:n] = arrays[f"replay.{name}"]
        if self.priorities is not None:
            self.priorities.load(arrays["replay.priority"])
            self.priorities.max_priority = float(arrays["replay.max_priority"][0])


def sample_stacked(replays: Sequence[ReplayBuffer], rngs: Sequence[np.random.Generator],
                   batch_size: int, n_step: int = 1, gamma: float = 0.99,
                   betas: Sequence[float] | None = None) -> dict[str, torch.Tensor]:
    """One batch per learner, each from its own buffer with its own generator, as (K, B, ...) tensors.
    With ``n_step`` > 1 the rewards are n-step returns and ``discounts`` holds each one's gamma^k.
    With ``betas`` (prioritised buffers) the draw follows the priorities, and ``weights``, ``rows``
    and ``envs`` say how to weigh each transition and where to put its new priority."""
    if betas is not None:
        return _sample_prioritized(replays, rngs, batch_size, n_step, gamma, betas)
    if n_step > 1:
        return _sample_n_step(replays, rngs, batch_size, n_step, gamma)
    k, obs_size = len(replays), replays[0].obs.shape[2]
    obs = np.empty((k, batch_size, obs_size), dtype=np.float32)
    next_obs = np.empty_like(obs)
    actions = np.empty((k, batch_size), dtype=np.int64)
    rewards = np.empty((k, batch_size), dtype=np.float32)
    dones = np.empty((k, batch_size), dtype=np.float32)
    for i, (replay, rng) in enumerate(zip(replays, rngs, strict=True)):
        rows, envs = replay.sample_indices(batch_size, rng)
        obs[i], next_obs[i] = replay.obs[rows, envs], replay.obs[(rows + 1) % replay.rows, envs]
        actions[i], rewards[i] = replay.actions[rows, envs], replay.rewards[rows, envs]
        dones[i] = replay.dones[rows, envs]
    return {"obs": torch.from_numpy(obs), "actions": torch.from_numpy(actions), "rewards": torch.from_numpy(rewards),
            "dones": torch.from_numpy(dones), "next_obs": torch.from_numpy(next_obs)}


def _sample_n_step(replays, rngs, batch_size, n_step, gamma, draws=None) -> dict[str, torch.Tensor]:
    """``draws``: each learner's (rows, envs) when already drawn (prioritised), else uniform draws."""
    k, obs_size = len(replays), replays[0].obs.shape[2]
    out = {"obs": np.empty((k, batch_size, obs_size), dtype=np.float32),
           "next_obs": np.empty((k, batch_size, obs_size), dtype=np.float32),
           "actions": np.empty((k, batch_size), dtype=np.int64), "rewards": np.empty((k, batch_size), np.float32),
           "dones": np.empty((k, batch_size), np.float32), "discounts": np.empty((k, batch_size), np.float32)}
    for i, (replay, rng) in enumerate(zip(replays, rngs, strict=True)):
        rows, envs = replay.sample_indices(batch_size, rng) if draws is None else draws[i]
        total, ended, last, discount = replay.n_step(rows, envs, n_step, gamma)
        out["obs"][i], out["next_obs"][i] = replay.obs[rows, envs], replay.obs[last, envs]
        out["actions"][i], out["rewards"][i], out["dones"][i] = replay.actions[rows, envs], total, ended
        out["discounts"][i] = discount
    return {name: torch.from_numpy(v) for name, v in out.items()}


def _sample_prioritized(replays, rngs, batch_size, n_step, gamma, betas) -> dict[str, torch.Tensor]:
    draws = [replay.sample_prioritized(batch_size, rng, beta) for replay, rng, beta in zip(replays, rngs, betas,
                                                                                           strict=True)]
    batch = _sample_n_step(replays, rngs, batch_size, n_step, gamma, [(r, e) for r, e, _ in draws])
    if n_step == 1:
        del batch["discounts"]  # all gamma: the one-step target, exactly as without priorities
    for name, column in (("rows", 0), ("envs", 1), ("weights", 2)):
        batch[name] = torch.from_numpy(np.stack([d[column] for d in draws]))
    return batch


def priority_beta_at(episode: int, cfg: DQNConfig) -> float:
    """Importance-sampling exponent: linear from priority_beta at episode 0 to 1 at the last."""
    return cfg.priority_beta + (1.0 - cfg.priority_beta) * min(1.0, episode / cfg.episodes)


# ---- the update --------------------------------------------------------------------------
def td_targets(target: StackedQ, batch: dict[str, torch.Tensor], gamma: float,
               online: StackedQ | None = None) -> torch.Tensor:
    """r + gamma * max_a' Q_target(s', a'), with no bootstrap past the end of an episode; (K, B).
    With ``online`` (Double DQN) a' is the online network's choice, valued by the target network;
    a batch with ``discounts`` (n-step returns) bootstraps with those instead of gamma."""
    with torch.no_grad():
        next_q_all = target(batch["next_obs"])
        if online is None:
            next_q = next_q_all.max(dim=2).values
        else:
            chosen = online(batch["next_obs"]).argmax(dim=2, keepdim=True)
            next_q = next_q_all.gather(2, chosen).squeeze(2)
    discount = batch.get("discounts", gamma)
    return batch["rewards"] + discount * (1.0 - batch["dones"]) * next_q


def dqn_update(online: StackedQ, target: StackedQ, optimizer: torch.optim.Optimizer,
               batch: dict[str, torch.Tensor], gamma: float, max_grad_norm: float,
               double: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
    """One gradient step of every learner on the Huber loss between Q(s, a) and its TD target
    (each transition weighed by ``batch["weights"]`` when the batch has them: prioritised replay).

    The loss summed over learners has, for learner k, exactly the gradient of its own mean loss;
    the gradient norm is clipped per learner (as ``clip_grad_norm_`` does for one network) and
    Adam is elementwise, so no number crosses from one learner to another. Returns the (K,) losses
    and the (K, B) absolute TD errors."""
    q_taken = online(batch["obs"]).gather(2, batch["actions"].unsqueeze(2)).squeeze(2)
    y = td_targets(target, batch, gamma, online if double else None)
    per_transition = F.smooth_l1_loss(q_taken, y, reduction="none")
    if "weights" in batch:
        per_transition = per_transition * batch["weights"]
    losses = per_transition.mean(dim=1)
    optimizer.zero_grad(set_to_none=True)
    losses.sum().backward()
    grads = [p.grad for p in online.parameters]
    # per-learner global norm, as clip_grad_norm_ computes it (vector_norm; a pow-and-sum costs 3x more)
    norms = torch.linalg.vector_norm(torch.stack([torch.linalg.vector_norm(g.flatten(1), dim=1) for g in grads]),
                                     dim=0)
    scale = (max_grad_norm / (norms + 1e-6)).clamp(max=1.0)
    if bool((scale < 1.0).any()):  # where no clip binds the scale is exactly 1: skip the multiplies
        for g in grads:
            g.mul_(scale.view(-1, *([1] * (g.dim() - 1))))
    optimizer.step()
    return losses.detach(), (y - q_taken).detach().abs()


def make_optimizer(online: StackedQ, cfg: DQNConfig) -> torch.optim.Optimizer:
    return torch.optim.Adam(online.parameters, lr=cfg.learning_rate, fused=True)


def make_env(cfg: DQNConfig, num_envs: int | None = None):
    """The batched env the agent acts in: options wrap it when the agent has planners."""
    env = gym.make_vec(ENV_ID, num_envs=num_envs or cfg.num_envs, vectorization_mode="vector_entry_point",
                       config=cfg.scenario, vehicle_list=bool(cfg.planners), parallel=False)  # one core per process
    if cfg.planners:
        env = VectorSingleStepOptions(env, [make_planner(name, cfg.scenario) for name in cfg.planners])
    if cfg.decision_interval > 1:
        env = VectorDecisionInterval(env, cfg.decision_interval)
    return env


# ---- training ----------------------------------------------------------------------------
LOG_FIELDS = checkpoint.LOG_FIELDS


@dataclass
class Learner:
    """What one learner (one seed) owns apart from its slice of the stacked networks."""

    cfg: DQNConfig
    run_dir: Path
    replay: ReplayBuffer
    rng: np.random.Generator
    env_steps: int = 0  # transitions collected (autoreset steps excluded)
    log: list[dict[str, Any]] = field(default_factory=list)
    writer: Any = None  # TensorBoard, while training runs (if installed)

    @property
    def finished(self) -> bool:
        return len(self.log) >= self.cfg.episodes


class Trainer:
    """K learners that differ only by seed, trained in lock step; ``run()`` trains them to the end.

    The schedule is counted in vector steps, the same for every learner: each vector step
    collects ``num_envs`` env steps per learner, after ``learning_starts`` of them each learner
    makes ``num_envs / train_frequency`` updates per vector step, and its target network copies its
    online network every ``target_update_steps`` env steps. So all learners update together, and a
    learner's run does not depend on which others share its process. A learner that has its
    episodes is checkpointed and leaves the stack. :meth:`load_state_arrays` resumes learners (all
    at the same vector step); :func:`train_seeds` groups runs so.
    """

    def __init__(self, cfgs: Sequence[DQNConfig], run_dirs: Sequence[str | Path], *,
                 progress: bool = True,
                 on_progress: Callable[[dict[str, float]], None] | None = None):
        _check_group(cfgs)
        self.cfg = cfg = cfgs[0]  # the shared settings (seed aside)
        self.started: list[Learner] = []  # every learner run() started with, finished or not
        self.progress, self.on_progress = progress, on_progress
        torch.set_num_threads(cfg.torch_threads)
        for d in run_dirs:
            Path(d).mkdir(parents=True, exist_ok=True)
        self.learners = [Learner(c, Path(d), ReplayBuffer(c.buffer_size, c.num_envs, c.obs_size, c.prioritized_replay),
                                 np.random.default_rng(c.seed)) for c, d in zip(cfgs, run_dirs, strict=True)]
        nets = fresh_networks(cfgs)
        self.online, self.target = StackedQ.from_networks(nets), StackedQ.from_networks(nets)
        self.optimizer = make_optimizer(self.online, cfg)
        self.env = make_env(cfg, cfg.num_envs * len(cfgs))
        self.vector_steps, self.updates, self.pending_updates = 0, 0, 0.0
        rows = cfg.num_envs * len(cfgs)
        self.book = EpisodeBook(rows)  # the running episode of every env row
        seeds = [TRAIN_SEED_BASE + c.seed * c.num_envs + i for c in cfgs for i in range(c.num_envs)]
        self.obs, self.infos = self.env.reset(seed=seeds)  # each learner's envs as its single-seed run's
        for k, learner in enumerate(self.learners):
            learner.replay.start(self._rows_of(self.obs.reshape(rows, -1), k))

    @property
    def n_learners(self) -> int:
        return len(self.learners)

    def _rows_of(self, array: np.ndarray, k: int) -> np.ndarray:
        n = self.cfg.num_envs
        return array[k * n:(k + 1) * n]

    # -- acting ---------------------------------------------------------------------------
    def act(self, obs: np.ndarray) -> np.ndarray:
        """Epsilon-greedy over each learner's actions (primitives and options alike)."""
        k, n = self.n_learners, self.cfg.num_envs
        with torch.inference_mode():
            greedy = self.online(torch.from_numpy(obs.reshape(k, n, -1))).argmax(dim=2).numpy()
        actions = np.empty((k, n), dtype=np.int64)
        for i, learner in enumerate(self.learners):
            eps = epsilon_at(len(learner.log), learner.cfg)
            explore = learner.rng.random(n) < eps
            randoms = learner.rng.integers(0, self.cfg.n_actions, size=n)
            actions[i] = np.where(explore, randoms, greedy[i])
        return actions.reshape(-1)

    # -- the loop -------------------------------------------------------------------------
    def run(self) -> list[list[dict[str, Any]]]:
        """Train every learner to its episode budget; returns their episode logs."""
        learners = self.started = list(self.learners)  # the stack shrinks as learners finish
        for learner in learners:
            checkpoint.write_log_csv(learner.run_dir, learner.log)
            learner.writer = _tensorboard(learner.run_dir, len(learner.log))
        bar = tqdm(total=sum(lr.cfg.episodes for lr in learners), initial=sum(len(lr.log) for lr in learners),
                   desc=self._label(), unit="ep", disable=not self.progress)
        recent: deque = deque((r for lr in learners for r in lr.log[-50:]), maxlen=50 * len(learners))
        last_save = last_report = t0 = time.monotonic()
        steps0 = self.total_env_steps(learners)
        interrupted = _Interrupt()
        with interrupted:
            while self.learners and not interrupted.requested:
                ended = self.step()
                recent.extend(ended)
                bar.update(len(ended))
                now = time.monotonic()
                rate = (self.total_env_steps(learners) - steps0) / max(now - t0, 1e-9)
                if ended and not bar.disable:  # the figures only change when an episode ends
                    bar.set_postfix(collision50=f"{sum(r['outcome'] == 'collision' for r in recent) / len(recent):.0%}",
                                    reward50=f"{np.mean([r['return'] for r in recent]):.2f}",
                                    steps_s=f"{rate:,.0f}", refresh=False)
                if self.on_progress is not None and now - last_report > 1.0:
                    self._report(learners, rate)
                    last_report = now
                if now - last_save > 60.0 * self.cfg.checkpoint_minutes:
                    self.save()
                    last_save = time.monotonic()
        bar.close()
        self.save()
        self.env.close()
        for learner in learners:
            if learner.writer is not None:
                learner.writer.close()
        if self.on_progress is not None:
            self._report(learners, 0.0)
        if interrupted.requested:
            raise KeyboardInterrupt("training interrupted; checkpoint saved, rerun the same command to resume")
        return [lr.log for lr in learners]

    def _label(self) -> str:
        seeds = [lr.cfg.seed for lr in self.learners]
        return f"{self.cfg.agent} seed {seeds[0]}" if len(seeds) == 1 else f"{self.cfg.agent} x{len(seeds)} seeds"

    @staticmethod
    def total_env_steps(learners: Sequence[Learner]) -> int:
        return sum(lr.env_steps for lr in learners)

    def _report(self, learners: Sequence[Learner], rate: float) -> None:
        self.on_progress({"episodes": sum(len(lr.log) for lr in learners), "env_steps": self.total_env_steps(learners),
                          "steps_s": rate})

    def step(self) -> list[dict[str, Any]]:
        """One vector step of every learner: act, store, learn; returns the log rows of episodes that ended."""
        cfg, n = self.cfg, self.cfg.num_envs
        actions = self.act(self.obs)
        obs, rewards, terminated, truncated, infos = self.env.step(actions)
        dones = terminated | truncated
        live = self.book.add(rewards, infos["speed_kmh"], actions >= N_ACTIONS)  # False: an autoreset step
        flat = obs.reshape(len(actions), -1)
        for k, learner in enumerate(self.learners):
            learner.replay.add(*(self._rows_of(a, k) for a in (actions, rewards, dones, live, flat)))
            learner.env_steps += int(self._rows_of(live, k).sum())
        ended = self._account(dones, live, infos)
        self.book.end_step(dones)
        self.obs, self.infos = obs, infos
        self.vector_steps += 1
        steps = self.vector_steps * n  # env steps per learner, autoresets included: the same for all
        if steps >= cfg.learning_starts:
            self.pending_updates += n / cfg.train_frequency
            while self.pending_updates >= 1.0:
                betas = [priority_beta_at(len(lr.log), cfg) for lr in self.learners] if cfg.prioritized_replay else None
                batch = sample_stacked([lr.replay for lr in self.learners], [lr.rng for lr in self.learners],
                                       cfg.batch_size, cfg.n_step, cfg.gamma, betas)
                _, td_abs = dqn_update(self.online, self.target, self.optimizer, batch, cfg.gamma, cfg.max_grad_norm,
                                       cfg.double_dqn)
                if betas is not None:
                    for k, learner in enumerate(self.learners):
                        learner.replay.update_priorities(batch["rows"][k].numpy(), batch["envs"][k].numpy(),
                                                         td_abs[k].numpy(), cfg.priority_alpha)
                if cfg.target_polyak > 0.0:
                    self.target.blend_from(self.online, cfg.target_polyak)
                self.pending_updates -= 1.0
                self.updates += 1
        if cfg.target_polyak == 0.0 and steps // cfg.target_update_steps > (steps - n) // cfg.target_update_steps:
            self.target.copy_from(self.online)
        if any(lr.finished for lr in self.learners):
            self._retire_finished()
        return ended

    def _account(self, dones, live, infos) -> list[dict[str, Any]]:
        """A log row for each episode that ended (per learner in env order, up to its budget)."""
        rows, n = [], self.cfg.num_envs
        for row_index in np.nonzero(dones & live)[0]:
            learner, i = self.learners[row_index // n], int(row_index % n)
            if learner.finished:
                continue
            episode = self.book.episode(row_index)
            row = {"episode": len(learner.log), "env": i, "return": episode["return"],
                   "outcome": str(infos["outcome"][row_index]), "length": episode["length"],
                   "mean_speed_kmh": episode["mean_speed_kmh"], "planner_fraction": episode["planner_fraction"],
                   "epsilon": epsilon_at(len(learner.log), learner.cfg), "env_steps": learner.env_steps}
            learner.log.append(row)
            checkpoint.append_log_row(learner.run_dir, row)
            every = learner.cfg.snapshot_every
            if every and len(learner.log) % every == 0:  # a rerun from an earlier checkpoint rewrites it alike
                checkpoint.save_snapshot(learner.run_dir, len(learner.log), self.model_tensors(row_index // n),
                                         learner.cfg.to_dict())
            if learner.writer is not None:
                _write_scalars(learner.writer, row)
            rows.append(row)
        return rows

    def _retire_finished(self) -> None:
        """Checkpoint the learners that have their episodes and go on with the others only."""
        keep = [k for k, lr in enumerate(self.learners) if not lr.finished]
        for k, learner in enumerate(self.learners):
            if learner.finished:
                self.save_learner(k)
        if not keep:
            self.learners = []
            return
        sim_state = self.env.unwrapped.get_state()
        kept_state = {name: np.concatenate([self._rows_of(v, k) for k in keep]) for name, v in sim_state.items()}
        old_rows = np.concatenate([np.arange(k * self.cfg.num_envs, (k + 1) * self.cfg.num_envs) for k in keep])
        adam = self._adam_slots()
        self.learners = [self.learners[k] for k in keep]
        self.online, self.target = self.online.keep(keep), self.target.keep(keep)
        self.optimizer = make_optimizer(self.online, self.cfg)
        self._load_adam_slots({name: values if name == "step" else [v[keep] for v in values]
                               for name, values in adam.items()})
        self.env.close()
        self.env = make_env(self.cfg, self.cfg.num_envs * len(keep))
        self.obs, self.infos = self.env.set_state(kept_state)
        self.book.keep(old_rows)

    # -- state as named arrays (checkpoints, resume) ---------------------------------------
    def _adam_slots(self) -> dict[str, list[torch.Tensor]]:
        """Adam's moments per stacked parameter (all learners), and its step count."""
        state = self.optimizer.state
        params = self.online.parameters
        if not all(p in state for p in params):
            return {}
        return {slot: [state[p][slot] for p in params] for slot in ("exp_avg", "exp_avg_sq", "step")}

    def _load_adam_slots(self, slots: dict[str, list[torch.Tensor]]) -> None:
        if not slots:
            return
        for i, p in enumerate(self.online.parameters):
            self.optimizer.state[p] = {name: values[i].clone() for name, values in slots.items()}

    def state_arrays(self, k: int) -> dict[str, np.ndarray]:
        """Everything learner k's future depends on, as named arrays (with :meth:`model_tensors`).
        A finished learner has no future: its replay buffer (GBs) is left out of its last checkpoint."""
        learner = self.learners[k]
        arrays = {f"target.{name}": v.numpy() for name, v in self.target.state_dict(k).items()}
        for slot, values in self._adam_slots().items():
            for i, v in enumerate(values):
                arrays[f"adam.{i}.{slot}"] = (v if slot == "step" else v[k]).detach().numpy().copy()
        if not learner.finished:
            arrays.update(learner.replay.state_arrays())
        arrays.update({name: self._rows_of(v, k) for name, v in self.env.unwrapped.get_state().items()})
        for name, field_name in _BOOK_ARRAYS.items():
            arrays[f"episode.{name}"] = self._rows_of(getattr(self.book, field_name), k)
        arrays["counters"] = np.array([self.vector_steps, self.updates, learner.env_steps], dtype=np.int64)
        arrays["pending_updates"] = np.array([self.pending_updates])
        arrays["rng"] = _generator_words(learner.rng)
        arrays.update(_log_arrays(learner.log))
        return arrays

    def load_state_arrays(self, k: int, model: dict[str, torch.Tensor], arrays: dict[str, np.ndarray]) -> None:
        """Restore learner k from its model tensors and :meth:`state_arrays`. Learners of one stack are
        at one vector step: the first one loaded sets it, the others must match."""
        learner, step = self.learners[k], tuple(int(v) for v in arrays["counters"][:2])
        if k == 0:
            self.vector_steps, self.updates = step
            self.pending_updates = float(arrays["pending_updates"][0])
        elif step != (self.vector_steps, self.updates):
            raise ValueError(f"{learner.run_dir}: learners resumed together must be at the same vector step, "
                             f"got {step} and {(self.vector_steps, self.updates)}")
        self.online.load_state_dict(k, model)
        self.target.load_state_dict(k, {name[len("target."):]: torch.from_numpy(v)
                                        for name, v in arrays.items() if name.startswith("target.")})
        if "adam.0.step" in arrays:
            for i, p in enumerate(self.online.parameters):
                slots = self.optimizer.state.setdefault(p, {})
                for slot in ("exp_avg", "exp_avg_sq"):
                    moments = slots.setdefault(slot, torch.zeros_like(p.detach()))
                    moments[k] = torch.from_numpy(arrays[f"adam.{i}.{slot}"])
                slots["step"] = torch.from_numpy(arrays[f"adam.{i}.step"]).clone()
        learner.replay.load_state_arrays(arrays)
        learner.env_steps = int(arrays["counters"][2])
        learner.rng.bit_generator.state = _generator_state(arrays["rng"])
        learner.log = _log_rows(arrays)
        sim_state = self.env.unwrapped.get_state()
        for name, value in sim_state.items():
            self._rows_of(value, k)[...] = arrays[name]
        self.obs, self.infos = self.env.set_state(sim_state)
        for name, field_name in _BOOK_ARRAYS.items():
            self._rows_of(getattr(self.book, field_name), k)[...] = arrays[f"episode.{name}"]

    def model_tensors(self, k: int) -> dict[str, torch.Tensor]:
        return self.online.state_dict(k)

    def save_learner(self, k: int) -> None:
        learner = self.learners[k]
        checkpoint.save_checkpoint(learner.run_dir, self.model_tensors(k), self.state_arrays(k), learner.cfg.to_dict())

    def save(self) -> None:
        for k in range(self.n_learners):
            self.save_learner(k)


# checkpoint names of the episode book's arrays
_BOOK_ARRAYS = {"starting": "starting", "ep_return": "ret", "ep_speed": "speed", "ep_length": "length",
                "ep_planner": "planner"}


def _check_group(cfgs: Sequence[DQNConfig]) -> None:
    if not cfgs:
        raise ValueError("training needs at least one learner")
    shared = [dataclasses.replace(c, seed=0) for c in cfgs]
    if any(s != shared[0] for s in shared):
        raise ValueError("learners trained together must differ only by seed")
    seeds = [c.seed for c in cfgs]
    if len(set(seeds)) != len(seeds):
        raise ValueError(f"learners trained together need distinct seeds, got {seeds}")


def _generator_words(rng: np.random.Generator) -> np.ndarray:
    """A PCG64 generator's state as six uint64 words (its 128-bit state and increment split in two)."""
    s = rng.bit_generator.state
    mask = (1 << 64) - 1
    return np.array([s["state"]["state"] >> 64, s["state"]["state"] & mask, s["state"]["inc"] >> 64,
                     s["state"]["inc"] & mask, s["has_uint32"], s["uinteger"]], dtype=np.uint64)


def _generator_state(words: np.ndarray) -> dict[str, Any]:
    w = [int(x) for x in words]
    return {"bit_generator": "PCG64", "state": {"state": (w[0] << 64) | w[1], "inc": (w[2] << 64) | w[3]},
            "has_uint32": w[4], "uinteger": w[5]}


_LOG_DTYPES = {"episode": np.int64, "env": np.int64, "return": np.float64, "length": np.int64,
               "mean_speed_kmh": np.float64, "planner_fraction": np.float64, "epsilon": np.float64,
               "env_steps": np.int64}


def _log_arrays(log: list[dict[str, Any]]) -> dict[str, np.ndarray]:
    arrays = {f"log.{k}": np.array([r[k] for r in log], dtype=t) for k, t in _LOG_DTYPES.items()}
    arrays["log.outcome"] = np.array([OUTCOME_NAMES.index(r["outcome"]) for r in log], dtype=np.int8)
    return arrays


def _log_rows(arrays: dict[str, np.ndarray]) -> list[dict[str, Any]]:
    columns = {k: arrays[f"log.{k}"].tolist() for k in _LOG_DTYPES}
    outcomes = [OUTCOME_NAMES[c] for c in arrays["log.outcome"].tolist()]
    return [{k: (outcomes[i] if k == "outcome" else columns[k][i]) for k in LOG_FIELDS} for i in range(len(outcomes))]


def _tensorboard(run_dir: Path, purge_step: int):
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:  # tensorboard is an optional extra
        return None
    return SummaryWriter(str(run_dir / "tensorboard"), purge_step=purge_step or None)


def _write_scalars(writer, row: dict[str, Any]) -> None:
    for key in ("return", "length", "mean_speed_kmh", "planner_fraction", "epsilon"):
        writer.add_scalar(f"episode/{key}", row[key], row["episode"])
    writer.add_scalar("episode/collision", row["outcome"] == "collision", row["episode"])


class _Interrupt:
    """Turns Ctrl-C / SIGTERM into a request to stop at the end of the current step, so the
    checkpoint written on the way out is consistent."""

    def __init__(self):
        self.requested = False

    def _handle(self, signum, frame):
        self.requested = True

    def __enter__(self):
        self._old = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
        try:
            for s in self._old:
                signal.signal(s, self._handle)
        except ValueError:  # not the main thread: signals stay as they were
            self._old = {}
        return self

    def __exit__(self, *exc):
        for s, h in self._old.items():
            signal.signal(s, h)
        return False


# ---- entry points ------------------------------------------------------------------------
def available_memory_bytes() -> int | None:
    """MemAvailable of /proc/meminfo (Linux), else None (no check)."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return None


def check_memory(cfg: DQNConfig, n_learners: int, available: int | None = None) -> None:
    """Refuse, before any work, more learners than their full replay buffers fit in memory."""
    available = available_memory_bytes() if available is None else available
    each = ReplayBuffer.bytes_needed(cfg.buffer_size, cfg.num_envs, cfg.obs_size, cfg.prioritized_replay)
    if available is not None and n_learners * each > available:
        raise ValueError(f"{n_learners} learner(s) with buffer_size={cfg.buffer_size:,} need "
                         f"{n_learners * each / 2**30:.1f} GiB of replay memory, but {available / 2**30:.1f} GiB "
                         "are available; train fewer seeds at once or lower buffer_size")


def train_seeds(cfgs: Sequence[DQNConfig], run_dirs: Sequence[str | Path], *, progress: bool = True,
                on_progress: Callable[[dict[str, float]], None] | None = None) -> list[list[dict[str, Any]]]:
    """Train (or resume) learners that differ only by seed, stacked in this process; returns their logs.

    Finished runs are left as they are. Learners resumed at different vector steps (a crash that
    fell between two learners' checkpoint writes) train as separate stacks, one after the other.
    Each learner's checkpoint is read only when its stack starts, one at a time."""
    _check_group(cfgs)
    run_dirs = [Path(d) for d in run_dirs]
    for cfg, d in zip(cfgs, run_dirs, strict=True):
        d.mkdir(parents=True, exist_ok=True)
        checkpoint.remove_partial_checkpoints(d)
        checkpoint.check_run_config(d, cfg.to_dict(), normal=_normal_config)
    check_memory(cfgs[0], len(cfgs))
    state_dirs = [checkpoint.state_dir_of(d) for d in run_dirs]
    logs: dict[int, list[dict[str, Any]]] = {}
    logged = [0] * len(cfgs)  # episodes each learner has so far (for progress reports)
    groups: dict[tuple, list[int]] = {}
    for k, state_dir in enumerate(state_dirs):
        if state_dir is None:
            groups.setdefault((0, 0, False), []).append(k)
            continue
        head = checkpoint.read_state_arrays(state_dir, prefixes=("counters", "log."))
        logged[k] = len(head["log.episode"])
        if logged[k] >= cfgs[k].episodes:  # finished: nothing to train
            logs[k] = _log_rows(head)
            if not (run_dirs[k] / "episodes.csv").is_file() or read_log(run_dirs[k]) != logs[k]:
                checkpoint.write_log_csv(run_dirs[k], logs[k])  # the checkpoint's log is the true one
        else:
            groups.setdefault((*(int(v) for v in head["counters"][:2]), True), []).append(k)
    steps_before = 0
    for (*_, resumed), members in groups.items():
        report = None
        if on_progress is not None:  # totals over all of this call's learners, not just this stack's
            others = sum(logged[k] for k in range(len(cfgs)) if k not in members)

            def report(fields, others=others, base=steps_before):
                on_progress({**fields, "episodes": fields["episodes"] + others,
                             "env_steps": fields["env_steps"] + base})
        trainer = Trainer([cfgs[k] for k in members], [run_dirs[k] for k in members], progress=progress,
                          on_progress=report)
        if resumed:
            for i, k in enumerate(members):
                model, arrays, _ = checkpoint.read_state(state_dirs[k])
                trainer.load_state_arrays(i, model, arrays)
                del model, arrays
        for k, log in zip(members, trainer.run(), strict=True):
            logs[k] = log
            logged[k] = len(log)
        steps_before += Trainer.total_env_steps(trainer.started)
    if on_progress is not None:
        on_progress({"episodes": sum(logged), "env_steps": steps_before, "steps_s": 0.0})
    return [logs[k] for k in range(len(cfgs))]


def _normal_config(saved: dict[str, Any]) -> dict[str, Any]:
    """A saved config as this version writes it: fields added since take their defaults."""
    try:
        return DQNConfig.from_dict(saved).to_dict()
    except (TypeError, ValueError):
        return saved


def train(cfg: DQNConfig, run_dir: str | Path, *, progress: bool = True) -> list[dict[str, Any]]:
    """Train (or resume) one agent in ``run_dir``; returns the episode log."""
    return train_seeds([cfg], [run_dir], progress=progress)[0]


def load_model(checkpoint_path: str | Path) -> tuple[nn.Sequential, DQNConfig]:
    """The Q-network and config stored by a training run; never executes code from the file."""
    tensors, config, path = checkpoint.read_model(checkpoint_path)
    try:
        cfg = DQNConfig.from_dict(config)
    except (ValueError, TypeError) as err:
        raise checkpoint.CheckpointError(f"{path}: config metadata is not a valid DQNConfig ({err})") from None
    expected = network_shapes(cfg)  # checked before anything is built: a config may claim a huge network
    found = {k: tuple(v.shape) for k, v in tensors.items()}
    if found != expected:
        wrong = sorted(k for k in set(found) | set(expected) if found.get(k) != expected.get(k))[:4]
        details = ", ".join(f"{k}: file {found.get(k)}, config {expected.get(k)}" for k in wrong)
        raise checkpoint.CheckpointError(f"{path}: weights do not fit the network its config describes ({details})")
    bad = [k for k, v in tensors.items() if not torch.isfinite(v).all()]
    if bad:
        raise checkpoint.CheckpointError(f"{path}: non-finite weights (NaN or inf) in {', '.join(sorted(bad))}: "
                                         "the run diverged; retrain or use an earlier checkpoint")
    net = q_network(cfg.obs_size, cfg.n_actions, cfg.hidden_sizes, cfg.dueling)
    net.load_state_dict(tensors)
    net.eval()
    return net, cfg


def network_shapes(cfg: DQNConfig) -> dict[str, tuple[int, ...]]:
    """The tensor shapes of :func:`q_network` for ``cfg``, computed without building it."""
    sizes = [cfg.obs_size, *cfg.hidden_sizes, cfg.n_actions + int(cfg.dueling)]
    shapes = {}
    for i, (a, b) in enumerate(zip(sizes, sizes[1:], strict=False)):
        shapes[f"{2 * i}.weight"], shapes[f"{2 * i}.bias"] = (b, a), (b,)
    return shapes


def seed_dirs(out: str | Path, seeds: Sequence[int]) -> list[Path]:
    """``RUN_DIR/seed<s>/`` of a multi-seed run: each a run directory of its own."""
    return [Path(out) / f"seed{s}" for s in seeds]
