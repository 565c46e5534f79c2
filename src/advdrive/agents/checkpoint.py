"""Checkpoints: safetensors files (tensors plus JSON metadata), so loading never runs code.

A run directory holds::

    config.json            the DQNConfig of the run (a rerun with other settings is refused)
    episodes.csv           one row per finished episode, appended as they end
    checkpoint/model.safetensors   Q-network weights + config: all that evaluation needs
    checkpoint/state.safetensors   target network, optimizer, replay buffer, simulator and RNG
                                   states, episode log: all that an exact resume needs

A checkpoint is written into a fresh directory that then replaces ``checkpoint/`` by renames;
if a crash falls between the two renames, ``checkpoint.old/`` is still complete and is used.
"""

from __future__ import annotations

import csv
import io
import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from safetensors import SafetensorError, safe_open
from safetensors.numpy import save_file as save_numpy
from safetensors.torch import save_file as save_torch

from ..files import write_text_atomic

if TYPE_CHECKING:
    from .dqn import DQNConfig, Trainer

FORMAT = "advdrive-dqn-1"
MODEL_FILE, STATE_FILE = "model.safetensors", "state.safetensors"


class CheckpointError(ValueError):
    """A checkpoint that is missing, truncated, or not one of ours."""


# ---- the model file (evaluation) ---------------------------------------------------------
def save_model(path: Path, q_net: torch.nn.Module, cfg: DQNConfig) -> None:
    tensors = {k: v.detach().contiguous() for k, v in q_net.state_dict().items()}
    save_torch(tensors, str(path), metadata={"format": FORMAT, "config": json.dumps(cfg.to_dict())})


def _read(path: Path, framework: str) -> tuple[dict[str, Any], dict[str, str]]:
    if not path.is_file():
        raise CheckpointError(f"no checkpoint file at {path}")
    try:
        with safe_open(str(path), framework=framework) as f:
            metadata = f.metadata() or {}
            if metadata.get("format") != FORMAT:
                raise CheckpointError(f"{path} is a safetensors file but not an advdrive DQN checkpoint "
                                      f"(format {metadata.get('format')!r}, expected {FORMAT!r})")
            return {k: f.get_tensor(k) for k in f.keys()}, metadata
    except SafetensorError as err:
        raise CheckpointError(f"{path} is not a readable checkpoint (truncated or not safetensors): {err}") from None


def resolve_model_file(checkpoint: str | Path) -> Path:
    """A run directory, its checkpoint directory, or a model file itself."""
    path = Path(checkpoint)
    for candidate in (path, path / "checkpoint" / MODEL_FILE, path / "checkpoint.old" / MODEL_FILE, path / MODEL_FILE):
        if candidate.is_file():
            return candidate
    raise CheckpointError(f"no checkpoint found at {path} (expected a run directory with checkpoint/{MODEL_FILE}, "
                          f"or a {MODEL_FILE} file)")


def load_model(checkpoint: str | Path) -> tuple[torch.nn.Module, DQNConfig]:
    """The Q-network and config stored by a training run; never executes code from the file."""
    from .dqn import DQNConfig, q_network

    path = resolve_model_file(checkpoint)
    tensors, metadata = _read(path, "pt")
    try:
        cfg = DQNConfig.from_dict(json.loads(metadata["config"]))
    except (KeyError, json.JSONDecodeError, TypeError) as err:
        raise CheckpointError(f"{path}: config metadata is missing or malformed ({err})") from None
    net = q_network(int(np.prod(cfg.scenario.grid_shape)), cfg.n_actions, cfg.hidden_sizes)
    try:
        net.load_state_dict(tensors)
    except RuntimeError as err:
        raise CheckpointError(f"{path}: weights do not fit the network its config describes: {err}") from None
    net.eval()
    return net, cfg


# ---- the full training state (resume) -----------------------------------------------------
def save_training_state(trainer: Trainer) -> None:
    run_dir = trainer.run_dir
    run_dir.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=run_dir, prefix=".checkpoint-"))
    tmp.chmod(0o755)
    save_model(tmp / MODEL_FILE, trainer.q_net, trainer.cfg)
    arrays = {f"target.{k}": v.detach().numpy().copy() for k, v in trainer.target_net.state_dict().items()}
    arrays.update(_optimizer_arrays(trainer.optimizer))
    arrays.update(trainer.replay.state_arrays())
    arrays.update(trainer.env.unwrapped.get_state())
    arrays.update({"episode.return": trainer.ep_return, "episode.speed": trainer.ep_speed,
                   "episode.length": trainer.ep_length, "episode.planner": trainer.ep_planner,
                   "episode.starting": trainer.starting.astype(np.uint8)})
    counters = {"env_steps": trainer.env_steps, "updates": trainer.updates, "pending_updates": trainer.pending_updates,
                "rng": trainer.rng.bit_generator.state,
                "optimizer_groups": trainer.optimizer.state_dict()["param_groups"]}
    save_numpy({k: np.ascontiguousarray(v) for k, v in arrays.items()}, str(tmp / STATE_FILE),
               metadata={"format": FORMAT, "config": json.dumps(trainer.cfg.to_dict()),
                         "counters": json.dumps(counters), "log": json.dumps(trainer.log)})
    current, old = run_dir / "checkpoint", run_dir / "checkpoint.old"
    shutil.rmtree(old, ignore_errors=True)
    if current.exists():
        os.replace(current, old)
    os.replace(tmp, current)
    shutil.rmtree(old, ignore_errors=True)


