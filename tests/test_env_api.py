import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AsyncVectorEnv

import advdrive
from advdrive.sim import VEHICLE_DTYPE

OUR_IDS = [env_id for env_id in gym.registry if env_id.startswith("advdrive/")]


def test_the_id_is_registered():
    assert advdrive.ENV_ID in OUR_IDS


@pytest.mark.parametrize("env_id", OUR_IDS)
def test_gymnasium_check_env_passes_without_warnings(env_id):
    env = gym.make(env_id, render_mode="rgb_array").unwrapped
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env)


def test_stable_baselines3_check_env_passes_without_warnings_on_the_flat_id():
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gym.make(advdrive.FLAT_ENV_ID).unwrapped
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sb3_check_env(env, warn=True)


def test_stable_baselines3_check_env_on_the_grid_id_only_notes_the_2d_shape():
    """The paper's (5, 100) grid is 2-D, which SB3 always flags; nothing else may be flagged."""
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sb3_check_env(gym.make(advdrive.ENV_ID).unwrapped, warn=True)
    messages = [str(w.message) for w in caught]
    assert len(messages) == 1 and "unconventional shape" in messages[0], messages


def test_flat_id_is_the_grid_flattened():
    grid_env, flat_env = gym.make(advdrive.ENV_ID), gym.make(advdrive.FLAT_ENV_ID)
    grid, _ = grid_env.reset(seed=11)
    flat, _ = flat_env.reset(seed=11)
    assert flat.shape == (500,) and np.array_equal(flat, grid.reshape(-1))
    vec = gym.make_vec(advdrive.FLAT_ENV_ID, num_envs=2, vectorization_mode="vector_entry_point")
    obs, _ = vec.reset(seed=11)
    assert obs.shape == (2, 500) and np.array_equal(obs[0], flat)


def test_spaces_and_metadata(make_env):
    env = make_env()
    assert env.observation_space == gym.spaces.Box(0.0, 1.0, (5, 100), np.float32)
    assert env.action_space == gym.spaces.Discrete(4)
    assert env.metadata["render_fps"] == 60
    other = make_env()
    other.unwrapped.metadata["render_fps"] = 30
    assert env.unwrapped.metadata["render_fps"] == 60, "metadata must be per instance"


def test_info_carries_outcome_speed_lane_and_vehicle_list(make_env):
    env = make_env()
    obs, info = env.reset(seed=3)
    assert obs.shape == (5, 100) and obs.dtype == np.float32
    assert info["outcome"] is None and info["lane"] == 0 and info["speed_kmh"] == pytest.approx(60.0)
    vehicles = info["vehicles"]
    assert set(vehicles) == set(VEHICLE_DTYPE.names)
    assert all(column.shape == (18,) for column in vehicles.values())
    assert vehicles["adversary"].sum() == 7 and vehicles["present"].all()
    _, _, _, _, info = env.step(1)
    assert info["speed_kmh"] == pytest.approx(60.0) and info["step"] == 1


def test_vehicle_list_can_be_switched_off(make_env):
    _, info = make_env(vehicle_list=False).reset(seed=0)
    assert "vehicles" not in info


@pytest.mark.parametrize("bad", [4, -1, 1.0, "1", None, True, np.array([1, 2])])
def test_wrong_action_raises(make_env, bad):
    env = make_env()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action must be"):
        env.unwrapped.step(bad)


def test_numpy_integer_actions_are_accepted(make_env):
    env, ref = make_env(), make_env()
    env.reset(seed=0)
    ref.reset(seed=0)
    for numpy_action, action in ((np.int64(2), 2), (np.array(1), 1), (np.int8(3), 3)):
        got, want = env.step(numpy_action), ref.step(action)
        np.testing.assert_array_equal(got[0], want[0])  # the same step as the Python int
        assert got[1:4] == want[1:4]


def test_step_after_the_end_asks_for_reset(make_env):
    env = make_env(config={"max_steps": 3})
    env.reset(seed=0)
    for _ in range(3):
        _, _, terminated, truncated, info = env.step(1)
    assert truncated and info["outcome"] == "timeout"
    with pytest.raises(RuntimeError, match="call reset"):
        env.step(1)


def test_bad_reset_option_and_render_mode(make_env):
    env = make_env()
    with pytest.raises(ValueError, match="unknown reset option"):
        env.reset(options={"scenario": 1})
    with pytest.raises(ValueError, match="options\\['scene'\\] must be"):
        env.reset(options={"scene": "nope"})
    with pytest.raises(ValueError, match="render_mode must be one of"), warnings.catch_warnings():
        warnings.simplefilter("ignore")  # gym.make warns first; our error is what matters
        gym.make(advdrive.ENV_ID, render_mode="video")
    with pytest.raises(ValueError, match="observation must be one of"):
        gym.make(advdrive.ENV_ID, observation="image")


def test_vector_env_spaces_infos_and_bad_actions():
    env = gym.make_vec(advdrive.ENV_ID, num_envs=3, vectorization_mode="vector_entry_point")
    obs, infos = env.reset(seed=0)
    assert obs.shape == (3, 5, 100) and env.single_action_space == gym.spaces.Discrete(4)
    assert env.metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP
    assert infos["vehicles"]["dy_m"].shape == (3, 18) and infos["lane"].tolist() == [0, 0, 0]
    obs, rewards, terminated, truncated, infos = env.step(np.array([0, 1, 2]))
    assert rewards.shape == (3,) and terminated.dtype == np.bool_
    assert infos["speed_kmh"][0] > infos["speed_kmh"][1] > infos["speed_kmh"][2]
    with pytest.raises(ValueError, match=r"actions must be in \[0, 3\]"):
        env.step(np.array([0, 4, 1]))
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        env.step(np.array([0, 1]))
    with pytest.raises(ValueError, match="unknown argument"):
        gym.make_vec(advdrive.ENV_ID, num_envs=2, vectorization_mode="vector_entry_point", colour="red")


def _make_env():
    return gym.make(advdrive.ENV_ID)


def test_gym_make_works_in_spawned_subprocesses():
    envs = AsyncVectorEnv([_make_env, _make_env], context="spawn")
    try:
        obs, _ = envs.reset(seed=5)
        assert obs.shape == (2, 5, 100)
        obs, rewards, *_ = envs.step(np.array([0, 3]))
        assert rewards.shape == (2,)
    finally:
        envs.close()


def test_module_prefixed_id_imports_the_package():
    env = gym.make("advdrive:advdrive/AdversaryLaneChange-v0")
    assert env.reset(seed=0)[0].shape == (5, 100)


def test_vector_copy_false_reuses_arrays_and_gives_the_same_trajectory():
    fresh = gym.make_vec(advdrive.ENV_ID, num_envs=4, vectorization_mode="vector_entry_point")
    reused = gym.make_vec(advdrive.ENV_ID, num_envs=4, vectorization_mode="vector_entry_point", copy=False)
    fresh.reset(seed=2)
    reused.reset(seed=2)
    actions = np.array([0, 1, 2, 3])
    first_fresh, *_ = fresh.step(actions)
    first_reused, *_ = reused.step(actions)
    assert np.array_equal(first_fresh, first_reused)
    second_fresh, *_ = fresh.step(actions)
    second_reused, *_ = reused.step(actions)
    assert np.shares_memory(second_reused, first_reused), "copy=False hands out the same buffer"
    assert not np.shares_memory(second_fresh, first_fresh) and np.array_equal(second_fresh, second_reused)
