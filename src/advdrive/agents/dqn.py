"""DQN with single-step options (paper, sec. 3 and 4.2), readable top to bottom.

Everything that decides how the agents learn lives in this module: the hyperparameters
(:class:`DQNConfig`), the Q-network, the replay buffer, the epsilon schedule, the TD update and
the training loop. Checkpoint files are in :mod:`advdrive.agents.checkpoint`.

The three agents differ only in their action set: ``primitive`` has the 4 primitive actions,
``ours-p1`` and ``ours-p3`` one more, the planner as a single-step option
(:class:`advdrive.options.VectorSingleStepOptions`).
"""

from __future__ import annotations

import csv
import dataclasses
import difflib
import math
import signal
import time
from collections import deque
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
from ..options import VectorSingleStepOptions
from ..planners import make_planner
from ..sim.layout import N_ACTIONS

# agent name -> the planners it has as single-step options, in action order (4, 5, ...)
AGENTS: dict[str, tuple[str, ...]] = {"primitive": (), "ours-p1": ("p1",), "ours-p3": ("p3",)}
ACTION_NAMES = ("accelerate", "no action", "decelerate", "switch right")
TRAIN_SEED_BASE = 1_000_000  # training env seeds start here: far from the test seeds (10,000 + i)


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
    num_envs: int = 8  # envs stepped together to collect experience
    torch_threads: int = 1  # a 500-128-128-128 MLP on batches of 32 is fastest on one thread
    checkpoint_minutes: float = 5.0
    scenario: ScenarioConfig = field(default_factory=ScenarioConfig)

    def __post_init__(self):
        checks = {
            "agent": (self.agent in AGENTS, f"one of {sorted(AGENTS)}"),
            "episodes": (self.episodes >= 1, ">= 1"),
            "learning_rate": (0.0 < self.learning_rate <= 1.0, "in (0, 1]"),
            "buffer_size": (self.buffer_size >= self.batch_size, ">= batch_size"),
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
        }
        for name, (ok, allowed) in checks.items():
            if not ok:
                raise ValueError(f"DQNConfig.{name} must be {allowed}, got {getattr(self, name)!r}")

    @property
    def planners(self) -> tuple[str, ...]:
        return AGENTS[self.agent]

    @property
    def n_actions(self) -> int:
        return N_ACTIONS + len(self.planners)

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["hidden_sizes"] = list(self.hidden_sizes)
        d["scenario"] = self.scenario.to_dict()
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> DQNConfig:
        d = dict(d)
        known = {f.name for f in dataclasses.fields(cls)}
        for key in sorted(set(d) - known):
            close = difflib.get_close_matches(key, known, n=3)
            hint = f"did you mean {' or '.join(close)}? " if close else ""
            raise ValueError(f"unknown DQNConfig field {key!r}; {hint}allowed: {sorted(known)}")
        if "hidden_sizes" in d:
            d["hidden_sizes"] = tuple(int(h) for h in d["hidden_sizes"])
        if "scenario" in d:
            d["scenario"] = ScenarioConfig.coerce(d["scenario"])
        return cls(**d)


# ---- the network and the exploration schedule --------------------------------------------
def q_network(n_inputs: int, n_actions: int, hidden_sizes=(128, 128, 128)) -> nn.Sequential:
    """The paper's MLP: the flattened grid in, tanh hidden layers, one Q-value per action out."""
    layers: list[nn.Module] = []
    for width in hidden_sizes:
        layers += [nn.Linear(n_inputs, width), nn.Tanh()]
        n_inputs = width
    layers.append(nn.Linear(n_inputs, n_actions))
    return nn.Sequential(*layers)


def epsilon_at(episode: int, cfg: DQNConfig) -> float:
    """Linear from epsilon_start at episode 0 to epsilon_end after exploration_fraction of the
    training episodes, then constant; constant within an episode."""
    span = cfg.exploration_fraction * cfg.episodes
    frac = min(1.0, episode / span) if span > 0 else 1.0
    return cfg.epsilon_start + frac * (cfg.epsilon_end - cfg.epsilon_start)


