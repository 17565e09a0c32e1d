"""The priority tree of :mod:`sb3_hybrid_ddpg.prioritized`: sums of a buffer's priorities and their smallest positive
one, updated and searched for a whole batch at once in NumPy."""

from __future__ import annotations

import numpy as np

#: Children per node of the priority tree below its top level.
BRANCHING = 32
#: The top level has at most this many nodes and is scanned whole (one cumsum per batch): a million leaves are then
#: a top of 977 nodes over two levels of 32 children, a handful of NumPy calls per batch where a binary tree makes
#: twenty levels of them (the calls, not the arithmetic, cost most at a batch of 256). Chosen by CPU time per update
#: and per batch against tops of 1,024 and 32,768 at 1e5 and 1e6 leaves (issue #40's note).
TOP = 4096
_ONES = np.ones(BRANCHING)
_UPPER = np.triu(np.ones((BRANCHING, BRANCHING)))  # rows @ _UPPER: the running sums along each row


class PriorityTree:
    """Sums of ``capacity`` non-negative leaves, and their smallest positive leaf: a top level of at most :data:`TOP`
    nodes over levels of :data:`BRANCHING` children per node.

    ``update`` writes leaves (the last of repeated ones wins, as if written one by one) and recomputes their
    ancestors from their children, so the sums never drift; ``find`` descends for a batch of prefix sums at once.
    The leaves are one float32 array (at a million leaves a batch's cost is the cache misses of its random leaves),
    the levels above float64. The minimum (a leaf of 0, never written or of priority 0, is not counted) is kept with
    the leaf that holds it, and found again over all leaves only when that leaf is raised or cleared: the lowest
    priority is the one least often drawn, so that is rare, and no tree of minima is updated at every batch.
    """

    def __init__(self, capacity: int) -> None:
        levels = 0  # levels of BRANCHING children below the top
        while TOP * BRANCHING**levels < capacity:
            levels += 1
        top = -(-capacity // BRANCHING**levels)
        self.capacity = capacity
        self.leaf = np.zeros(top * BRANCHING**levels, dtype=np.float32)
        #: The levels above the leaves, the top first (none when the leaves are the top).
        self.sums = [np.zeros(top * BRANCHING**level) for level in range(levels)]
        self._minimum, self._minimum_at = np.inf, -1  # the smallest positive leaf and where; -2: to be found again

    @property
    def total(self) -> float:
        return float(self.sums[0].sum() if self.sums else self.leaf.sum(dtype=np.float64))

    @property
    def minimum(self) -> float:
        if self._minimum_at == -2:
            positive = np.flatnonzero(self.leaf > 0)
            at = positive[np.argmin(self.leaf[positive])] if len(positive) else -1
            self._minimum, self._minimum_at = (float(self.leaf[at]), int(at)) if at >= 0 else (np.inf, -1)
        return self._minimum

    def leaves(self, indices: np.ndarray) -> np.ndarray:
        return self.leaf[indices].astype(np.float64)

    def update(self, indices: np.ndarray, values: np.ndarray) -> None:
        # The last occurrence of each index: a stable sort keeps their order, the last of each run is kept.
        order = np.argsort(indices, kind="stable")
        indices, values = indices[order], values[order]
        last = np.append(indices[1:] != indices[:-1], True)
        nodes, values = indices[last], values[last].astype(np.float32)
        self.leaf[nodes] = values
        self._track_minimum(nodes, values)
        # Siblings share a parent: it is recomputed once per child, to the same value (cheaper than np.unique).
        for level in range(len(self.sums), 0, -1):
            nodes = nodes // BRANCHING
            below = self.leaf if level == len(self.sums) else self.sums[level]
            self.sums[level - 1][nodes] = below.reshape(-1, BRANCHING)[nodes] @ _ONES

    def _track_minimum(self, nodes: np.ndarray, values: np.ndarray) -> None:
        positive = values > 0
        if positive.any():
            at = int(np.argmin(np.where(positive, values, np.inf)))
            if values[at] <= self._minimum:  # at or below every other leaf: the minimum, wherever it was
                self._minimum, self._minimum_at = float(values[at]), int(nodes[at])
                return
        if self._minimum_at >= 0 and np.any(nodes == self._minimum_at):  # the minimum's leaf raised or cleared
            self._minimum_at = -2

    def find(self, prefixes: np.ndarray) -> np.ndarray:
        """The leaf where each prefix sum in ``[0, total)`` falls: leaf i for prefixes in [sum of leaves < i,
        sum of leaves <= i); a leaf of zero is never returned but at the far end of the tree."""
        prefixes = np.asarray(prefixes, dtype=np.float64)
        top, *below = [*self.sums, self.leaf]
        cumulative = np.cumsum(top, dtype=np.float64)
        nodes = np.minimum(np.searchsorted(cumulative, prefixes, side="right"), len(top) - 1)
        prefixes = prefixes - (cumulative[nodes] - top[nodes])
        rows = np.arange(len(prefixes))
        for level in below:
            children = level.reshape(-1, BRANCHING)[nodes]
            cumulative = children @ _UPPER  # NumPy's cumsum along short rows is several times slower
            passed = ((cumulative <= prefixes[:, None]) @ _ONES).astype(np.intp)
            child = np.minimum(passed, BRANCHING - 1)
            prefixes = prefixes - (cumulative[rows, child] - children[rows, child])
            nodes = nodes * BRANCHING + child
        return nodes
