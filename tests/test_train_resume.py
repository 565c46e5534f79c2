"""Killing training part way and rerunning the same command ends exactly like an uninterrupted run."""

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import torch

from advdrive.agents import DQNConfig, load_model, read_log, train, train_seeds
from advdrive.agents.checkpoint import STATE_FILE, read_state_arrays

SMALL = dict(episodes=40, buffer_size=2_000, learning_starts=100, num_envs=4, checkpoint_minutes=0.002)


def _weights(run_dir):
    net, _ = load_model(run_dir)
    return {k: v.clone() for k, v in net.state_dict().items()}


def _kill_part_way(script: str, watch: list) -> None:
    """Run ``script`` in a subprocess and SIGKILL it once every dir of ``watch`` has a checkpoint and a
    dozen logged episodes."""
    proc = subprocess.Popen([sys.executable, "-c", script], env=dict(os.environ, PYTHONHASHSEED="0"))
    deadline = time.monotonic() + 120

    def ready(d):
        log = d / "episodes.csv"
        return (d / "checkpoint" / STATE_FILE).exists() and log.exists() and len(log.read_text().splitlines()) > 12

    while time.monotonic() < deadline and not all(ready(d) for d in watch):
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()


def _assert_same_run(a, b):
    assert read_log(a) == read_log(b)
    wa, wb = _weights(a), _weights(b)
    assert wa.keys() == wb.keys()
    for k in wa:
        assert torch.equal(wa[k], wb[k]), k


# the third learns to crawl as its rate falls, and its episodes grow long: 24 of them carry the state to resume
@pytest.mark.parametrize(("agent", "options"), [("primitive", {}), ("ours-p1", {}),
                                                 ("primitive", {"prioritized_replay": True, "n_step": 3,
                                                                "lr_decay_steps": 3_000, "learning_rate_end": 1e-6,
                                                                "episodes": 24})])
def test_killed_run_resumes_to_the_same_weights_and_log(tmp_path, agent, options):
    options = {**SMALL, **options}
    cfg = DQNConfig(agent=agent, seed=3, **options)
    train(cfg, tmp_path / "straight", progress=False)

    resumed = tmp_path / "resumed"
    _kill_part_way(f"from advdrive.agents import DQNConfig, train; "
                   f"train(DQNConfig(agent={agent!r}, seed=3, **{options!r}), {str(resumed)!r}, "
                   "progress=False)", [resumed])
    killed_rows = len(read_log(resumed)) if (resumed / "episodes.csv").exists() else 0
    assert 0 < killed_rows < cfg.episodes, "the kill must land part way"
    train(cfg, resumed, progress=False)
    _assert_same_run(tmp_path / "straight", resumed)


SEEDS = (0, 1, 2)


def _group(agent):
    return [DQNConfig(agent=agent, seed=s, **SMALL) for s in SEEDS]


def test_killed_batched_run_resumes_to_the_same_weights_and_logs(tmp_path):
    straight = [tmp_path / "straight" / f"seed{s}" for s in SEEDS]
    train_seeds(_group("ours-p1"), straight, progress=False)
    resumed = [tmp_path / "resumed" / f"seed{s}" for s in SEEDS]
    _kill_part_way(f"from advdrive.agents import DQNConfig, train_seeds; "
                   f"train_seeds([DQNConfig(agent='ours-p1', seed=s, **{SMALL!r}) for s in {SEEDS!r}], "
                   f"{[str(d) for d in resumed]!r}, progress=False)", resumed)
    rows = [len(read_log(d)) for d in resumed]
    assert all(0 < r < SMALL["episodes"] for r in rows), f"the kill must land part way, got {rows}"
    train_seeds(_group("ours-p1"), resumed, progress=False)
    for a, b in zip(straight, resumed, strict=True):
        _assert_same_run(a, b)


def test_learners_checkpointed_at_different_steps_resume_apart_and_end_the_same(tmp_path):
    """A kill between two learners' checkpoint writes leaves them at different vector steps."""
    straight = [tmp_path / "straight" / f"seed{s}" for s in SEEDS]
    train_seeds(_group("primitive"), straight, progress=False)
    mixed = [tmp_path / "mixed" / f"seed{s}" for s in SEEDS]
    _kill_part_way(f"from advdrive.agents import DQNConfig, train; "
                   f"train(DQNConfig(agent='primitive', seed=1, **{SMALL!r}), {str(mixed[1])!r}, progress=False)",
                   [mixed[1]])
    assert 0 < len(read_log(mixed[1])) < SMALL["episodes"]
    train_seeds(_group("primitive"), mixed, progress=False)  # seed 1 resumes; seeds 0 and 2 start fresh
    for a, b in zip(straight, mixed, strict=True):
        _assert_same_run(a, b)  # bit for bit: a learner's numbers do not depend on its stack


