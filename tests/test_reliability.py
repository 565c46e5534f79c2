"""Each reliability fault found by a hostile user, reproduced: bad input is a clear error, nothing is lost."""

import json

import pytest
import torch
from safetensors.torch import save_file

from advdrive.agents import CheckpointError, DQNConfig, load_model, read_log, train
from advdrive.agents.checkpoint import MODEL_FILE, MODEL_FORMAT, STATE_FILE
from advdrive.cli import main

SMALL = dict(episodes=12, buffer_size=1_000, learning_starts=50, num_envs=2)


def test_a_shortened_log_of_a_finished_run_is_restored_from_its_checkpoint(tmp_path):
    log = train(DQNConfig(**SMALL), tmp_path, progress=False)
    csv = tmp_path / "episodes.csv"
    csv.write_text("\n".join(csv.read_text().splitlines()[:4]) + "\n")  # a log cut short
    assert train(DQNConfig(**SMALL), tmp_path, progress=False) == log
    assert read_log(tmp_path) == log


def test_a_config_claiming_a_huge_network_is_refused_before_anything_is_built(tmp_path):
    cfg = DQNConfig(hidden_sizes=(300_000,)).to_dict()
    save_file({"0.weight": torch.zeros(2, 2)}, str(tmp_path / MODEL_FILE),
              metadata={"format": MODEL_FORMAT, "config": json.dumps(cfg)})
    with pytest.raises(CheckpointError, match=r"do not fit.*0.weight: file \(2, 2\), config \(300000, 500\)"):
        load_model(tmp_path)


def test_non_finite_weights_are_refused(tmp_path):
    train(DQNConfig(**SMALL), tmp_path, progress=False)
    net, cfg = load_model(tmp_path)
    tensors = {k: v.clone() for k, v in net.state_dict().items()}
    tensors["0.weight"][0, 0] = float("nan")
    save_file(tensors, str(tmp_path / "checkpoint" / MODEL_FILE),
              metadata={"format": MODEL_FORMAT, "config": json.dumps(cfg.to_dict())})
    with pytest.raises(CheckpointError, match=r"non-finite weights .* in 0.weight"):
        load_model(tmp_path)


def test_a_run_that_failed_before_its_first_checkpoint_does_not_block_the_corrected_rerun(tmp_path):
    (tmp_path / "config.json").write_text(json.dumps(DQNConfig(**{**SMALL, "batch_size": 16}).to_dict()))
    assert len(train(DQNConfig(**SMALL), tmp_path, progress=False)) == SMALL["episodes"]
    assert json.loads((tmp_path / "config.json").read_text())["batch_size"] == 32


def test_the_checkpoints_own_config_refuses_another_seed_even_without_config_json(tmp_path):
    train(DQNConfig(seed=1, **{**SMALL, "episodes": 30}), tmp_path, progress=False)
    (tmp_path / "config.json").unlink()
    with pytest.raises(ValueError, match=r"other settings \(seed: saved 1, asked 2\)"):
        train(DQNConfig(seed=2, **{**SMALL, "episodes": 30}), tmp_path, progress=False)
    (tmp_path / "config.json").write_text("[1, 2")  # garbage: rewritten from the checkpoint on the next run
    train(DQNConfig(seed=1, **{**SMALL, "episodes": 30}), tmp_path, progress=False)
    assert json.loads((tmp_path / "config.json").read_text())["seed"] == 1


def test_a_checkpoint_write_killed_part_way_is_cleaned_up_at_the_next_start(tmp_path):
    partial = tmp_path / ".checkpoint-abc123"
    partial.mkdir(parents=True)
    (partial / STATE_FILE).write_bytes(b"half a file")
    train(DQNConfig(**SMALL), tmp_path, progress=False)
    assert not partial.exists()


@pytest.mark.parametrize("hp, message", [
    ("episodes=2.5", "--hp episodes=...: give it with --episodes"),
    ("buffer_size=abc", "buffer_size must be an integer, got 'abc'"),
    ("hidden_sizes=5", "hidden_sizes must be a list of layer sizes"),
    ("seed=1.5", "--hp seed=...: give it with --seed or --seeds"),
    ("buffer_size=1e15", "buffer_size must be an integer"),
    ("buffer_size=1000000000000", "buffer_size must be >= batch_size and <= 10\\^8"),
    ("batch_size=2.5", "batch_size must be an integer, got 2.5"),
])
def test_hp_values_are_type_checked_before_any_work(tmp_path, capsys, hp, message):
    assert main(["train", "--agent", "primitive", "--episodes", "3", "--out", str(tmp_path / "run"), "--hp", hp]) == 2
    err = capsys.readouterr().err
    assert err.startswith("advdrive: error: ") and len(err.strip().splitlines()) == 1
    assert __import__("re").search(message, err), err
    assert not (tmp_path / "run").exists()
