"""Prioritized experience replay by TD error (Schaul et al., ICLR 2016) and its loss-adjusted form LAP (Fujimoto,
Meger & Precup, NeurIPS 2020) for SB3's off-policy algorithms: the peer of the paper's reward-ranked replay.

Two halves. The buffers (:class:`PrioritizedReplayBuffer`, :class:`PrioritizedDictReplayBuffer`) keep one priority
per stored transition of every env in one tree, sample in proportion to it and hand each batch's importance weights
and indices to ``train()`` the way SB3's ``NStepReplayBuffer`` hands its ``discounts``. The algorithms
(:func:`prioritized`, e.g. ``prioritized(TD3)``) weight the critic loss per sample and write each sample's new |TD
error| back after every gradient step. They do so without a copy of SB3's ``train()``: while a prioritized batch is
out, the loss the algorithm's module calls (``F.mse_loss`` for DDPG, TD3, SAC and CrossQ, ``F.smooth_l1_loss`` for
DQN, ``quantile_huber_loss`` for TQC) is the per-sample weighted one, and every batch is checked to have met it, so a
release that computes its loss otherwise raises instead of training on uniform replay (SB3 issue #1242's designs
compared: docs/prioritized.md). The tree: :mod:`sb3_hybrid_ddpg.priority_tree`; the losses and batches:
:mod:`sb3_hybrid_ddpg.weighted_loss`; the rl-zoo3 route's callback: :mod:`sb3_hybrid_ddpg.callbacks`.
"""

from __future__ import annotations

import functools
import importlib
import sys
from typing import Any

import numpy as np
import torch as th
from stable_baselines3 import HerReplayBuffer
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.buffers import DictReplayBuffer, ReplayBuffer
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.type_aliases import DictReplayBufferSamples
from stable_baselines3.common.vec_env import VecNormalize

from .callbacks import PrioritizedReplay  # noqa: F401  (its import path: YAML entries name it here)
from .gather import gather_samples
from .priority_tree import PriorityTree
from .success_terminal import her_samples
from .weighted_loss import (
    LOSSES,
    STATE,
    PrioritizedDictReplayBufferSamples,
    PrioritizedReplayBufferSamples,
    Samples,
    batch_out,
    install,
    write_back,
)


def _check_positive(name: str, value: Any, upper: float | None = None) -> None:
    number = isinstance(value, (int, float, np.floating, np.integer)) and not isinstance(value, bool)
    if not number or not np.isfinite(value) or value < 0 or (upper is not None and value > upper):
        allowed = f"a number in [0, {upper}]" if upper is not None else "a finite number >= 0"
        raise ValueError(f"{name} must be {allowed}, got {value!r}")


class _Prioritized:
    """The priorities of a flat or Dict replay buffer (the mixin of the two classes below)."""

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
        self._pending.append((np.asarray(indices, dtype=np.intp), priorities))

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


class PrioritizedReplayBuffer(_Prioritized, ReplayBuffer):
    """SB3's ``ReplayBuffer`` sampled by prioritized experience replay (Schaul et al., 2016, proportional form).

    Every stored transition of every env has a priority ``p_i``; a batch draws transition i with probability
    ``P(i) = p_i / sum_j p_j`` and carries its importance weight ``w_i = (N P(i)) ** -beta / max_j w_j`` and its
    flat index; after the gradient step the algorithm sets ``p_i = (|delta_i| + epsilon) ** alpha`` from the new TD
    error. New transitions enter at the largest priority so far. Train with an algorithm of :func:`prioritized`,
    which weights the loss and writes the priorities back; a stock algorithm is refused at its first batch.

    Use: ``prioritized(TD3)("MlpPolicy", env, replay_buffer_class=PrioritizedReplayBuffer,
    replay_buffer_kwargs=dict(alpha=0.6, beta=0.4))``. The positional arguments are those of SB3's ``ReplayBuffer``.

    :param alpha: how much the priority shapes sampling (0: uniform)
    :param beta: the importance-weight exponent at the start; annealed to 1 by the end of the run
    :param epsilon: added to |TD error| so that no transition has priority 0
    :param loss_adjusted: LAP (Fujimoto et al., 2020): priority ``max(|delta| ** alpha, 1)``, no importance
        weights, and the algorithm's critic loss becomes the Huber loss (kappa 1)
    """


class PrioritizedDictReplayBuffer(_Prioritized, DictReplayBuffer):
    """:class:`PrioritizedReplayBuffer` for ``Dict`` observations (``MultiInputPolicy``), on SB3's
    ``DictReplayBuffer``; it takes the same keyword arguments."""


