"""Training throughput: env steps per second of our DQN against Stable-Baselines3's DQN with the
same hyperparameters on our env, measured side by side in one run, plus the arithmetic rate of
our update against this machine's float32 matrix-product rate, and the time of one greedy
decision of each agent (network, plus the planner for ours-p1 / ours-p3).

    .venv/bin/python benchmarks/train_throughput.py [--steps 6000] [--quick]

Both learners start updating after ``learning_starts`` (1,000) env steps; the figure is the rate
over the steps after that, so it includes acting, env steps, replay and updates.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

import advdrive
from advdrive.agents import DQNConfig, Trainer
from advdrive.agents.policy import GreedyAgent

RESULTS = Path(__file__).parent / "results" / "train_throughput.json"


def ours_steps_per_s(cfg: DQNConfig, steps: int, tmp: Path) -> tuple[float, float]:
    """(env steps/s after learning starts, updates/s over the same window)."""
    trainer = Trainer(cfg, tmp / f"{cfg.agent}-{cfg.train_frequency}-{cfg.num_envs}", progress=False)
    trainer.obs, trainer.infos = trainer.env.reset(seed=0)
    trainer.replay.start(trainer.obs.reshape(cfg.num_envs, -1))
    while trainer.env_steps < cfg.learning_starts:
        trainer.step()
    s0, u0, t0 = trainer.env_steps, trainer.updates, time.perf_counter()
    while trainer.env_steps < cfg.learning_starts + steps:
        trainer.step()
    dt = time.perf_counter() - t0
    return (trainer.env_steps - s0) / dt, (trainer.updates - u0) / dt


def sb3_steps_per_s(cfg: DQNConfig, steps: int) -> float:
    from stable_baselines3 import DQN

    env = gym.make(advdrive.FLAT_ENV_ID, config=cfg.scenario, vehicle_list=False)
    model = DQN("MlpPolicy", env, learning_rate=cfg.learning_rate, buffer_size=cfg.buffer_size,
                learning_starts=cfg.learning_starts, batch_size=cfg.batch_size, gamma=cfg.gamma,
                train_freq=cfg.train_frequency, gradient_steps=1, target_update_interval=cfg.target_update_steps,
                exploration_initial_eps=cfg.epsilon_start, exploration_final_eps=cfg.epsilon_end,
                exploration_fraction=0.1, max_grad_norm=cfg.max_grad_norm,
                policy_kwargs={"net_arch": list(cfg.hidden_sizes), "activation_fn": torch.nn.Tanh}, seed=0,
                device="cpu")
    model.learn(total_timesteps=cfg.learning_starts)  # warm-up, no updates yet
    t0 = time.perf_counter()
    model.learn(total_timesteps=steps, reset_num_timesteps=False)
    return steps / (time.perf_counter() - t0)


def update_flops(cfg: DQNConfig) -> float:
    """Multiply-adds x 2 of one update: online forward, target forward, backward (about twice a
    forward, the first layer's input gradient skipped)."""
    sizes = [int(np.prod(cfg.scenario.grid_shape)), *cfg.hidden_sizes, cfg.n_actions]
    forward = sum(2 * cfg.batch_size * a * b for a, b in zip(sizes, sizes[1:], strict=False))
    first = 2 * cfg.batch_size * sizes[0] * sizes[1]
    return forward + forward + (2 * forward - first)


def matmul_gflops(threads: int) -> float:
    torch.set_num_threads(threads)
    a = torch.rand(2048, 2048)
    a @ a
    t0 = time.perf_counter()
    for _ in range(10):
        a @ a
    return 10 * 2 * 2048**3 / (time.perf_counter() - t0) / 1e9


def decision_latency_us(agent: str, n: int = 300) -> tuple[float, float]:
    """Median and p99 of one greedy decision for one env (network forward + planner if chosen)."""
    from advdrive.agents import q_network

    cfg = DQNConfig(agent=agent)
    net = q_network(int(np.prod(cfg.scenario.grid_shape)), cfg.n_actions, cfg.hidden_sizes)
    with torch.no_grad():  # make the planner the greedy choice: its latency is the worst case
        net[-1].bias[-1] = 100.0 if cfg.planners else 0.0
    policy = GreedyAgent(net, cfg)
    env = gym.make_vec(advdrive.ENV_ID, num_envs=1, vectorization_mode="vector_entry_point")
    obs, infos = env.reset(seed=0)
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        actions = policy(obs, infos)
        times.append(time.perf_counter() - t0)
        obs, _, _, _, infos = env.step(actions)
    times.sort()
    return 1e6 * statistics.median(times), 1e6 * times[int(0.99 * len(times))]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--steps", type=int, default=6000, help="timed env steps after learning starts")
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args()
    steps = 1500 if args.quick else args.steps
    tmp = Path("/tmp/advdrive-train-bench")
    print(f"training throughput, {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, "
          f"{platform.processor() or 'cpu'}, torch {torch.__version__}, timed {steps:,} env steps "
          f"after {DQNConfig().learning_starts:,} learning starts")
    results: dict = {"steps": steps, "rows": []}
    for label, freq in (("one update per 4 env steps (our default)", 4), ("one update per env step", 1)):
        sb3 = sb3_steps_per_s(DQNConfig(train_frequency=freq), steps)
        print(f"  {label:42s} SB3 DQN, primitive, 1 env      {sb3:8,.0f} env steps/s")
        for agent, n_envs in (("primitive", 8), ("primitive", 1), ("ours-p1", 8), ("ours-p3", 8)):
            cfg = DQNConfig(agent=agent, train_frequency=freq, num_envs=n_envs)
            ours, updates = ours_steps_per_s(cfg, steps, tmp)
            row = {"setting": label, "train_frequency": freq, "agent": agent, "num_envs": n_envs,
                   "ours_steps_s": ours, "ours_updates_s": updates, "sb3_steps_s": sb3}
            results["rows"].append(row)
            print(f"  {label:42s} ours, {agent:9s}, {n_envs} envs  {ours:8,.0f} env steps/s, {updates:6,.0f} updates/s"
                  f"  {ours / sb3:5.1f}x SB3")
    cfg = DQNConfig()
    flops = update_flops(cfg)
    peak = matmul_gflops(2)
    best_updates = max(r["ours_updates_s"] for r in results["rows"] if r["agent"] == "primitive")
    achieved = best_updates * flops / 1e9
    results.update(update_mflop=flops / 1e6, matmul_gflops_2_threads=peak, update_gflops=achieved)
    print(f"\nupdate arithmetic: {flops / 1e6:.1f} MFLOP per update (batch {cfg.batch_size}); "
          f"{best_updates:,.0f} updates/s = {achieved:.2f} GFLOP/s = {100 * achieved / peak:.1f}% of the "
          f"float32 matrix-product rate ({peak:.0f} GFLOP/s, 2048^2, 2 threads)")
    torch.set_num_threads(1)
    print("\none greedy decision, 1 env (the planner forced to be the choice for ours-*):")
    results["decision_us"] = {}
    for agent in ("primitive", "ours-p1", "ours-p3"):
        med, p99 = decision_latency_us(agent)
        results["decision_us"][agent] = {"median": med, "p99": p99}
        print(f"  {agent:9s} median {med:7.0f} us, p99 {p99:7.0f} us  ({16_667 / med:5.0f}x under a 60 Hz step)")
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(results, indent=2))
    print(f"\nwrote {RESULTS}")


if __name__ == "__main__":
    main()
