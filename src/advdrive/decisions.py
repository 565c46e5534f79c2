"""One decision per ``steps`` simulator steps (action repeat), for agents whose credit assignment
suffers at 16 ms per decision. Sits outside :class:`advdrive.options.VectorSingleStepOptions`, so a
chosen option asks its planner again at every simulator step of the decision (the planner sees each
new state); a primitive is held.

Episodes keep exact boundaries. A row whose episode ends part way through a decision takes no
further simulator steps in it: the batched env steps every row, so the row's state right after its
terminal step is copied and put back at the end of the decision, and its reward is the sum up to
and including the terminal step. The next decision of that row is Gymnasium's NEXT_STEP autoreset:
one simulator step that starts the new episode (reward 0, the action ignored), and the row is put
back to that first state again, so every episode's first decision is taken at its step 0, and the
decisions of an episode fall at its steps 0, k, 2k, ... (as :class:`advdrive.agents.GreedyAgent`
decides when testing).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.vector import VectorEnv, VectorWrapper

from .sim.layout import PENDING_RESET


class VectorDecisionInterval(VectorWrapper):
    """``step(actions)`` applies the actions for ``steps`` simulator steps and returns the summed
    rewards, the observation after the last of them, and the flags of the episode ends within."""

    def __init__(self, env: VectorEnv, steps: int):
        super().__init__(env)
        if steps < 1:
            raise ValueError(f"a decision spans at least 1 simulator step, got {steps}")
        self.steps = int(steps)

    def step(self, actions):
        sim = self.env.unwrapped.sim
        n = self.num_envs
        resetting = sim.counters[:, PENDING_RESET] != 0  # this decision is the row's autoreset
        total = np.zeros(n)
        terminated, truncated = np.zeros(n, bool), np.zeros(n, bool)
        held = np.zeros(n, dtype=bool)  # rows already finished for this decision
        saved: list[tuple[np.ndarray, Any, Any]] = []  # (rows, their sim state, their outputs)
        for j in range(self.steps):
            obs, rewards, term, trunc, infos = self.env.step(actions)
            active = ~held
            total[active] += rewards[active]
            ended = active & (term | trunc)
            terminated |= ended & term
            truncated |= ended & trunc
            done_now = ended | (resetting & active)  # episode ends, or the autoreset step itself
            if done_now.any() and j < self.steps - 1:
                rows = np.nonzero(done_now)[0]
                saved.append((rows, sim.copy_rows(rows), (obs[rows].copy(), _rows_of(infos, rows))))
            held |= done_now
        for rows, state, _ in saved:
            sim.put_rows(rows, state)
        for rows, _, (row_obs, row_infos) in saved:  # the outputs of each row at the moment it was held
            obs[rows] = row_obs
            _put_rows(infos, rows, row_infos)
        if hasattr(self.env, "remember"):  # the options wrapper plans from what the agent now sees
            self.env.remember(obs, infos)
        return obs, total, terminated, truncated, infos

    def __getattr__(self, name: str) -> Any:
        if name.startswith("_"):
            raise AttributeError(name)
        return getattr(self.env, name)


def _rows_of(infos: dict, rows: np.ndarray) -> dict:
    return {k: (_rows_of(v, rows) if isinstance(v, dict) else np.array(v[rows], copy=True)) for k, v in infos.items()}


def _put_rows(infos: dict, rows: np.ndarray, values: dict) -> None:
    for k, v in values.items():
        if isinstance(v, dict):
            _put_rows(infos[k], rows, v)
        else:
            infos[k][rows] = v
