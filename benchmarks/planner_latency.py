"""Planner latency: wall time per decision of each planner in ``advdrive.planners``.

For every planner found (P1, P2, P3; each imported on its own, so a missing one is skipped) this
drives the default task (adversaries on) with the planner's own decisions and times its calls:

* one env: ``planner(obs, info)`` on a ``gym.make`` env, median and p99 over ``--calls`` calls;
* a batch: ``planner.batch(obs, infos)`` on a vector env of ``--batch`` envs, divided by the batch
  size, median and p99 over ``--batch-calls`` calls.

The env step is outside the timed region. A warm-up call first compiles (or loads from numba's
cache) whatever the planner jits. Usage: ``python benchmarks/planner_latency.py [--calls 1000]``.
"""

from __future__ import annotations

import argparse
import importlib
import time

import gymnasium as gym
import numpy as np

import advdrive


def find_planners() -> dict[str, type]:
    found = {}
    for name in ("P1", "P2", "P3"):
        try:
            found[name] = getattr(importlib.import_module("advdrive.planners"), name)
        except (ImportError, AttributeError):
            try:  # P3 lives in its own module, which the package may not import (yet)
                found[name] = getattr(importlib.import_module(f"advdrive.planners.{name.lower()}"), name)
            except (ImportError, AttributeError):
                pass
    return found


def time_single(cls, calls: int, seed: int) -> np.ndarray:
    env = gym.make(advdrive.ENV_ID)
    obs, info = env.reset(seed=seed)
    planner = cls(env.unwrapped.config)
    planner(obs, info)  # warm-up
    times = np.empty(calls)
    for k in range(calls):
        t0 = time.perf_counter()
        action = planner(obs, info)
        times[k] = time.perf_counter() - t0
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            obs, info = env.reset()
    env.close()
    return times


def time_batch(cls, n_envs: int, calls: int, seed: int) -> np.ndarray:
    envs = gym.make_vec(advdrive.ENV_ID, num_envs=n_envs, vectorization_mode="vector_entry_point")
    obs, infos = envs.reset(seed=seed)
    planner = cls(envs.unwrapped.config)
    planner.batch(obs, infos)  # warm-up
    times = np.empty(calls)
    for k in range(calls):
        t0 = time.perf_counter()
        actions = planner.batch(obs, infos)
        times[k] = (time.perf_counter() - t0) / n_envs
        obs, _, _, _, infos = envs.step(actions)
    envs.close()
    return times


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=1000, help="timed single-env calls per planner")
    parser.add_argument("--batch", type=int, default=64, help="envs in the batch")
    parser.add_argument("--batch-calls", type=int, default=200, help="timed batch calls per planner")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    planners = find_planners()
    if not planners:
        raise SystemExit("no planner found in advdrive.planners")
    print(f"per decision, microseconds (one env: {args.calls} calls; batch of {args.batch}: "
          f"{args.batch_calls} calls, time / {args.batch})")
    print(f"{'planner':<8} {'1 env median':>13} {'1 env p99':>10} {'batch median':>13} {'batch p99':>10}")
    for name, cls in planners.items():
        single = time_single(cls, args.calls, args.seed) * 1e6
        batch = time_batch(cls, args.batch, args.batch_calls, args.seed) * 1e6
        print(f"{name:<8} {np.median(single):>13.1f} {np.percentile(single, 99):>10.1f} "
              f"{np.median(batch):>13.1f} {np.percentile(batch, 99):>10.1f}")


if __name__ == "__main__":
    main()
