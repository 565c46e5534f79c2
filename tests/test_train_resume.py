"""Killing training part way and rerunning the same command ends exactly like an uninterrupted run."""

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import torch

from advdrive.agents import DQNConfig, load_model, read_log, train
from advdrive.agents.checkpoint import STATE_FILE

SMALL = dict(episodes=40, buffer_size=2_000, learning_starts=100, num_envs=4, checkpoint_minutes=0.002)


def _weights(run_dir):
    net, _ = load_model(run_dir)
    return {k: v.clone() for k, v in net.state_dict().items()}


@pytest.mark.parametrize("agent", ["primitive", "ours-p1"])
def test_killed_run_resumes_to_the_same_weights_and_log(tmp_path, agent):
    cfg = DQNConfig(agent=agent, seed=3, **SMALL)
    train(cfg, tmp_path / "straight", progress=False)

    resumed = tmp_path / "resumed"
    script = (f"from advdrive.agents import DQNConfig, train; "
              f"train(DQNConfig(agent={agent!r}, seed=3, **{SMALL!r}), {str(resumed)!r}, progress=False)")
    proc = subprocess.Popen([sys.executable, "-c", script], env=dict(os.environ, PYTHONHASHSEED="0"))
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:  # kill once a checkpoint exists and a dozen episodes are logged
        log = resumed / "episodes.csv"
        if (resumed / "checkpoint" / STATE_FILE).exists() and log.exists() and len(log.read_text().splitlines()) > 12:
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    killed_rows = len(read_log(resumed)) if (resumed / "episodes.csv").exists() else 0
    assert 0 < killed_rows < cfg.episodes, "the kill must land part way"

    train(cfg, resumed, progress=False)
    assert read_log(resumed) == read_log(tmp_path / "straight")
    a, b = _weights(tmp_path / "straight"), _weights(resumed)
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), k


def test_rerunning_a_finished_run_changes_nothing(tmp_path):
    cfg = DQNConfig(seed=1, **SMALL)
    first = train(cfg, tmp_path, progress=False)
    before = _weights(tmp_path)
    assert train(cfg, tmp_path, progress=False) == first
    after = _weights(tmp_path)
    assert all(torch.equal(before[k], after[k]) for k in before)


def test_resuming_with_other_settings_is_refused(tmp_path):
    train(DQNConfig(seed=1, **SMALL), tmp_path, progress=False)
    with pytest.raises(ValueError, match="other settings.*seed"):
        train(DQNConfig(seed=2, **SMALL), tmp_path, progress=False)


def test_same_seed_same_run_different_seed_differs(tmp_path):
    a = train(DQNConfig(seed=5, **SMALL), tmp_path / "a", progress=False)
    b = train(DQNConfig(seed=5, **SMALL), tmp_path / "b", progress=False)
    c = train(DQNConfig(seed=6, **SMALL), tmp_path / "c", progress=False)
    assert a == b
    assert a != c
    assert np.isfinite([row["return"] for row in a]).all()