def test_rerunning_a_finished_run_changes_nothing(tmp_path):
    cfg = DQNConfig(seed=1, **SMALL)
    first = train(cfg, tmp_path, progress=False)
    before = _weights(tmp_path)
    assert train(cfg, tmp_path, progress=False) == first
    after = _weights(tmp_path)
    assert all(torch.equal(before[k], after[k]) for k in before)
    # a finished run keeps no replay buffer (GBs at the paper's 10^6 transitions): nothing will sample it
    saved = read_state_arrays(tmp_path / "checkpoint", ("replay.", "log.", "target."))
    assert not any(k.startswith("replay.") for k in saved) and len(saved["log.episode"]) == cfg.episodes
    assert any(k.startswith("target.") for k in saved)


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


def _snapshots(run_dir):
    from safetensors.torch import load_file

    from advdrive.agents.checkpoint import snapshots
    return {episode: load_file(path) for episode, path in snapshots(run_dir)}


def test_snapshots_of_the_weight_average_resume_alike_and_differ_from_the_online_weights(tmp_path):
    options = dict(SMALL, snapshot_every=10, snapshot_average=0.05)
    cfg = DQNConfig(agent="primitive", seed=3, **options)
    train(cfg, tmp_path / "straight", progress=False)
    resumed = tmp_path / "resumed"
    _kill_part_way(f"from advdrive.agents import DQNConfig, train; "
                   f"train(DQNConfig(agent='primitive', seed=3, **{options!r}), {str(resumed)!r}, progress=False)",
                   [resumed])
    assert 0 < len(read_log(resumed)) < cfg.episodes, "the kill must land part way"
    train(cfg, resumed, progress=False)
    _assert_same_run(tmp_path / "straight", resumed)
    straight, again = _snapshots(tmp_path / "straight"), _snapshots(resumed)
    assert sorted(straight) == [10, 20, 30, 40]
    for episode, tensors in straight.items():
        assert all(torch.equal(tensors[k], again[episode][k]) for k in tensors), episode
    final = _weights(tmp_path / "straight")  # the online weights at episode 40, not their average
    assert not all(torch.equal(final[k], straight[40][k]) for k in final)


def test_an_average_of_rate_one_is_the_online_weights(tmp_path):
    """tau = 1 replaces the average by the online weights after every update: the snapshots are bit for bit
    those of a run without averaging."""
    plain = dict(SMALL, episodes=20, snapshot_every=10, checkpoint_minutes=5.0)
    train(DQNConfig(agent="primitive", seed=3, **plain), tmp_path / "online", progress=False)
    train(DQNConfig(agent="primitive", seed=3, **plain, snapshot_average=1.0), tmp_path / "average", progress=False)
    online, average = _snapshots(tmp_path / "online"), _snapshots(tmp_path / "average")
    assert sorted(online) == sorted(average) == [10, 20]
    for episode, tensors in online.items():
        assert all(torch.equal(tensors[k], average[episode][k]) for k in tensors), episode


def test_a_weight_average_without_snapshots_is_refused():
    with pytest.raises(ValueError, match=r"snapshot_average.*snapshot_every > 0"):
        DQNConfig(snapshot_average=0.01)


def test_the_learning_rate_falls_linearly_in_env_steps_then_stays():
    from advdrive.agents.update import learning_rate_at
    cfg = DQNConfig(learning_rate=1e-4, learning_rate_end=2e-5, lr_decay_steps=1_000)
    assert [learning_rate_at(s, cfg) for s in (0, 500, 1_000, 50_000)] == pytest.approx([1e-4, 6e-5, 2e-5, 2e-5])
    assert learning_rate_at(10**9, DQNConfig(learning_rate=3e-4)) == 3e-4  # lr_decay_steps 0: constant


def test_a_decay_to_the_same_rate_is_the_constant_run_and_a_decay_to_less_is_not(tmp_path):
    plain = dict(SMALL, episodes=20, checkpoint_minutes=5.0)
    constant = train(DQNConfig(seed=3, **plain), tmp_path / "constant", progress=False)
    flat = train(DQNConfig(seed=3, **plain, lr_decay_steps=1_000, learning_rate_end=1e-4), tmp_path / "flat",
                 progress=False)
    train(DQNConfig(seed=3, **plain, lr_decay_steps=1_000, learning_rate_end=1e-6), tmp_path / "falling",
          progress=False)
    assert constant == flat
    _assert_same_run(tmp_path / "constant", tmp_path / "flat")
    wa, wc = _weights(tmp_path / "constant"), _weights(tmp_path / "falling")
    assert not all(torch.equal(wa[k], wc[k]) for k in wa)