# ---- replay ------------------------------------------------------------------------------
class ReplayBuffer:
    """Transitions of ``num_envs`` envs, each grid stored once.

    Row ``t`` holds the observation every env saw at vector step ``t`` and what followed it:
    the action, reward, whether the episode ended and whether the row is a transition at all.
    With Gymnasium's NEXT_STEP autoreset, the next observation of row ``t`` is row ``t + 1``
    of the same env; the step that resets a finished env is not a transition (``valid`` False).
    The row being written has no successor yet and is never sampled (as SB3's
    ``optimize_memory_usage``). Capacity is ``buffer_size`` transitions, rounded up to whole rows.
    """

    def __init__(self, buffer_size: int, num_envs: int, obs_size: int):
        self.rows = max(2, math.ceil(buffer_size / num_envs) + 1)
        self.obs = np.zeros((self.rows, num_envs, obs_size), dtype=np.float32)  # pages committed as filled
        self.actions = np.zeros((self.rows, num_envs), dtype=np.int64)
        self.rewards = np.zeros((self.rows, num_envs), dtype=np.float32)
        self.dones = np.zeros((self.rows, num_envs), dtype=np.bool_)
        self.valid = np.zeros((self.rows, num_envs), dtype=np.bool_)
        self.pos = 0  # the row holding the newest observation
        self.filled = 1  # rows holding data

    def start(self, obs: np.ndarray) -> None:
        self.obs[self.pos] = obs

    def add(self, actions, rewards, dones, valid, next_obs) -> None:
        p = self.pos
        self.actions[p], self.rewards[p], self.dones[p], self.valid[p] = actions, rewards, dones, valid
        self.pos = (p + 1) % self.rows
        self.filled = min(self.filled + 1, self.rows)
        self.obs[self.pos] = next_obs
        self.valid[self.pos] = False  # no successor yet

    def __len__(self) -> int:
        return int(self.valid[: self.filled].sum())

    def sample(self, batch_size: int, rng: np.random.Generator) -> dict[str, torch.Tensor]:
        """Uniform over stored transitions (invalid draws are redrawn)."""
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
        nxt = (rows + 1) % self.rows
        return {
            "obs": torch.from_numpy(self.obs[rows, envs]),
            "actions": torch.from_numpy(self.actions[rows, envs]),
            "rewards": torch.from_numpy(self.rewards[rows, envs]),
            "dones": torch.from_numpy(self.dones[rows, envs].astype(np.float32)),
            "next_obs": torch.from_numpy(self.obs[nxt, envs]),
        }

    def state_arrays(self) -> dict[str, np.ndarray]:
        n = self.filled
        return {"replay.obs": self.obs[:n], "replay.actions": self.actions[:n], "replay.rewards": self.rewards[:n],
                "replay.dones": self.dones[:n], "replay.valid": self.valid[:n],
                "replay.cursor": np.array([self.pos, self.filled], dtype=np.int64)}

    def load_state_arrays(self, arrays: dict[str, np.ndarray]) -> None:
        self.pos, self.filled = (int(v) for v in arrays["replay.cursor"])
        n = self.filled
        for name in ("obs", "actions", "rewards", "dones", "valid"):
            getattr(self, name)[:n] = arrays[f"replay.{name}"]


# ---- the update --------------------------------------------------------------------------
def td_targets(target_net: nn.Module, batch: dict[str, torch.Tensor], gamma: float) -> torch.Tensor:
    """r + gamma * max_a' Q_target(s', a'), with no bootstrap past the end of an episode."""
    with torch.no_grad():
        next_q = target_net(batch["next_obs"]).max(dim=1).values
    return batch["rewards"] + gamma * (1.0 - batch["dones"]) * next_q


def dqn_update(q_net: nn.Module, target_net: nn.Module, optimizer: torch.optim.Optimizer,
               batch: dict[str, torch.Tensor], gamma: float, max_grad_norm: float) -> torch.Tensor:
    """One gradient step on the Huber loss between Q(s, a) and the TD target."""
    q_taken = q_net(batch["obs"]).gather(1, batch["actions"].unsqueeze(1)).squeeze(1)
    loss = F.smooth_l1_loss(q_taken, td_targets(target_net, batch, gamma))
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    nn.utils.clip_grad_norm_(q_net.parameters(), max_grad_norm)
    optimizer.step()
    return loss.detach()


def make_optimizer(q_net: nn.Module, cfg: DQNConfig) -> torch.optim.Optimizer:
    return torch.optim.Adam(q_net.parameters(), lr=cfg.learning_rate, fused=True)


