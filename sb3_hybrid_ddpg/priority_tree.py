"""The priorities of :mod:`sb3_hybrid_ddpg.prioritized`'s buffers: the tree (sums of a buffer's priorities and their
smallest positive one, updated and searched for a whole batch at once in NumPy) and the buffers' mixin that keeps
them (new transitions, TD errors written back, draws and importance weights)."""

from __future__ import annotations

import sys
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.type_aliases import DictReplayBufferSamples
from stable_baselines3.common.vec_env import VecNormalize

from .gather import gather_samples
from .weighted_loss import PrioritizedDictReplayBufferSamples, PrioritizedReplayBufferSamples, Samples, batch_out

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


def _check_positive(name: str, value: Any, upper: float | None = None) -> None:
    number = isinstance(value, (int, float, np.floating, np.integer)) and not isinstance(value, bool)
    if not number or not np.isfinite(value) or value < 0 or (upper is not None and value > upper):
        allowed = f"a number in [0, {upper}]" if upper is not None else "a finite number >= 0"
        raise ValueError(f"{name} must be {allowed}, got {value!r}")


class _Prioritized:
    """The priorities of a flat, Dict or HER buffer: the mixin of :mod:`sb3_hybrid_ddpg.prioritized`'s buffers."""

    buffer_size: int
    n_envs: int
    pos: int
    full: bool
    optimize_memory_usage: bool
    device: th.device

    def __init__(
        self,
        *args: Any,
        alpha: float = 0.6,
        beta: float = 0.4,
        epsilon: float = 1e-6,
        loss_adjusted: bool = False,
        **kwargs: Any,
    ) -> None:
        super().__init__(*args, **kwargs)
        _check_positive("alpha", alpha)
        _check_positive("beta", beta, upper=1)
        _check_positive("epsilon", epsilon)
        if not isinstance(loss_adjusted, bool):
            raise TypeError(f"loss_adjusted must be True or False, got {loss_adjusted!r}")
        if self.optimize_memory_usage:
            raise ValueError(f"{type(self).__name__} does not support optimize_memory_usage=True")
        self.alpha, self.beta, self.epsilon = float(alpha), float(beta), float(epsilon)
        self.loss_adjusted = loss_adjusted
        self.tree = PriorityTree(self.buffer_size * self.n_envs)
        #: New transitions enter at the largest priority given so far (1 before any).
        self.max_priority = 1.0
        #: The share of the run done (``1 - progress_remaining``), set by the algorithm before each ``train()``:
        #: beta anneals from ``beta`` to 1 with it.
        self.progress = 0.0
        # Writes not yet in the tree, in order (new transitions, then priorities): one tree update per batch.
        self._pending: list[tuple[np.ndarray, np.ndarray]] = []

    @property
    def current_beta(self) -> float:
        return self.beta + (1.0 - self.beta) * min(max(self.progress, 0.0), 1.0)

    def add(self, *args: Any, **kwargs: Any) -> None:
        flat = self.pos * self.n_envs + np.arange(self.n_envs)
        super().add(*args, **kwargs)  # type: ignore[misc]
        self._pending.append((flat, np.full(self.n_envs, self.max_priority)))

    def priorities_of(self, td_errors: np.ndarray) -> np.ndarray:
        """PER's ``(|td| + epsilon) ** alpha``, or LAP's ``max(|td| ** alpha, 1)``."""
        magnitude = np.abs(np.asarray(td_errors, dtype=np.float64)).reshape(-1)
        return (
            np.maximum(magnitude**self.alpha, 1.0) if self.loss_adjusted else (magnitude + self.epsilon) ** self.alpha
        )

    def update_priorities(self, indices: np.ndarray, td_errors: np.ndarray | th.Tensor) -> None:
        """Give the transitions at flat ``indices`` (a batch's ``indices``) the priorities of their new TD errors;
        of repeated indices the last wins."""
        if isinstance(td_errors, th.Tensor):
            td_errors = td_errors.detach().cpu().numpy()
        priorities = self.priorities_of(td_errors)
        if len(priorities) != len(indices):
            raise ValueError(f"update_priorities got {len(indices)} indices and {len(priorities)} TD errors")
        self.max_priority = max(self.max_priority, float(priorities.max(initial=0.0)))
        self._pending.append(self._written(np.asarray(indices, dtype=np.intp), priorities))

    def _written(self, indices: np.ndarray, priorities: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The leaves a batch's new priorities go to: the drawn transitions themselves."""
        return indices, priorities

    def _flush(self) -> None:
        if self._pending:
            indices, values = (np.concatenate(parts) for parts in zip(*self._pending, strict=True))
            self.tree.update(indices, values)
            self._pending = []

    def _stored(self) -> int:
        return (self.buffer_size if self.full else self.pos) * self.n_envs

    def sample_indices(self, batch_size: int) -> np.ndarray:
        """Flat indices drawn in proportion to priority, one in each of ``batch_size`` equal slices of the total (as
        Schaul et al.), in a random order."""
        self._flush()
        stored, total = self._stored(), self.tree.total
        if stored == 0:
            raise ValueError(f"{type(self).__name__} is empty: nothing to sample")
        if total <= 0:  # rows marked stored but never added (SB3's dtype test sets `full` by hand): uniform
            return np.random.randint(0, stored, size=batch_size)
        # The global generator, which SB3's set_random_seed seeds, as SB3's buffers draw.
        indices = self.tree.find((np.arange(batch_size) + np.random.random(batch_size)) * (total / batch_size))
        # Rounding can put a prefix on a leaf of priority 0 (past the last stored one, or, with HER, a transition of
        # an unfinished episode): drawn again, anywhere.
        for _ in range(8):
            zero = np.flatnonzero(self.tree.leaves(indices) <= 0)
            if not len(zero):
                break
            indices[zero] = self.tree.find(np.random.random(len(zero)) * total)
        # The slices are in tree order; HER relabels the first part of a batch: no order may carry meaning.
        return indices[np.random.permutation(batch_size)]

    def importance_weights(self, indices: np.ndarray) -> np.ndarray:
        """``(N P(i)) ** -beta`` over its largest value among all stored transitions (LAP: ones), float32."""
        if self.loss_adjusted or self.tree.total <= 0:  # LAP's Huber loss is the correction (Fujimoto et al. §4)
            return np.ones(len(indices), dtype=np.float32)
        # w_i / max_j w_j = (p_i / p_min) ** -beta: N and the total cancel.
        return ((self.tree.leaves(indices) / self.tree.minimum) ** -self.current_beta).astype(np.float32)

    def _gather(self, indices: np.ndarray, env: VecNormalize | None) -> tuple[Any, np.ndarray]:
        """The batch at ``indices`` and its indices in the batch's order."""
        return gather_samples(self, indices, env), indices

    def sample(self, batch_size: int, env: VecNormalize | None = None) -> Any:
        caller = sys._getframe(1).f_locals.get("self")
        if isinstance(caller, BaseAlgorithm) and type(caller).__module__.startswith("sbx."):
            raise TypeError(
                f"SBX's {type(caller).__name__} ignores {type(self).__name__}'s importance weights and priorities "
                "(its jitted loss takes none): train it with SB3's or sb3-contrib's class, made prioritized()"
            )
        if isinstance(caller, BaseAlgorithm) and not getattr(caller, "updates_priorities", False):
            # A train() that would ignore the weights and never update a priority: uniform replay in disguise.
            raise TypeError(
                f"{type(caller).__name__} ignores {type(self).__name__}'s importance weights and priorities: "
                f"train with sb3_hybrid_ddpg.prioritized.prioritized({type(caller).__name__}) (rl-zoo3: the callback "
                "sb3_hybrid_ddpg.prioritized.PrioritizedReplay)"
            )
        samples, indices = self._gather(self.sample_indices(batch_size), env)
        kind = PrioritizedDictReplayBufferSamples if isinstance(samples, DictReplayBufferSamples) else None
        batch: Samples = (kind or PrioritizedReplayBufferSamples)(*samples)
        batch.weights = self.to_torch(self.importance_weights(indices).reshape(-1, 1))  # type: ignore[attr-defined]
        batch.indices = indices
        batch_out(self, batch)
        return batch
