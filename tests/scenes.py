"""Helpers for hand-built scenes: run one and read what happened."""

import gymnasium as gym

import advdrive
from advdrive import PlacedVehicle, Scene

__all__ = ["PlacedVehicle", "Scene", "quiet_env", "start"]


def quiet_env(**overrides):
    """An env whose traffic does only what a scene puts there (no random lane changes)."""
    return gym.make(advdrive.ENV_ID, config={"adversary_lane_change_prob": 0.0, **overrides})


def start(scene, **overrides):
    env = quiet_env(**overrides)
    obs, info = env.reset(seed=0, options={"scene": scene})
    return env, obs, info
