"""The seed splits: the only place an env seed base is written.

Every env seed the package uses falls in one of four disjoint ranges, so no choice made on one
split ever sees an episode of another:

==========  ==========================  ========================================================
split       env seeds                   who uses them
==========  ==========================  ========================================================
test        10,000 .. 999,999           final tables only (``reproduce``, ``sweep``, ``evaluate``)
training    1,000,000 .. 1,999,999      the envs a learner trains in
validation  2,000,000 .. 2,999,999      choosing settings (``sweep --split validation``, ablations)
selection   3,000,000 .. 3,999,999      checkpoint selection (:mod:`advdrive.selection`)
==========  ==========================  ========================================================

Within a split, training seed ``s`` (of a sweep or of ``train``) owns a block: its training envs
are ``1,000,000 + s * num_envs + i``; its held-out episodes start at ``base + 1000 s``. The
guards below keep every block inside its split for every allowed seed and ``num_envs``.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Split:
    name: str
    base: int  # the first env seed of the split
    size: int  # env seeds in the split

    @property
    def end(self) -> int:
        return self.base + self.size

    def __contains__(self, seed: int) -> bool:
        return self.base <= seed < self.end


TEST = Split("test", 10_000, 990_000)
TRAINING = Split("training", 1_000_000, 1_000_000)
VALIDATION = Split("validation", 2_000_000, 1_000_000)
SELECTION = Split("selection", 3_000_000, 1_000_000)
SPLITS = {s.name: s for s in (TEST, TRAINING, VALIDATION, SELECTION)}
HELD_OUT = ("test", "validation")  # what a sweep may test on

BLOCK = 1_000  # held-out env seeds per training seed: seed s starts at base + 1000 s
MAX_SEED = (TEST.size // BLOCK) - 1  # 989: the last seed whose test block stays below the training seeds
MAX_BLOCK_ENVS = 64  # held-out episodes of a block are spread over at most this many envs (seeds base + i)

assert all(a.end <= b.base for a, b in zip(sorted(SPLITS.values(), key=lambda s: s.base),
                                           sorted(SPLITS.values(), key=lambda s: s.base)[1:], strict=False))


def training_env_seeds(seed: int, num_envs: int) -> list[int]:
    """The env seeds learner ``seed`` trains on: one per env, ``1,000,000 + seed * num_envs + i``."""
    check_training_seed(seed, num_envs)
    first = TRAINING.base + seed * num_envs
    return list(range(first, first + num_envs))


def check_training_seed(seed: int, num_envs: int) -> None:
    """Refuse a seed whose training envs, or whose held-out blocks, would leave their split."""
    if not 0 <= seed <= MAX_SEED:
        raise ValueError(f"seed must be in 0..{MAX_SEED} (each seed's training, validation, selection and test "
                         f"seeds stay inside their own ranges; docs/evaluation.md), got {seed}")
    if (seed + 1) * num_envs > TRAINING.size:
        raise ValueError(f"seed {seed} with num_envs={num_envs} would train on env seeds past "
                         f"{TRAINING.end - 1:,}, into the validation seeds; lower num_envs or the seed")


def block_seed(split: str, seed: int) -> int:
    """The first env seed of training seed ``seed``'s block of held-out episodes in ``split``."""
    if split not in SPLITS or split == "training":
        raise ValueError(f"split must be one of {[s for s in SPLITS if s != 'training']}, got {split!r}")
    if not 0 <= seed <= MAX_SEED:
        raise ValueError(f"seed must be in 0..{MAX_SEED}, got {seed}")
    return SPLITS[split].base + BLOCK * seed


def split_of(env_seed: int) -> str | None:
    """The split an env seed belongs to (None below the test seeds)."""
    return next((s.name for s in SPLITS.values() if env_seed in s), None)
