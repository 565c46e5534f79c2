"""How a trained agent's Q-values compare with what its greedy policy then earns (issue 11, diagnosis).

Runs greedy episodes, keeps Q(s, .) at every decision and the discounted Monte Carlo return that
followed, and reports: the bias Q(s, a) - G overall and in the decisions before a collision; and at the
decision that started each fatal lane change, how the Q-values ranked the actions and by how much.

    .venv/bin/python scripts/q_vs_returns.py RUN_DIR [--episodes 300] [--seed 2000000] [--out FILE.json]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import gymnasium as gym
import numpy as np

import advdrive
from advdrive.files import write_text_atomic
from advdrive.policies import load_agent
from advdrive.sim.layout import SWITCH_RIGHT


def run(run_dir: str, episodes: int, seed: int, num_envs: int = 32) -> dict:
    agent = load_agent(run_dir)
    cfg = agent.cfg
    env = gym.make_vec(advdrive.ENV_ID, num_envs=num_envs, vectorization_mode="vector_entry_point",
                       config=cfg.scenario)
    obs, infos = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    current = [[] for _ in range(num_envs)]  # per env: (q row, chosen, reward, switching before)
    finished, starting = [], np.zeros(num_envs, bool)
    while len(finished) < episodes:
        switching = np.asarray(infos["switching"]).copy()
        actions = agent(obs, infos, rng)
        obs, rewards, term, trunc, infos = env.step(actions)
        for i in np.nonzero(~starting)[0]:
            step = (agent.last_q[i].copy(), int(agent.last_chosen[i]), float(rewards[i]), bool(switching[i]))
            current[i].append(step)
            if term[i] or trunc[i]:
                finished.append((str(infos["outcome"][i]), current[i]))
                current[i] = []
        starting = term | trunc
    env.close()
    gamma = cfg.gamma ** cfg.decision_interval if cfg.decision_interval > 1 else cfg.gamma
    bias_all, bias_before_collision, fatal = [], [], []
    for outcome, steps in finished[:episodes]:
        g, returns = 0.0, []
        for _, _, r, _ in reversed(steps):
            g = r + gamma * g
            returns.append(g)
        returns.reverse()
        q_taken = np.array([q[a] for q, a, _, _ in steps])
        bias = q_taken - np.array(returns)
        bias_all += list(bias)
        if outcome == "collision":
            bias_before_collision += list(bias[-20:])
            starts = [t for t, (_, a, _, sw) in enumerate(steps) if a == SWITCH_RIGHT and not sw]
            if starts:
                q = steps[starts[-1]][0]
                order = np.argsort(-q)
                fatal.append({"steps_before_end": len(steps) - starts[-1],
                              "q_switch_right": float(q[SWITCH_RIGHT]),
                              "gap_to_second": float(q[order[0]] - q[order[1]]),
                              "q_range": float(q.max() - q.min()), "return_then": float(returns[starts[-1]])})
    outcomes = [o for o, _ in finished[:episodes]]
    return {"run_dir": str(run_dir), "agent": cfg.agent, "episodes": episodes, "seed": seed,
            "collisions": outcomes.count("collision"),
            "bias_mean": float(np.mean(bias_all)), "bias_mean_last_20_before_collision":
                float(np.mean(bias_before_collision)) if bias_before_collision else None,
            "fatal_switches": fatal,
            "fatal_gap_median": float(np.median([f["gap_to_second"] for f in fatal])) if fatal else None,
            "fatal_q_switch_median": float(np.median([f["q_switch_right"] for f in fatal])) if fatal else None,
            "fatal_return_median": float(np.median([f["return_then"] for f in fatal])) if fatal else None}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run_dir")
    parser.add_argument("--episodes", type=int, default=300)
    parser.add_argument("--seed", type=int, default=2_000_000, help="validation seeds by default")
    parser.add_argument("--out")
    args = parser.parse_args()
    result = run(args.run_dir, args.episodes, args.seed)
    print({k: v for k, v in result.items() if k != "fatal_switches"})
    if args.out:
        write_text_atomic(Path(args.out), json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
