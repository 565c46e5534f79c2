"""DQN agents with single-step options: ``primitive``, ``ours-p1``, ``ours-p3``."""

from .checkpoint import CheckpointError, load_model
from .dqn import AGENTS, DQNConfig, Trainer, q_network, read_log, train

__all__ = ["AGENTS", "CheckpointError", "DQNConfig", "Trainer", "load_model", "q_network", "read_log", "train"]
