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
compared: docs/prioritized.md). The tree and the buffers' mixin: :mod:`sb3_hybrid_ddpg.priority_tree`; the losses
and batches: :mod:`sb3_hybrid_ddpg.weighted_loss`; the rl-zoo3 route's callback: :mod:`sb3_hybrid_ddpg.callbacks`.
"""

from __future__ import annotations

import functools
import importlib
from typing import Any

import numpy as np
from stable_baselines3 import HerReplayBuffer
from stable_baselines3.common.buffers import DictReplayBuffer, ReplayBuffer
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.vec_env import VecNormalize

from .callbacks import PrioritizedReplay  # noqa: F401  (its import path: YAML entries name it here)
from .priority_tree import _Prioritized
from .success_terminal import her_samples
from .weighted_loss import LOSSES, STATE, install, write_back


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
    sample's new |TD error| written back to the transition it was drawn as.

    As SB3's HER samples only finished episodes, a transition enters at priority 0 (never drawn) and its episode at
    the largest priority so far when it ends; an episode being overwritten leaves at once. The positional arguments
    and HER's keyword arguments are SB3's; the prioritized ones are :class:`PrioritizedReplayBuffer`'s.

    :param priority_scope: ``"transition"`` (the default: each drawn transition gets its own new priority) or
        ``"episode"`` (every transition of a drawn episode gets the mean of the new priorities of the batch's samples
        from that episode). Which one learns better is measured in docs/prioritized.md, "Which replay, when".
    """

    #: Buffers pickled before the option existed sample per transition.
    priority_scope = "transition"

    def __init__(self, *args: Any, priority_scope: str = "transition", **kwargs: Any) -> None:
        if priority_scope not in ("transition", "episode"):
            raise ValueError(f"priority_scope must be 'transition' or 'episode', got {priority_scope!r}")
        super().__init__(*args, **kwargs)
        self.priority_scope = priority_scope

    def _written(self, indices: np.ndarray, priorities: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if self.priority_scope == "transition":
            return indices, priorities
        rows, envs = np.divmod(indices, self.n_envs)
        starts = self.ep_start[rows, envs]
        # One entry per drawn episode (its first row and env), with the mean of its samples' new priorities.
        _, first, inverse = np.unique(starts * self.n_envs + envs, return_index=True, return_inverse=True)
        means = np.bincount(inverse, weights=priorities) / np.bincount(inverse)
        lengths = self.ep_length[rows, envs][first].astype(np.intp)
        offsets = np.arange(lengths.sum()) - np.repeat(np.cumsum(lengths) - lengths, lengths)
        episode_rows = (np.repeat(starts[first], lengths) + offsets) % self.buffer_size
        return episode_rows * self.n_envs + np.repeat(envs[first], lengths), np.repeat(means, lengths)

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