def make_env(cfg: DQNConfig, num_envs: int | None = None):
    """The batched env the agent acts in: options wrap it when the agent has planners."""
    env = gym.make_vec(ENV_ID, num_envs=num_envs or cfg.num_envs, vectorization_mode="vector_entry_point",
                       config=cfg.scenario, vehicle_list=bool(cfg.planners), parallel=False)  # tiny batch: one thread
    if cfg.planners:
        env = VectorSingleStepOptions(env, [make_planner(name, cfg.scenario) for name in cfg.planners])
    return env


# ---- training ----------------------------------------------------------------------------
LOG_FIELDS = ("episode", "env", "return", "outcome", "length", "mean_speed_kmh", "planner_fraction",
              "epsilon", "env_steps")


class Trainer:
    """Training state and loop. ``run()`` resumes from ``run_dir``'s checkpoint if there is one."""

    def __init__(self, cfg: DQNConfig, run_dir: str | Path, *, progress: bool = True):
        from . import checkpoint  # the file format lives apart from the algorithm

        self.cfg, self.run_dir, self.progress = cfg, Path(run_dir), progress
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self._ckpt = checkpoint
        torch.set_num_threads(cfg.torch_threads)
        torch.manual_seed(cfg.seed)
        self.env = make_env(cfg)
        self.sim = self.env.unwrapped.sim
        obs_size = int(np.prod(cfg.scenario.grid_shape))
        self.q_net = q_network(obs_size, cfg.n_actions, cfg.hidden_sizes)
        self.target_net = q_network(obs_size, cfg.n_actions, cfg.hidden_sizes)
        self.target_net.load_state_dict(self.q_net.state_dict())
        self.optimizer = make_optimizer(self.q_net, cfg)
        self.replay = ReplayBuffer(cfg.buffer_size, cfg.num_envs, obs_size)
        self.rng = np.random.default_rng(cfg.seed)
        self.env_steps = 0
        self.updates = 0
        self.pending_updates = 0.0
        self.log: list[dict[str, Any]] = []
        n = cfg.num_envs
        self.starting = np.zeros(n, dtype=bool)  # this env's next step is its autoreset
        self.ep_return, self.ep_speed = np.zeros(n), np.zeros(n)
        self.ep_length, self.ep_planner = np.zeros(n, dtype=np.int64), np.zeros(n, dtype=np.int64)
        self.obs = self.infos = None

    # -- acting ---------------------------------------------------------------------------
    def act(self, obs: np.ndarray) -> np.ndarray:
        """Epsilon-greedy over the agent's actions (primitives and options alike)."""
        n = len(obs)
        with torch.inference_mode():
            greedy = self.q_net(torch.from_numpy(obs.reshape(n, -1))).argmax(dim=1).numpy()
        eps = epsilon_at(len(self.log), self.cfg)
        explore = self.rng.random(n) < eps
        randoms = self.rng.integers(0, self.cfg.n_actions, size=n)
        return np.where(explore, randoms, greedy).astype(np.int64)

    # -- the loop -------------------------------------------------------------------------
    def run(self) -> list[dict[str, Any]]:
        cfg = self.cfg
        resumed = self._ckpt.load_training_state(self)
        if resumed and len(self.log) >= cfg.episodes:  # finished before: nothing to do or rewrite
            self.env.close()
            return self.log
        if not resumed:
            self.obs, self.infos = self.env.reset(seed=TRAIN_SEED_BASE + cfg.seed * cfg.num_envs)
            self.replay.start(self.obs.reshape(cfg.num_envs, -1))
        self._ckpt.write_log_csv(self.run_dir, self.log)
        writer = _tensorboard(self.run_dir, len(self.log))
        bar = tqdm(total=cfg.episodes, initial=len(self.log), desc=cfg.agent, unit="ep", disable=not self.progress)
        recent: deque = deque((row for row in self.log[-50:]), maxlen=50)
        last_save, t0, steps0 = time.monotonic(), time.monotonic(), self.env_steps
        interrupted = _Interrupt()
        with interrupted:
            while len(self.log) < cfg.episodes and not interrupted.requested:
                ended = self.step()
                for row in ended:
                    recent.append(row)
                    bar.update(1)
                    if writer is not None:
                        for key in ("return", "length", "mean_speed_kmh", "planner_fraction", "epsilon"):
                            writer.add_scalar(f"episode/{key}", row[key], row["episode"])
                        writer.add_scalar("episode/collision", row["outcome"] == "collision", row["episode"])
                if ended and not bar.disable:  # the figures only change when an episode ends
                    rate = (self.env_steps - steps0) / max(time.monotonic() - t0, 1e-9)
                    bar.set_postfix(collision50=f"{sum(r['outcome'] == 'collision' for r in recent) / len(recent):.0%}",
                                    reward50=f"{np.mean([r['return'] for r in recent]):.2f}",
                                    steps_s=f"{rate:,.0f}", refresh=False)
                if time.monotonic() - last_save > 60.0 * cfg.checkpoint_minutes:
                    self._ckpt.save_training_state(self)
                    last_save = time.monotonic()
        bar.close()
        self._ckpt.save_training_state(self)
        if writer is not None:
            writer.close()
        self.env.close()
        if interrupted.requested:
            raise KeyboardInterrupt("training interrupted; checkpoint saved, rerun the same command to resume")
        return self.log

    def step(self) -> list[dict[str, Any]]:
        """One vector step: act, store, learn; returns the log rows of episodes that ended."""
        cfg = self.cfg
        actions = self.act(self.obs)
        obs, rewards, terminated, truncated, infos = self.env.step(actions)
        dones = terminated | truncated
        live = ~self.starting  # envs whose step was a real transition (not an autoreset)
        self.replay.add(actions, rewards, dones, live, obs.reshape(cfg.num_envs, -1))
        n_live = int(live.sum())
        self.env_steps += n_live
        rows = self._account(actions, rewards, dones, live, infos)
        self.starting = dones
        self.obs, self.infos = obs, infos
        if self.env_steps >= cfg.learning_starts:
            self.pending_updates += n_live / cfg.train_frequency
            while self.pending_updates >= 1.0:
                batch = self.replay.sample(cfg.batch_size, self.rng)
                dqn_update(self.q_net, self.target_net, self.optimizer, batch, cfg.gamma, cfg.max_grad_norm)
                self.pending_updates -= 1.0
                self.updates += 1
        if self.env_steps // cfg.target_update_steps > (self.env_steps - n_live) // cfg.target_update_steps:
            self.target_net.load_state_dict(self.q_net.state_dict())
        return rows

    def _account(self, actions, rewards, dones, live, infos) -> list[dict[str, Any]]:
        """Per-episode sums; a log row for each episode that ended (in env order, up to the budget)."""
        self.ep_return[live] += rewards[live]
        self.ep_speed[live] += infos["speed_kmh"][live]
        self.ep_length[live] += 1
        self.ep_planner[live] += actions[live] >= N_ACTIONS
        rows = []
        for i in np.nonzero(dones & live)[0]:
            if len(self.log) >= self.cfg.episodes:
                break
            length = int(self.ep_length[i])
            row = {"episode": len(self.log), "env": int(i), "return": float(self.ep_return[i]),
                   "outcome": str(infos["outcome"][i]), "length": length,
                   "mean_speed_kmh": float(self.ep_speed[i] / length),
                   "planner_fraction": float(self.ep_planner[i] / length),
                   "epsilon": epsilon_at(len(self.log), self.cfg), "env_steps": self.env_steps}
            self.log.append(row)
            self._ckpt.append_log_row(self.run_dir, row)
            rows.append(row)
        self.ep_return[dones], self.ep_speed[dones], self.ep_length[dones], self.ep_planner[dones] = 0, 0, 0, 0
        return rows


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


def _tensorboard(run_dir: Path, purge_step: int):
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:  # tensorboard is an optional extra
        return None
    return SummaryWriter(str(run_dir / "tensorboard"), purge_step=purge_step or None)


def train(cfg: DQNConfig, run_dir: str | Path, *, progress: bool = True) -> list[dict[str, Any]]:
    """Train (or resume) one agent in ``run_dir``; returns the episode log."""
    return Trainer(cfg, run_dir, progress=progress).run()


def read_log(run_dir: str | Path) -> list[dict[str, Any]]:
    """The episode log of a run, typed."""
    types = {"episode": int, "env": int, "return": float, "outcome": str, "length": int, "mean_speed_kmh": float,
             "planner_fraction": float, "epsilon": float, "env_steps": int}
    with open(Path(run_dir) / "episodes.csv", newline="") as f:
        return [{k: types[k](v) for k, v in row.items()} for row in csv.DictReader(f)]