class PrioritizedHerReplayBuffer(_Prioritized, HerReplayBuffer):
    """SB3's ``HerReplayBuffer`` sampled by prioritized replay: one priority per stored transition, and a relabelled
    sample's new |TD error| written back to the transition it was drawn as (per transition, not per episode: the
    write-back is then the flat buffer's, and a transition's goal is redrawn at every sample anyway).

    As SB3's HER samples only finished episodes, a transition enters at priority 0 (never drawn) and its episode at
    the largest priority so far when it ends; an episode being overwritten leaves at once. The positional arguments
    and HER's keyword arguments are SB3's; the prioritized ones are :class:`PrioritizedReplayBuffer`'s.
    """

    def add(self, *args: Any, **kwargs: Any) -> None:
        flat = [self.pos * self.n_envs + np.arange(self.n_envs)]
        for env_idx in range(self.n_envs):  # the episode SB3's add is about to drop (HerReplayBuffer.add's rule)
            length = self.ep_length[self.pos, env_idx]
            if length > 0:
                rows = np.arange(self.pos, self.ep_start[self.pos, env_idx] + length) % self.buffer_size
                flat.append(rows * self.n_envs + env_idx)
        indices = np.concatenate(flat)
        self._pending.append((indices, np.zeros(len(indices))))  # before the episode end that add may write
        HerReplayBuffer.add(self, *args, **kwargs)

    def _compute_episode_length(self, env_idx: int) -> None:
        start, end = int(self._current_ep_start[env_idx]), self.pos
        super()._compute_episode_length(env_idx)
        if end < start:  # as SB3: the episode wrapped around the buffer
            end += self.buffer_size
        rows = np.arange(start, end) % self.buffer_size
        self._pending.append((rows * self.n_envs + env_idx, np.full(len(rows), self.max_priority)))

    def _stored(self) -> int:
        if not np.any(self.ep_length > 0):
            raise RuntimeError(
                "Unable to sample before the end of the first episode: choose a learning_starts greater than the "
                "maximum number of timesteps in an episode."
            )
        return super()._stored()

    def _gather(self, indices: np.ndarray, env: VecNormalize | None) -> tuple[Any, np.ndarray]:
        return her_samples(self, indices, env), np.roll(indices, -int(self.her_ratio * len(indices)))


@functools.cache
def prioritized(algo_class: type[OffPolicyAlgorithm]) -> type[OffPolicyAlgorithm]:
    """``algo_class`` (SB3's DDPG, TD3, SAC or DQN, sb3-contrib's TQC or CrossQ, or a subclass whose ``train()`` is
    theirs) training on a prioritized buffer: the critic loss weighted by the batch's importance weights and the new
    |TD error| of each sample written back after every gradient step (the largest over twin critics, as LAP's TD3).
    With any other buffer it trains as ``algo_class``. ``save`` / ``load`` as ``algo_class``.
    """
    if not (isinstance(algo_class, type) and issubclass(algo_class, OffPolicyAlgorithm)):
        raise TypeError(f"prioritized() takes an SB3 off-policy algorithm class, got {algo_class!r}")
    module_name = algo_class.train.__module__
    if module_name not in LOSSES:
        supported = "DDPG, TD3, SAC, DQN, TQC, CrossQ"
        raise TypeError(f"prioritized replay supports {supported}; {algo_class.__name__}.train() is not theirs")
    install(module_name)

    def train(self: OffPolicyAlgorithm, gradient_steps: int, batch_size: int = 100) -> None:
        buffer = self.replay_buffer
        if not isinstance(buffer, _Prioritized):
            return algo_class.train(self, gradient_steps, batch_size)
        buffer.progress = 1.0 - self._current_progress_remaining
        STATE.buffer, STATE.batch = buffer, None
        try:
            algo_class.train(self, gradient_steps, batch_size)
            write_back()
        finally:
            STATE.buffer = STATE.batch = None

    name = f"Prioritized{algo_class.__name__}"
    cls = type(name, (algo_class,), {"train": train, "updates_priorities": True, "__qualname__": name})
    if _stock(algo_class.__name__) is algo_class:  # importable by name, so that pickle (subprocess envs) finds it
        cls.__module__ = __name__
        globals()[name] = cls
    return cls


#: The supported algorithms by name and package: ``PrioritizedTD3`` and the like are this module's attributes.
_PACKAGES = {"DDPG": "stable_baselines3", "TD3": "stable_baselines3", "SAC": "stable_baselines3"}
_PACKAGES |= {"DQN": "stable_baselines3", "TQC": "sb3_contrib", "CrossQ": "sb3_contrib"}


def _stock(name: str) -> Any:
    return getattr(importlib.import_module(_PACKAGES[name]), name, None) if name in _PACKAGES else None


def __getattr__(name: str) -> Any:
    # PrioritizedDDPG, PrioritizedTD3, ...: made on first use (and so found by pickle in a fresh process).
    if name.startswith("Prioritized") and _stock(name.removeprefix("Prioritized")) is not None:
        return prioritized(_stock(name.removeprefix("Prioritized")))
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
