"""A trained agent as a batch policy for evaluation, recording, explanations and human-vs-agent
comparisons: greedy actions, with an option resolved by asking its planner (exactly what
:class:`advdrive.options.VectorSingleStepOptions` does during training)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from ..planners import make_planner
from ..sim.layout import N_ACTIONS
from .dqn import ACTION_NAMES, DQNConfig, load_model


class GreedyAgent:
    """``agent(obs, infos, rng) -> primitive actions``; ``last_chosen`` holds the agent's own
    choices (option indices included) and ``last_q`` the Q-values behind them."""

    def __init__(self, q_net: torch.nn.Module, cfg: DQNConfig):
        self.q_net, self.cfg = q_net, cfg
        self.planners = [make_planner(name, cfg.scenario) for name in cfg.planners]
        self.action_names = list(ACTION_NAMES) + list(cfg.planners)
        self.last_chosen = np.zeros(0, dtype=np.int64)
        self.last_q = np.zeros((0, cfg.n_actions), dtype=np.float32)

    @classmethod
    def from_checkpoint(cls, checkpoint: str | Path, expect_agent: str | None = None) -> GreedyAgent:
        net, cfg = load_model(checkpoint)
        if expect_agent is not None and cfg.agent != expect_agent:
            raise ValueError(f"{checkpoint} holds a {cfg.agent!r} agent, not {expect_agent!r}")
        return cls(net, cfg)

    def q_values(self, obs: np.ndarray) -> np.ndarray:
        flat = np.ascontiguousarray(obs, dtype=np.float32).reshape(len(obs), -1)
        with torch.inference_mode():
            return self.q_net(torch.from_numpy(flat)).numpy()

    def __call__(self, obs: np.ndarray, infos: dict, rng: np.random.Generator | None = None) -> np.ndarray:
        self.last_q = self.q_values(obs)
        chosen = self.last_q.argmax(axis=1).astype(np.int64)
        interval = self.cfg.decision_interval
        if interval > 1 and len(self.last_chosen) == len(chosen):  # decide at episode steps 0, k, 2k, ...
            chosen = np.where(np.asarray(infos["step"]) % interval == 0, chosen, self.last_chosen)
        executed = chosen.copy()
        for k, planner in enumerate(self.planners):
            asked = chosen == N_ACTIONS + k
            if asked.any():
                executed = np.where(asked, planner.batch(obs, infos), executed)
        self.last_chosen = chosen
        return executed
