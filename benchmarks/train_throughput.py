"""Training throughput: aggregate env steps per second of K stacked learners in one process on one
core (K = 1, 2, 4, 8, 16), beside Stable-Baselines3's DQN with the same hyperparameters (one process,
one core) and the unstacked trainer this project had before (read from git), measured side by side
in one run; the update's arithmetic rate against one core's matrix-product rate, with where the time
of a vector step goes; and the time of one greedy decision of each agent.

    .venv/bin/python benchmarks/train_throughput.py [--quick] [--turns-only]

The K = 8 ratio is also timed in turns with SB3, a chunk of each per round (``--turns-only``: that alone, about
a minute), since this VM's speed moves by tens of % within minutes and one after the other the drift falls on
the ratio.

Every learner starts updating after ``learning_starts`` (1,000) env steps; the figures are rates over
the steps after that, so they include acting, env steps, replay sampling and updates.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.util
import json
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

import advdrive
from advdrive.agents import DQNConfig, GreedyAgent, Trainer
from advdrive.agents.networks import StackedQ, fresh_networks
from advdrive.agents.replay import ReplayBuffer, sample_stacked
from advdrive.agents.trainer import total_env_steps
from advdrive.agents.update import dqn_update

RESULTS = Path(__file__).parent / "results" / "train_throughput.json"
TURNS = RESULTS.with_name("train_throughput-turns.json")  # --turns-only
LEGACY_COMMIT = "c2f5407"  # the last commit with the one-network trainer
STACKS = (1, 2, 4, 8, 16)


def warm_trainer(cfg: DQNConfig, k: int, tmp: Path, tag: str) -> Trainer:
    """k stacked learners (seeds 0 .. k-1) stepped past their learning starts, so that every step updates."""
    trainer = Trainer([dataclasses.replace(cfg, seed=s) for s in range(k)],
                      [tmp / f"{tag}-{cfg.agent}-{cfg.train_frequency}-{k}-{s}" for s in range(k)], progress=False)
    while trainer.vector_steps * cfg.num_envs < cfg.learning_starts:
        trainer.step()
    return trainer


def ours(cfg: DQNConfig, k: int, vector_steps: int, tmp: Path) -> dict[str, float]:
    """Aggregate env steps/s and updates/s (per learner) of k stacked learners after learning starts."""
    trainer = warm_trainer(cfg, k, tmp, "stack")
    s0, u0, t0 = total_env_steps(trainer.learners), trainer.updates, time.perf_counter()
    for _ in range(vector_steps):
        trainer.step()
    dt = time.perf_counter() - t0
    return {"steps_s": (total_env_steps(trainer.learners) - s0) / dt, "updates_s": (trainer.updates - u0) / dt}


def legacy(cfg: DQNConfig, vector_steps: int, tmp: Path) -> dict[str, float] | None:
    """The one-network trainer of commit LEGACY_COMMIT, loaded from git into this package."""
    try:
        source = subprocess.run(["git", "show", f"{LEGACY_COMMIT}:src/advdrive/agents/dqn.py"], capture_output=True,
                                text=True, check=True, cwd=Path(__file__).parent).stdout
    except (OSError, subprocess.CalledProcessError):
        return None
    path = tmp / "legacy_dqn.py"
    path.write_text(source)
    spec = importlib.util.spec_from_file_location("advdrive.agents._legacy_dqn", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    try:
        spec.loader.exec_module(module)
    except ImportError as err:  # the package's modules moved since (core/, agents/ ...): its imports fail
        del sys.modules[spec.name]
        print(f"  (the previous trainer, commit {LEGACY_COMMIT}, does not load into this package: {err}; left out)")
        return None
    known = {f.name for f in __import__("dataclasses").fields(module.DQNConfig)}
    old_cfg = module.DQNConfig.from_dict({k: v for k, v in cfg.to_dict().items() if k in known})
    trainer = module.Trainer(old_cfg, tmp / f"legacy-{cfg.train_frequency}", progress=False)
    trainer.obs, trainer.infos = trainer.env.reset(seed=0)
    trainer.replay.start(trainer.obs.reshape(cfg.num_envs, -1))
    while trainer.env_steps < cfg.learning_starts:
        trainer.step()
    s0, u0, t0 = trainer.env_steps, trainer.updates, time.perf_counter()
    for _ in range(vector_steps):
        trainer.step()
    dt = time.perf_counter() - t0
    return {"steps_s": (trainer.env_steps - s0) / dt, "updates_s": (trainer.updates - u0) / dt}


def sb3_model(cfg: DQNConfig):
    """SB3's DQN with the same hyperparameters on the flat env (one env), past its learning starts."""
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
    return model


def sb3(cfg: DQNConfig, steps: int) -> float:
    model = sb3_model(cfg)
    t0 = time.perf_counter()
    model.learn(total_timesteps=steps, reset_num_timesteps=False)
    return steps / (time.perf_counter() - t0)


