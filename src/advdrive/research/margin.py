"""A margin on the committed action (issue 19, H18): the greedy policy starts a lane change of its own only where
switch right beats every other action by ``margin`` Q-units. A lane change cannot be undone once started
(docs/simulator.md), and at one decision per 16 ms a policy re-reads a slowly changing scene many times, so a
switch whose value only just tops the others is taken at the first step noise lifts it over them. The margin is
a rule on a trained network, not a change to training; it leaves the planners' suggestions (the options) and
every decision during a lane change already running as they were."""

from __future__ import annotations

import numpy as np

from ..agents import GreedyAgent
from ..sim.layout import SWITCH_RIGHT


class SwitchMarginAgent(GreedyAgent):
    """Greedy agents whose own switch right is handicapped by ``margins[k]`` in network block ``k``.

    ``SwitchMarginAgent.of(agent, [0, 1, 2])`` is one agent three times over, at margins 0, 1 and 2, for
    :func:`advdrive.evaluation.run_episodes_together` (which gives each block the same episodes)."""

    def __init__(self, q_nets, cfg, margins, names=None, run_dirs=None):
        super().__init__(q_nets, cfg, names=names, run_dirs=run_dirs)
        self.margins = np.asarray(margins, dtype=np.float32)
        if self.margins.shape != (len(self.q_nets),) or not np.all(np.isfinite(self.margins) & (self.margins >= 0)):
            raise ValueError(f"one finite margin >= 0 per network is needed ({len(self.q_nets)}), got {margins!r}")

    @classmethod
    def of(cls, agent: GreedyAgent, margins: list[float]) -> SwitchMarginAgent:
        names = [f"{agent.name} margin {m:g}" for m in margins]
        return cls([agent.q_net] * len(margins), agent.cfg, margins, names, [agent.run_dirs[0]] * len(margins))

    def stacked_with(self, others: list[GreedyAgent]) -> SwitchMarginAgent:
        bad = [o for o in others if not isinstance(o, SwitchMarginAgent) or not self.acts_like(o)]
        if bad:
            raise ValueError("margin agents evaluated together must all be margin agents of one config")
        every = [self, *others]
        return SwitchMarginAgent([n for a in every for n in a.q_nets], self.cfg,
                                 np.concatenate([a.margins for a in every]),
                                 [n for a in every for n in a.names], [d for a in every for d in a.run_dirs])

    def __call__(self, obs: np.ndarray, infos: dict, rng: np.random.Generator | None = None) -> np.ndarray:
        q = self.q_values(obs)
        handicap = np.repeat(self.margins, len(obs) // len(self.q_nets))
        switching = np.asarray(infos.get("switching", np.zeros(len(obs), dtype=bool)), dtype=bool)
        acting = q.copy()
        acting[:, SWITCH_RIGHT] -= np.where(switching, 0.0, handicap)  # a change under way is not a new one
        self.last_q = q
        self.last_chosen = acting.argmax(axis=1).astype(np.int64)
        return self.last_chosen
