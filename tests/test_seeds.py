"""The seed splits: every env seed a run can use falls inside its own split, for every allowed seed
and env count, and nothing outside the allowed seeds gets through."""

import pytest
from hypothesis import given
from hypothesis import strategies as st

from advdrive import seeds
from advdrive.agents import DQNConfig
from advdrive.sweep.jobs import make_specs


def test_the_splits_are_disjoint_and_in_order():
    ordered = [seeds.TEST, seeds.TRAINING, seeds.VALIDATION, seeds.SELECTION]
    assert all(a.end <= b.base for a, b in zip(ordered, ordered[1:], strict=False))
    assert [seeds.split_of(s.base) for s in ordered] == [s.name for s in ordered]
    assert [seeds.split_of(s.end - 1) for s in ordered] == [s.name for s in ordered]


@given(seed=st.integers(0, seeds.MAX_SEED), num_envs=st.integers(1, 1000),
       held_out_envs=st.integers(1, seeds.MAX_BLOCK_ENVS))
def test_every_env_seed_of_an_allowed_run_stays_in_its_split(seed, num_envs, held_out_envs):
    assert all(s in seeds.TRAINING for s in seeds.training_env_seeds(seed, num_envs))
    for split in ("test", "validation", "selection"):
        first = seeds.block_seed(split, seed)
        assert seeds.split_of(first) == split == seeds.split_of(first + held_out_envs - 1)


def test_a_seed_past_the_splits_is_refused_by_name_before_any_work():
    with pytest.raises(ValueError, match=r"seed must be in 0\.\.989"):
        DQNConfig(seed=seeds.MAX_SEED + 1)
    assert seeds.training_env_seeds(seeds.MAX_SEED, 1000)[-1] < seeds.VALIDATION.base  # the largest allowed run
    with pytest.raises(ValueError, match=r"seeds must be in 0\.\.989"):
        make_specs(["p1"], [990], [0.0], train_episodes=1, test_episodes=1)
