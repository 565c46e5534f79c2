"""Checkpoints load with no code execution, and a bad file says what is wrong."""

import json
import pickle

import pytest
import torch
from safetensors.torch import save_file

from advdrive.agents import CheckpointError, DQNConfig, load_model, q_network
from advdrive.agents.checkpoint import MODEL_FILE, save_model


def _saved(tmp_path, cfg=None):
    cfg = cfg or DQNConfig(agent="ours-p1", hidden_sizes=(16, 8))
    net = q_network(500, cfg.n_actions, cfg.hidden_sizes)
    path = tmp_path / MODEL_FILE
    save_model(path, net.state_dict(), cfg.to_dict())
    return path, net, cfg


def test_round_trip_keeps_weights_and_config(tmp_path):
    path, net, cfg = _saved(tmp_path)
    loaded, loaded_cfg = load_model(path)
    assert loaded_cfg == cfg
    for (k, a), b in zip(net.state_dict().items(), loaded.state_dict().values(), strict=False):
        assert torch.equal(a, b), k
    assert load_model(tmp_path)[1] == cfg  # a directory holding the file works too


class _Payload:
    def __reduce__(self):
        import pathlib

        return (pathlib.Path.touch, (pathlib.Path(self.marker),))


def test_a_pickle_disguised_as_a_checkpoint_is_refused_without_running_it(tmp_path):
    payload = _Payload()
    payload.marker = str(tmp_path / "code-ran")
    (tmp_path / MODEL_FILE).write_bytes(pickle.dumps(payload))
    with pytest.raises(CheckpointError, match="not a readable checkpoint"):
        load_model(tmp_path / MODEL_FILE)
    assert not (tmp_path / "code-ran").exists()


def test_a_truncated_checkpoint_gives_a_clear_error(tmp_path):
    path, _, _ = _saved(tmp_path)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="truncated"):
        load_model(path)


def test_a_foreign_safetensors_file_is_named_as_such(tmp_path):
    path = tmp_path / "other.safetensors"
    save_file({"w": torch.zeros(2)}, str(path), metadata={"format": "someone-else"})
    with pytest.raises(CheckpointError, match="not an advdrive DQN checkpoint"):
        load_model(path)


def test_weights_that_do_not_fit_the_config_are_refused(tmp_path):
    path, _, cfg = _saved(tmp_path)
    wrong = q_network(500, cfg.n_actions, (16, 9))
    metadata = {"format": "advdrive-dqn-1", "config": json.dumps(cfg.to_dict())}
    save_file(wrong.state_dict(), str(path), metadata=metadata)
    with pytest.raises(CheckpointError, match="do not fit"):
        load_model(path)


def test_missing_checkpoint_names_the_path(tmp_path):
    with pytest.raises(CheckpointError, match="no checkpoint found"):
        load_model(tmp_path / "nowhere")