def in_turns(cfg: DQNConfig, k: int, rounds: int, sb3_chunk: int, vector_chunk: int, tmp: Path) -> dict[str, float]:
    """SB3 and k stacked learners timed in turns, a chunk of each per round, so that the VM's drift (its speed
    moves by tens of % within minutes here) falls on both alike: each round's ratio of the two rates, and the
    median over the rounds beside its range."""
    model, trainer = sb3_model(cfg), warm_trainer(cfg, k, tmp, "turns")
    peer, mine = [], []
    for _ in range(rounds):
        t0 = time.perf_counter()
        model.learn(total_timesteps=sb3_chunk, reset_num_timesteps=False)
        peer.append(sb3_chunk / (time.perf_counter() - t0))
        s0, t0 = total_env_steps(trainer.learners), time.perf_counter()
        for _ in range(vector_chunk):
            trainer.step()
        mine.append((total_env_steps(trainer.learners) - s0) / (time.perf_counter() - t0))
    ratios = [m / p for m, p in zip(mine, peer, strict=True)]
    return {"rounds": rounds, "sb3_steps_s": statistics.median(peer), "steps_s": statistics.median(mine),
            "ratio": statistics.median(ratios), "ratio_min": min(ratios), "ratio_max": max(ratios)}


def update_flops(cfg: DQNConfig) -> float:
    """Multiply-adds x 2 of one learner's update: online forward, target forward, backward (about
    twice a forward, the first layer's input gradient skipped)."""
    sizes = [cfg.obs_size, *cfg.hidden_sizes, cfg.n_actions]
    forward = sum(2 * cfg.batch_size * a * b for a, b in zip(sizes, sizes[1:], strict=False))
    first = 2 * cfg.batch_size * sizes[0] * sizes[1]
    return forward + forward + (2 * forward - first)


def matmul_gflops(n: int = 1024) -> float:
    """float32 matrix product on the current torch threads (the arithmetic ceiling)."""
    a = torch.rand(n, n)
    a @ a
    t0 = time.perf_counter()
    for _ in range(20):
        a @ a
    return 20 * 2 * n**3 / (time.perf_counter() - t0) / 1e9


def bare_update_ms(cfg: DQNConfig, k: int, n: int = 200) -> tuple[float, float]:
    """(update alone, sampling alone) in ms for k stacked learners on batches from filled buffers."""
    nets = fresh_networks([dataclasses.replace(cfg, seed=s) for s in range(k)])
    online, target = StackedQ.from_networks(nets), StackedQ.from_networks(nets)
    opt = torch.optim.Adam(online.parameters, lr=cfg.learning_rate, fused=True)
    replays = [ReplayBuffer(4000, cfg.num_envs, cfg.obs_size) for _ in range(k)]
    rng = np.random.default_rng(0)
    for r in replays:
        r.start(rng.random((cfg.num_envs, cfg.obs_size), dtype=np.float32))
        for _ in range(400):
            r.add(rng.integers(0, 4, cfg.num_envs), rng.random(cfg.num_envs), np.zeros(cfg.num_envs, bool),
                  np.ones(cfg.num_envs, bool), rng.random((cfg.num_envs, cfg.obs_size), dtype=np.float32))
    rngs = [np.random.default_rng(s) for s in range(k)]
    batch = sample_stacked(replays, rngs, cfg.batch_size)
    for _ in range(20):
        dqn_update(online, target, opt, batch, cfg.gamma, cfg.max_grad_norm)
    t0 = time.perf_counter()
    for _ in range(n):
        dqn_update(online, target, opt, batch, cfg.gamma, cfg.max_grad_norm)
    t1 = time.perf_counter()
    for _ in range(n):
        sample_stacked(replays, rngs, cfg.batch_size)
    t2 = time.perf_counter()
    return 1e3 * (t1 - t0) / n, 1e3 * (t2 - t1) / n


