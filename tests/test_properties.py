"""Invariants over random seeds, random configs and random driving (hypothesis)."""

import math

import gymnasium as gym
import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import advdrive
from advdrive.sim.layout import SPEED, X

N_STEPS = 120


@st.composite
def configs(draw):
    n_lanes = draw(st.integers(2, 6))
    n_others = draw(st.integers(0, 30))
    vmin = draw(st.floats(0.0, 60.0))
    return {
        "n_lanes": n_lanes,
        "n_others": n_others,
        "n_adversaries": draw(st.integers(0, n_others)),
        "adversary_lane_change_prob": draw(st.sampled_from([0.0, 0.01, 0.1, 1.0])),
        "motorcycle_fraction": draw(st.floats(0.0, 1.0)),
        "spawn_speed_min_kmh": vmin,
        "spawn_speed_max_kmh": draw(st.floats(vmin, 100.0)),
        "ego_start_speed_kmh": draw(st.floats(0.0, 100.0)),
        "ego_start_lane": draw(st.integers(0, n_lanes - 2)),
        "grid_motion_channel": draw(st.booleans()),
    }


def reference_grid(env, info):
    """The occupancy grid rebuilt from the ego state and the ego-centric vehicle list (with the motion
    channel: each footprint's lateral direction, the ego's from ``switching``: it only moves right)."""
    cfg = env.unwrapped.config
    sim = env.unwrapped.sim
    ego_x, ego_speed = sim.vehicles[0, X, 0], sim.vehicles[0, SPEED, 0]
    lw, vmax = cfg.lane_width_m, cfg.speed_limit_kmh / 3.6
    ego_lane = info["lane"]
    grid = np.zeros((cfg.grid_channels, cfg.grid_lanes, cfg.grid_behind_m + cfg.grid_ahead_m), np.float32)
    speeds, motion = grid[0], grid[-1]
    for c in range(cfg.grid_lanes):
        if not 0 <= ego_lane + c - cfg.grid_lanes // 2 < cfg.n_lanes:
            speeds[c] = cfg.road_edge_value
    v = info["vehicles"]
    footprints = [(ego_x, 0.0, cfg.car_width_m, cfg.car_length_m, ego_speed, float(info["switching"]))] + [
        (ego_x + v["dx_m"][k], v["dy_m"][k], v["width_m"][k], v["length_m"][k], v["speed_mps"][k],
         float(np.sign(v["lateral_speed_mps"][k]))) for k in range(len(v["dy_m"])) if v["present"][k]]
    for x, y, w, length, speed, direction in footprints:
        for lane in range(cfg.n_lanes):
            c = lane - ego_lane + cfg.grid_lanes // 2
            if not (x - w / 2 < (lane + 1) * lw and x + w / 2 > lane * lw) or not 0 <= c < cfg.grid_lanes:
                continue
            for r in range(speeds.shape[1]):
                lo = r - cfg.grid_behind_m
                if y - length / 2 < lo + 1 and y + length / 2 > lo:
                    speeds[c, r] = max(speeds[c, r], np.float32(speed / vmax))
                    if cfg.grid_motion_channel and direction != 0.0:
                        motion[c, r] = direction
    return grid.reshape(cfg.grid_shape)


def overlaps(v, k, j):
    return (abs(v["dx_m"][k] - v["dx_m"][j]) < 0.5 * (v["width_m"][k] + v["width_m"][j])
            and abs(v["dy_m"][k] - v["dy_m"][j]) < 0.5 * (v["length_m"][k] + v["length_m"][j]))


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(cfg=configs(), seed=st.integers(0, 2**31 - 1), action_seed=st.integers(0, 1000))
def test_invariants_hold_while_driving(cfg, seed, action_seed):
    env = gym.make(advdrive.ENV_ID, config=cfg)
    config = env.unwrapped.config
    rng = np.random.default_rng(action_seed)
    obs, info = env.reset(seed=seed)
    half = config.window_half_m
    for _ in range(N_STEPS):
        v = info["vehicles"]
        # vehicle count constant, speeds in bounds, grid in [0, 1] and equal to the vehicle list
        assert v["present"].sum() == config.n_others
        assert np.all((v["speed_kmh"] >= 0) & (v["speed_kmh"] <= config.spawn_speed_max_kmh + 1e-9))
        assert 0.0 <= info["speed_kmh"] <= config.speed_limit_kmh
        assert obs.dtype == np.float32 and env.observation_space.contains(obs)
        assert np.array_equal(obs, reference_grid(env, info))
        assert np.all(v["lane"] >= 0) and np.all(v["lane"] < config.n_lanes)
        previous_dy = v["dy_m"].copy()
        obs, reward, terminated, truncated, info = env.step(int(rng.integers(4)))
        assert math.isfinite(reward)
        assert terminated == (info["outcome"] in ("success", "collision", "safety"))
        assert truncated == (info["outcome"] == "timeout")
        v = info["vehicles"]
        # a respawned vehicle (it jumped across the window) overlaps nobody
        for k in np.nonzero(np.abs(v["dy_m"] - previous_dy) > half)[0]:
            assert abs(v["dy_m"][k]) >= half - 1e-9
            assert not any(overlaps(v, k, j) for j in range(len(v["dy_m"])) if j != k)
            ego_clear = (abs(v["dx_m"][k]) >= 0.5 * (v["width_m"][k] + config.car_width_m)
                         or abs(v["dy_m"][k]) >= 0.5 * (v["length_m"][k] + config.car_length_m))
            assert ego_clear
        if terminated or truncated:
            obs, info = env.reset()


@settings(max_examples=25, deadline=None)
@given(cfg=configs(), seed=st.integers(0, 2**31 - 1))
def test_a_new_episode_starts_clear_of_the_ego_and_of_each_other(cfg, seed):
    env = gym.make(advdrive.ENV_ID, config=cfg)
    _, info = env.reset(seed=seed)
    v = info["vehicles"]
    n = len(v["dy_m"])
    assert info["lane"] == env.unwrapped.config.ego_start_lane and info["outcome"] is None
    assert not any(overlaps(v, k, j) for k in range(n) for j in range(k))
    same_path = np.abs(v["dx_m"]) < 0.5 * (v["width_m"] + env.unwrapped.config.car_width_m)
    assert np.all(np.abs(v["gap_m"][same_path]) >= env.unwrapped.config.start_clearance_m)
