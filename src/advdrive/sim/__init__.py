"""The adversary lane-change simulator core: array layouts, numba kernels, batches, scenes."""

from .batch import SimState, StepResult, TrafficBatch
from .layout import ACTION_NAMES, OUTCOME_NAMES, VEHICLE_DTYPE
from .scene import PlacedVehicle, Scene

__all__ = ["ACTION_NAMES", "OUTCOME_NAMES", "VEHICLE_DTYPE", "PlacedVehicle", "Scene", "SimState", "StepResult",
           "TrafficBatch"]