def decision_latency_us(agent: str, n: int = 300) -> tuple[float, float]:
    """Median and p99 of one greedy decision for one env (network forward + planner if chosen)."""
    from advdrive.agents import q_network

    cfg = DQNConfig(agent=agent)
    net = q_network(cfg.obs_size, cfg.n_actions, cfg.hidden_sizes)
    with torch.no_grad():  # make the planner the greedy choice: its latency is the worst case
        net[-1].bias[-1] = 100.0 if cfg.planners else 0.0
    policy = GreedyAgent(net, cfg)
    # the agent acts through its own wrappers (its options turn action 4 into the planner's suggestion)
    env = policy.wrap_env(gym.make_vec(advdrive.ENV_ID, num_envs=1, vectorization_mode="vector_entry_point"))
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
    parser.add_argument("--quick", action="store_true", help="a third of the timed steps")
    parser.add_argument("--turns-only", action="store_true", help="only the K = 8 ratio timed in turns with SB3")
    args = parser.parse_args()
    scale = 3 if args.quick else 1
    torch.set_num_threads(1)
    import numba

    numba.set_num_threads(1)
    print(f"training throughput, {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, "
          f"{platform.processor() or 'cpu'}, torch {torch.__version__}, one core (1 torch thread, 1 numba thread)")
    results: dict = {"rows": [], "legacy_commit": LEGACY_COMMIT}
    with tempfile.TemporaryDirectory() as scratch:
        tmp = Path(scratch)
        results["in_turns"] = {}
        print("\nK = 8 stacked against SB3, in turns (8 rounds of a chunk each; the median round's ratio [range])")
        for freq, sb3_chunk, vector_chunk in ((4, 1000 // scale, 60 // scale), (1, 400 // scale, 20 // scale)):
            turns = in_turns(DQNConfig(train_frequency=freq), 8, 8, sb3_chunk, vector_chunk, tmp)
            results["in_turns"][freq] = turns
            print(f"  train_frequency {freq}: SB3 {turns['sb3_steps_s']:7,.0f} env steps/s, stacked "
                  f"{turns['steps_s']:7,.0f}: {turns['ratio']:.1f}x SB3 [{turns['ratio_min']:.1f}, "
                  f"{turns['ratio_max']:.1f}]")
        if args.turns_only:
            TURNS.parent.mkdir(parents=True, exist_ok=True)
            TURNS.write_text(json.dumps(results, indent=2))
            print(f"\nwrote {TURNS}")
            return
        for freq, vector_steps, sb3_steps in ((4, 480 // scale, 4000 // scale), (1, 160 // scale, 1500 // scale)):
            cfg = DQNConfig(train_frequency=freq)
            peer = sb3(cfg, sb3_steps)
            old = legacy(cfg, vector_steps, tmp)
            print(f"\ntrain_frequency {freq} (one update per {freq} env steps), primitive agent, 8 envs per learner")
            print(f"  {'SB3 DQN (1 env)':34s} {peer:9,.0f} env steps/s")
            if old is not None:
                print(f"  {'previous trainer (one network)':34s} {old['steps_s']:9,.0f} env steps/s "
                      f"{old['steps_s'] / peer:6.1f}x SB3")
            for k in STACKS:
                row = ours(cfg, k, vector_steps, tmp)
                row.update(train_frequency=freq, learners=k, agent="primitive", sb3_steps_s=peer,
                           legacy_steps_s=None if old is None else old["steps_s"])
                results["rows"].append(row)
                print(f"  {f'stacked, K = {k:2d} learners':34s} {row['steps_s']:9,.0f} env steps/s "
                      f"{row['steps_s'] / peer:6.1f}x SB3  ({row['updates_s']:5,.0f} updates/s per learner)")
            k = 8
            row = ours(dataclasses.replace(cfg, agent="ours-p1"), k, vector_steps, tmp)
            row.update(train_frequency=freq, learners=k, agent="ours-p1", sb3_steps_s=peer)
            results["rows"].append(row)
            print(f"  {'stacked, K =  8, ours-p1':34s} {row['steps_s']:9,.0f} env steps/s "
                  f"{row['steps_s'] / peer:6.1f}x SB3")

    cfg = DQNConfig()
    flops, peak = update_flops(cfg), matmul_gflops()
    print(f"\nthe update: {flops / 1e6:.1f} MFLOP per learner (batch {cfg.batch_size}); one core's float32 matrix "
          f"product: {peak:.0f} GFLOP/s (1024^2)")
    results.update(update_mflop=flops / 1e6, matmul_gflops_1_thread=peak, bare={})
    for k in STACKS:
        update_ms, sample_ms = bare_update_ms(cfg, k)
        rate = k * flops / (update_ms / 1e3) / 1e9
        results["bare"][k] = {"update_ms": update_ms, "sample_ms": sample_ms, "gflops": rate}
        print(f"  K = {k:2d}: update {update_ms:6.2f} ms ({update_ms / k:5.2f} per learner) = {rate:5.1f} GFLOP/s "
              f"= {100 * rate / peak:4.1f}% of the matrix-product rate; sampling the K batches {sample_ms:5.2f} ms")
    row8 = next(r for r in results["rows"] if r["learners"] == 8 and r["train_frequency"] == 4
                and r["agent"] == "primitive")
    per_vector_step_ms = 1e3 * 8 * cfg.num_envs / row8["steps_s"]
    bare8 = results["bare"][8]
    updates_ms = 2 * (bare8["update_ms"] + bare8["sample_ms"])  # 8 envs / train_frequency 4 = 2 per vector step
    results["vector_step_ms_k8"] = {"total": per_vector_step_ms, "updates_and_sampling": updates_ms}
    print(f"\nwhere a vector step of K = 8 goes (train_frequency 4): {per_vector_step_ms:.2f} ms in all, of which "
          f"2 updates {2 * bare8['update_ms']:.2f} ms + sampling {2 * bare8['sample_ms']:.2f} ms; acting, the env "
          f"and bookkeeping {per_vector_step_ms - updates_ms:.2f} ms")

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
