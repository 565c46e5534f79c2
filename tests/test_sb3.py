"""Users can bring their own agents: Stable-Baselines3's DQN trains on our env."""

import gymnasium as gym
import numpy as np
import pytest

import advdrive

sb3 = pytest.importorskip("stable_baselines3")


def test_sb3_dqn_trains_and_predicts_on_the_flat_env():
    env = gym.make(advdrive.FLAT_ENV_ID)
    model = sb3.DQN("MlpPolicy", env, learning_starts=100, buffer_size=2_000, batch_size=32, train_freq=1,
                    target_update_interval=100, policy_kwargs={"net_arch": [32, 32]}, seed=0, device="cpu")
    model.learn(total_timesteps=600)
    assert model.num_timesteps == 600
    assert model._n_updates > 0
    obs, _ = env.reset(seed=1)
    action, _ = model.predict(obs, deterministic=True)
    assert env.action_space.contains(int(action))
    assert np.isfinite(model.q_net(model.q_net.obs_to_tensor(obs)[0]).detach().numpy()).all()
