"""Same seed, same bits; batched envs follow exactly the single envs with the same seeds."""

import gymnasium as gym
import numpy as np

import advdrive


def _rollout(env, seed, n_steps, action_seed=0):
    rng = np.random.default_rng(action_seed)
    obs, _ = env.reset(seed=seed)
    trace = [obs.copy()]
    rewards, outcomes = [], []
    for _ in range(n_steps):
        obs, reward, terminated, truncated, info = env.step(int(rng.integers(4)))
        trace.append(obs.copy())
        rewards.append(reward)
        outcomes.append(info["outcome"])
        if terminated or truncated:
            obs, _ = env.reset()
            trace.append(obs.copy())
    return np.array(trace), np.array(rewards), outcomes


def test_same_seed_gives_bit_identical_single_env_runs():
    a = _rollout(gym.make(advdrive.ENV_ID), seed=42, n_steps=1500)
    b = _rollout(gym.make(advdrive.ENV_ID), seed=42, n_steps=1500)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1]) and a[2] == b[2]
    assert sum(o is not None for o in a[2]) >= 2, "the rollout should cross episode boundaries"


def test_different_seeds_differ():
    a = _rollout(gym.make(advdrive.ENV_ID), seed=1, n_steps=50)
    b = _rollout(gym.make(advdrive.ENV_ID), seed=2, n_steps=50)
    assert not np.array_equal(a[0][0], b[0][0])


def test_reseeding_the_same_env_repeats_it():
    env = gym.make(advdrive.ENV_ID)
    a = _rollout(env, seed=9, n_steps=300)
    b = _rollout(env, seed=9, n_steps=300)
    assert np.array_equal(a[0], b[0])


def _vector_rollout(n_envs, seed, n_steps, parallel):
    env = gym.make_vec(advdrive.ENV_ID, num_envs=n_envs, vectorization_mode="vector_entry_point", parallel=parallel)
    rng = np.random.default_rng(5)
    obs, _ = env.reset(seed=seed)
    steps = [(obs, None, None, None)]
    for _ in range(n_steps):
        actions = rng.integers(4, size=n_envs)
        obs, rewards, terminated, truncated, infos = env.step(actions)
        steps.append((obs, rewards, terminated | truncated, actions))
    return steps


def test_batched_env_is_bit_identical_to_single_envs_with_the_same_seeds():
    n_envs, seed, n_steps = 5, 100, 1200
    steps = _vector_rollout(n_envs, seed, n_steps, parallel=True)
    singles = [gym.make(advdrive.ENV_ID) for _ in range(n_envs)]
    episodes_ended = 0
    for i, env in enumerate(singles):
        obs, _ = env.reset(seed=seed + i)
        assert np.array_equal(obs, steps[0][0][i])
        done = False
        for obs_v, rewards, dones, actions in steps[1:]:
            if done:  # NEXT_STEP autoreset: this vector step was the reset
                obs, _ = env.reset()
                assert rewards[i] == 0.0 and not dones[i]
                done = False
            else:
                obs, reward, terminated, truncated, _ = env.step(int(actions[i]))
                assert reward == rewards[i]
                done = terminated or truncated
                assert done == dones[i]
                episodes_ended += done
            assert np.array_equal(obs, obs_v[i])
    assert episodes_ended >= n_envs, "the check should cover autoresets"


def test_parallel_and_serial_kernels_agree_and_repeat():
    a = _vector_rollout(16, 3, 300, parallel=True)
    b = _vector_rollout(16, 3, 300, parallel=False)
    c = _vector_rollout(16, 3, 300, parallel=True)
    for x, y, z in zip(a, b, c, strict=True):
        assert np.array_equal(x[0], y[0]) and np.array_equal(x[0], z[0])
