import dataclasses

import gymnasium as gym
import pytest

import advdrive
from advdrive import ScenarioConfig


def test_defaults_are_the_papers_numbers():
    cfg = ScenarioConfig()
    assert (cfg.n_lanes, cfg.corridors_per_lane, cfg.n_others, cfg.n_adversaries) == (4, 3, 18, 7)
    assert cfg.adversary_lane_change_prob == 0.01
    assert (cfg.spawn_speed_min_kmh, cfg.spawn_speed_max_kmh) == (20.0, 80.0)
    assert (cfg.car_width_m, cfg.car_length_m, cfg.motorcycle_width_m, cfg.motorcycle_length_m) == (2, 4, 0.6, 1.5)
    assert cfg.dt_s == 0.016 and cfg.window_half_m * 2 == 200
    assert (cfg.accel_mps2, cfg.decel_mps2, cfg.speed_limit_kmh) == (3.0, 4.0, 100.0)
    assert cfg.grid_shape == (5, 100) and cfg.safety_distance_m == 2.0
    assert (cfg.success_reward, cfg.collision_reward, cfg.safety_reward, cfg.timeout_reward, cfg.step_reward) == (
        10.0, -10.0, -1.0, -10.0, -0.001)
    assert cfg.max_steps == 8000 and cfg.ego_start_lane == 0
    assert cfg.lane_change_steps == 10


def test_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        ScenarioConfig().n_lanes = 3


def test_unknown_key_names_it_and_suggests():
    with pytest.raises(ValueError, match=r"unknown ScenarioConfig field 'n_adversary'.*did you mean n_adversaries"):
        ScenarioConfig.from_dict({"n_adversary": 3})


@pytest.mark.parametrize("key, value, message", [
    ("n_lanes", 1, r"n_lanes must be in \[2, 8\], got 1"),
    ("adversary_lane_change_prob", 1.5, r"adversary_lane_change_prob must be in \[0.0, 1.0\], got 1.5"),
    ("dt_s", float("nan"), r"dt_s must be a finite number"),
    ("n_others", 2.5, r"n_others must be an integer"),
    ("show_ego_in_grid", 1, r"show_ego_in_grid must be True or False"),
    ("lateral_speed_mps", 0.5, r"lateral_speed_mps must be in \(0.5, 100.0\]"),
    ("n_adversaries", 19, r"n_adversaries must be <= n_others \(18\), got 19"),
    ("spawn_speed_max_kmh", 120.0, r"spawn_speed_max_kmh must be <= speed_limit_kmh"),
    ("ego_start_lane", 3, r"ego_start_lane must be < n_lanes - 1"),
    ("grid_lanes", 4, r"grid_lanes must be odd"),
])
def test_out_of_range_names_field_and_range(key, value, message):
    with pytest.raises(ValueError, match=message):
        ScenarioConfig.from_dict({key: value})


def test_gym_make_takes_dict_or_config_and_rejects_bad_ones():
    env = gym.make(advdrive.ENV_ID, config={"n_adversaries": 3})
    assert env.unwrapped.config.n_adversaries == 3
    cfg = ScenarioConfig(adversary_lane_change_prob=0.0)
    assert gym.make(advdrive.ENV_ID, config=cfg).unwrapped.config is cfg
    with pytest.raises(ValueError, match="unknown ScenarioConfig field 'lanes'"):
        gym.make(advdrive.ENV_ID, config={"lanes": 3})
    with pytest.raises(ValueError, match="config must be a ScenarioConfig, a dict or None"):
        gym.make(advdrive.ENV_ID, config=[("n_lanes", 3)])
    with pytest.raises(ValueError, match="unknown ScenarioConfig field"):
        gym.make_vec(advdrive.ENV_ID, num_envs=2, vectorization_mode="vector_entry_point", config={"typo": 1})


def test_replace_validates():
    cfg = ScenarioConfig().replace(n_lanes=5)
    assert cfg.n_lanes == 5
    with pytest.raises(ValueError, match="unknown ScenarioConfig field"):
        ScenarioConfig().replace(nlanes=5)
    with pytest.raises(ValueError, match="n_lanes must be in"):
        ScenarioConfig().replace(n_lanes=0)


def test_round_trip_through_dict():
    cfg = ScenarioConfig(n_lanes=5, motorcycle_fraction=0.5)
    assert ScenarioConfig.from_dict(cfg.to_dict()) == cfg


def test_every_simulator_parameter_constant_names_its_own_slot():
    from advdrive.sim import layout

    constants = {name: value for name, value in vars(layout).items() if name.startswith("P_")}
    assert sorted(constants.values()) == list(range(len(layout.PARAM_NAMES)))  # one each, none missing
    vec = layout.params_from_config(ScenarioConfig(n_lanes=5, lane_width_m=3.2, max_steps=1234))
    assert (vec[layout.P_N_LANES], vec[layout.P_LANE_W], vec[layout.P_MAX_STEPS]) == (5, 3.2, 1234)


def test_numpy_scalars_are_taken_as_the_python_numbers_they_hold():
    """Seeds from np.arange, sizes from arrays: the config holds Python numbers and writes as JSON."""
    import json

    import numpy as np

    from advdrive.agents import DQNConfig

    cfg = DQNConfig(seed=np.int64(3), gamma=np.float32(0.5), double_dqn=np.bool_(True),
                    scenario=ScenarioConfig(n_lanes=np.int64(4)))
    assert cfg == DQNConfig(seed=3, gamma=0.5, double_dqn=True, scenario=ScenarioConfig(n_lanes=4))
    assert type(cfg.seed) is int and type(cfg.double_dqn) is bool and type(cfg.scenario.n_lanes) is int
    assert json.loads(json.dumps(cfg.to_dict()))["seed"] == 3
    with pytest.raises(ValueError, match=r"DQNConfig.batch_size must be an integer, got 32.5"):
        DQNConfig(batch_size=np.float64(32.5))