def load_training_state(trainer: Trainer) -> bool:
    """Restore ``trainer`` from its run directory; False when the run starts fresh."""
    run_dir = trainer.run_dir
    _check_run_config(run_dir, trainer.cfg)
    state_dir = next((d for d in (run_dir / "checkpoint", run_dir / "checkpoint.old") if (d / STATE_FILE).is_file()),
                     None)
    if state_dir is None:
        return False
    restore(trainer, state_dir)
    return True


def restore(trainer: Trainer, state_dir: Path) -> None:
    """Put ``trainer`` in the state saved in ``state_dir`` (any run with the same network and envs)."""
    model, _ = _read(state_dir / MODEL_FILE, "pt")
    arrays, metadata = _read(state_dir / STATE_FILE, "numpy")
    trainer.q_net.load_state_dict(model)
    trainer.target_net.load_state_dict({k[len("target."):]: torch.from_numpy(v) for k, v in arrays.items()
                                        if k.startswith("target.")})
    counters = json.loads(metadata["counters"])
    _load_optimizer(trainer.optimizer, arrays, counters["optimizer_groups"])
    trainer.replay.load_state_arrays(arrays)
    trainer.obs, trainer.infos = trainer.env.set_state({k: v for k, v in arrays.items() if k.startswith("sim.")})
    trainer.ep_return[:], trainer.ep_speed[:] = arrays["episode.return"], arrays["episode.speed"]
    trainer.ep_length[:], trainer.ep_planner[:] = arrays["episode.length"], arrays["episode.planner"]
    trainer.starting[:] = arrays["episode.starting"].astype(bool)
    trainer.env_steps, trainer.updates = counters["env_steps"], counters["updates"]
    trainer.pending_updates = counters["pending_updates"]
    trainer.rng.bit_generator.state = counters["rng"]
    trainer.log = json.loads(metadata["log"])


def _optimizer_arrays(optimizer: torch.optim.Optimizer) -> dict[str, np.ndarray]:
    out = {}
    for index, slots in optimizer.state_dict()["state"].items():
        for name, value in slots.items():
            out[f"optim.{index}.{name}"] = torch.as_tensor(value).detach().numpy().copy()
    return out


def _load_optimizer(optimizer: torch.optim.Optimizer, arrays: dict[str, np.ndarray], groups: list) -> None:
    state: dict[int, dict[str, torch.Tensor]] = {}
    for key, value in arrays.items():
        if key.startswith("optim."):
            _, index, name = key.split(".", 2)
            state.setdefault(int(index), {})[name] = torch.from_numpy(value.copy())
    optimizer.load_state_dict({"state": state, "param_groups": groups})


def _check_run_config(run_dir: Path, cfg: DQNConfig) -> None:
    """A run directory belongs to one config: resuming with other settings would mix two runs."""
    path = run_dir / "config.json"
    wanted = cfg.to_dict()
    if path.is_file():
        saved = json.loads(path.read_text())
        diff = sorted(k for k in set(saved) | set(wanted) if saved.get(k) != wanted.get(k))
        if diff:
            details = ", ".join(f"{k}: saved {saved.get(k)!r}, asked {wanted.get(k)!r}" for k in diff)
            raise ValueError(f"{run_dir} holds a run with other settings ({details}); "
                             "rerun with the same settings to resume, or choose another --out")
    else:
        write_text_atomic(path, json.dumps(wanted, indent=2))


# ---- the episode log ----------------------------------------------------------------------
def write_log_csv(run_dir: Path, rows: list[dict[str, Any]]) -> None:
    """The log as of the checkpoint (rows an interrupted run wrote after it are dropped)."""
    from .dqn import LOG_FIELDS

    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=LOG_FIELDS)
    writer.writeheader()
    writer.writerows(rows)
    write_text_atomic(run_dir / "episodes.csv", buf.getvalue())


def append_log_row(run_dir: Path, row: dict[str, Any]) -> None:
    from .dqn import LOG_FIELDS

    with open(run_dir / "episodes.csv", "a", newline="") as f:
        csv.DictWriter(f, fieldnames=LOG_FIELDS).writerow(row)
