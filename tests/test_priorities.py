"""Prioritised replay: the sum tree's draws follow the priorities, weights undo the bias."""

import numpy as np
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from advdrive.agents.priorities import SumTree
from advdrive.agents.replay import ReplayBuffer, sample_stacked


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(0.0, 100.0), min_size=1, max_size=300), st.integers(0, 2**31 - 1))
def test_find_returns_the_leaf_whose_slice_of_the_running_sum_holds_the_mass(priorities, seed):
    tree = SumTree(len(priorities))
    tree.set(np.arange(len(priorities)), np.array(priorities))
    assert np.isclose(tree.total, sum(priorities))
    rebuilt = SumTree(len(priorities))
    rebuilt.load(np.array(priorities))
    assert np.allclose(rebuilt.tree, tree.tree)
    if tree.total == 0.0:
        return
    mass = np.random.default_rng(seed).random(50) * tree.total
    leaf = tree.find(mass)
    ends = np.cumsum(priorities)
    assert np.all((ends[leaf] - np.array(priorities)[leaf] <= mass * (1 + 1e-12)) & (mass <= ends[leaf] * (1 + 1e-12)))


def _buffer(priorities):
    """A prioritised buffer of one env with a transition per priority (rows 0..n-1; row n is the head)."""
    n = len(priorities)
    replay = ReplayBuffer(n + 1, 1, 2, prioritized=True)
    replay.start(np.zeros((1, 2), np.float32))
    for i in range(n):
        replay.add(np.array([i]), np.array([float(i)]), np.array([False]), np.array([True]),
                   np.full((1, 2), i + 1, np.float32))
    replay.update_priorities(np.arange(n), np.zeros(n, np.int64), np.array(priorities) - 1e-6, alpha=1.0)
    return replay


def test_transitions_are_replayed_in_proportion_to_their_priority():
    replay = _buffer([1.0, 3.0, 6.0])
    rng = np.random.default_rng(0)
    rows = np.concatenate([replay.draw_prioritized(32, rng, beta=0.0)[0] for _ in range(300)])
    share = np.bincount(rows, minlength=3) / len(rows)
    assert np.allclose(share, [0.1, 0.3, 0.6], atol=0.01)


def test_importance_weights_are_n_p_to_the_minus_beta_scaled_to_one():
    replay = _buffer([1.0, 3.0, 6.0])
    rows, envs, weights = replay.draw_prioritized(64, np.random.default_rng(1), beta=0.5)
    expected = (3 * np.array([0.1, 0.3, 0.6])[rows]) ** -0.5
    assert np.allclose(weights, expected / expected.max(), rtol=1e-5) and weights.max() == 1.0


def test_new_transitions_come_in_at_the_highest_priority_and_the_head_is_never_drawn():
    replay = _buffer([1.0, 5.0])
    replay.add(np.array([2]), np.array([0.0]), np.array([False]), np.array([True]), np.zeros((1, 2), np.float32))
    assert replay.priorities.values(np.array([2]))[0] == 5.0  # the highest so far
    assert replay.priorities.values(np.array([replay.pos]))[0] == 0.0
    batch = sample_stacked([replay], [np.random.default_rng(2)], 64, betas=[1.0])
    assert set(batch["rows"][0].tolist()) <= {0, 1, 2}
    assert torch.equal(batch["rewards"][0], torch.from_numpy(replay.rewards[batch["rows"][0].numpy(), 0]))
    assert "discounts" not in batch and batch["weights"].shape == (1, 64)
