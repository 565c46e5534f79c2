"""advdrive: single-step options for adversary driving (Sakib, Yao, Zhang, Jui; 2019).

Importing the package registers the Gymnasium id ``advdrive/AdversaryLaneChange-v0``.
"""

import gymnasium as gym

from .config import ScenarioConfig
from .sim import PlacedVehicle, Scene

__version__ = "0.1.0"
ENV_ID = "advdrive/AdversaryLaneChange-v0"

if ENV_ID not in gym.registry:
    gym.register(
        id=ENV_ID,
        entry_point="advdrive.env:AdversaryLaneChangeEnv",
        vector_entry_point="advdrive.vector:AdversaryLaneChangeVectorEnv",
    )

__all__ = ["ENV_ID", "PlacedVehicle", "ScenarioConfig", "Scene", "__version__"]
