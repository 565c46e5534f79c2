"""DQN agents with single-step options: ``primitive``, ``ours-p1``, ``ours-p3``."""

from .checkpoint import CheckpointError, read_log
from .dqn import AGENTS, DQNConfig, Trainer, load_model, q_network, train, train_seeds

__all__ = ["AGENTS", "CheckpointError", "DQNConfig", "Trainer", "load_model", "q_network", "read_log", "train",
           "train_seeds"]
