"""A sum tree over replay transitions for proportional prioritised replay (Schaul et al. 2016),
vectorised with NumPy: a batch of priorities is set, or a batch of transitions drawn, in one
pass per tree level (about 20 for a million transitions), not one Python loop per transition."""

from __future__ import annotations

import math

import numpy as np


class SumTree:
    """``size`` leaves holding priorities; each inner node holds the sum of its two children."""

    def __init__(self, size: int):
        self.size = size
        self.leaves = 1 << max(0, math.ceil(math.log2(max(size, 1))))
        self.tree = np.zeros(2 * self.leaves)  # node 1 is the root; leaf i is node leaves + i
        self.max_priority = 1.0  # what a new transition gets: it is replayed at least once soon

    @property
    def total(self) -> float:
        return float(self.tree[1])

    def values(self, index: np.ndarray) -> np.ndarray:
        return self.tree[self.leaves + index]

    def set(self, index: np.ndarray, priority: np.ndarray) -> None:
        """Set leaves ``index`` (duplicates allowed: the last one wins) and every sum above them."""
        node = self.leaves + np.asarray(index, dtype=np.int64)
        self.tree[node] = priority
        while node[0] > 1:
            node = np.unique(node // 2)
            self.tree[node] = self.tree[2 * node] + self.tree[2 * node + 1]

    def find(self, mass: np.ndarray) -> np.ndarray:
        """For each ``mass`` in [0, total), the leaf where the running sum of priorities passes it."""
        mass = np.array(mass, dtype=np.float64)
        node = np.ones(len(mass), dtype=np.int64)
        while node[0] < self.leaves:
            left = self.tree[2 * node]
            right = mass >= left
            mass -= np.where(right, left, 0.0)
            node = 2 * node + right
        return node - self.leaves

    def load(self, leaves: np.ndarray) -> None:
        """Rebuild the tree from saved leaf priorities (a checkpoint keeps the leaves only)."""
        self.tree[:] = 0.0
        self.tree[self.leaves:self.leaves + len(leaves)] = leaves
        for level in range(int(math.log2(self.leaves)) - 1, -1, -1):
            nodes = np.arange(1 << level, 1 << (level + 1))
            self.tree[nodes] = self.tree[2 * nodes] + self.tree[2 * nodes + 1]
