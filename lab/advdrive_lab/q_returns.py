"""How a trained agent's Q-values compare with what its greedy policy then earns (lab/notebook/learning.md,
"Diagnosis"; ``lab/scripts/q_vs_returns.py``).

Greedy episodes, in the agent's own env (its options and decision interval, as in training): at
every decision, Q(s, .) and the discounted return that followed, counted as training counts it —
a decision's reward is the sum over its simulator steps, and the discount is ``gamma`` per decision.
Reported: the bias Q(s, a) - G overall and over the last decisions before a collision; at the
decision that started each fatal lane change, how the Q-values ranked the actions and by how much; and
the action gap over all decisions (:func:`action_gaps`).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from advdrive.agents import GreedyAgent
from advdrive.envs.env import ENV_ID
from advdrive.sim.layout import SWITCH_RIGHT
from advdrive_lab.reading import before_reading


def discounted_returns(rewards: list[float], gamma: float) -> list[float]:
    """G_t = r_t + gamma G_{t+1}, one per decision of an episode."""
    g, out = 0.0, []
    for r in reversed(rewards):
        g = r + gamma * g
        out.append(g)
    return out[::-1]


def episodes_of(agent: GreedyAgent, episodes: int, seed: int, num_envs: int = 32) -> list[tuple[str, list]]:
    """(outcome, decisions) of ``episodes`` greedy episodes; a decision is (Q-values, chosen action,
    its reward, whether the ego was switching lane when it was taken)."""
    before_reading([agent], episodes, seed, "Q against returns")
    env = agent.wrap_env(gym.make_vec(ENV_ID, num_envs=num_envs, vectorization_mode="vector_entry_point",
                                      config=agent.cfg.scenario))
    obs, infos = env.reset(seed=seed)
    current: list[list] = [[] for _ in range(num_envs)]
    finished: list[tuple[str, list]] = []
    while len(finished) < episodes:
        deciding = ~env.unwrapped.autoresetting  # an autoreset is no decision of an episode
        switching = np.asarray(infos["switching"]).copy()
        obs, rewards, term, trunc, infos = env.step(agent(obs, infos))
        for i in np.nonzero(deciding)[0]:
            decision = (agent.last_q[i].copy(), int(agent.last_chosen[i]), float(rewards[i]), bool(switching[i]))
            current[i].append(decision)
            if term[i] or trunc[i]:
                finished.append((str(infos["outcome"][i]), current[i]))
                current[i] = []
    env.close()
    return finished[:episodes]


def q_against_returns(agent: GreedyAgent, episodes: int, seed: int, num_envs: int = 32) -> dict:
    bias_all, bias_before_collision, fatal = [], [], []
    finished = episodes_of(agent, episodes, seed, num_envs)
    for outcome, decisions in finished:
        returns = discounted_returns([r for _, _, r, _ in decisions], agent.cfg.gamma)
        bias = np.array([q[a] for q, a, _, _ in decisions]) - np.array(returns)
        bias_all += list(bias)
        if outcome != "collision":
            continue
        bias_before_collision += list(bias[-20:])
        starts = [t for t, (_, a, _, switching) in enumerate(decisions) if a == SWITCH_RIGHT and not switching]
        if starts:
            q = decisions[starts[-1]][0]
            order = np.argsort(-q)
            fatal.append({"decisions_before_end": len(decisions) - starts[-1], "q_switch_right": float(q[SWITCH_RIGHT]),
                          "gap_to_second": float(q[order[0]] - q[order[1]]), "q_range": float(q.max() - q.min()),
                          "return_then": float(returns[starts[-1]])})
    outcomes = [o for o, _ in finished]
    gaps = action_gaps([q for _, decisions in finished for q, _, _, _ in decisions])

    def median(key):
        return float(np.median([f[key] for f in fatal])) if fatal else None

    return {"agent": agent.cfg.agent, "decision_interval": agent.cfg.decision_interval, "gamma_per_decision":
            agent.cfg.gamma, "episodes": len(finished), "seed": seed, "collisions": outcomes.count("collision"),
            "bias_mean": float(np.mean(bias_all)),
            "bias_mean_last_20_before_collision": float(np.mean(bias_before_collision)) if bias_before_collision
            else None,
            "fatal_switches": fatal, "fatal_gap_median": median("gap_to_second"),
            "fatal_q_switch_median": median("q_switch_right"), "fatal_return_median": median("return_then"),
            **gaps}


def action_gaps(q_values: list[np.ndarray]) -> dict:
    """The action gap at the decisions taken: the best Q-value minus the second, as it is and as a share of
    the best's size (how near a greedy choice is to a coin toss: lab/notebook/single-step.md, H3)."""
    q = np.sort(np.asarray(q_values), axis=1)
    gap = q[:, -1] - q[:, -2]
    relative = gap / np.maximum(np.abs(q[:, -1]), 1e-9)
    return {"decisions": len(gap), "gap_median": float(np.median(gap)),
            "gap_relative_median": float(np.median(relative)),
            "gap_under_1pct_share": float(np.mean(relative < 0.01))}
