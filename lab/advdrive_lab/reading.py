"""Before a lab tool drives held-out episodes of trained runs: the same rules as the product's readers
(advdrive.evaluate.evaluation), for tools that run their own episode loop."""

from __future__ import annotations

from collections.abc import Sequence

from advdrive.core import seeds
from advdrive.evaluate.evaluation import Policy, note_test_reads


def before_reading(policies: Sequence[Policy], episodes: int, seed: int, what: str) -> None:
    """The episodes stay in the split of ``seed``; the confirmation split is not the lab's to read (it is read
    once, by a pre-registered study: docs/confirmation.md); a reading of the test split is in each run's ledger
    before the first episode, so an interrupted one is on record."""
    seeds.check_episode_range(seed, episodes)
    if seeds.split_of(seed) in seeds.READ_ONCE:
        raise ValueError(f"env seed {seed:,} is of the {seeds.split_of(seed)} split, which only a confirmatory "
                         "study reads (advdrive confirm); the lab explores on the selection and validation splits")
    note_test_reads(policies, episodes, seed, what)
