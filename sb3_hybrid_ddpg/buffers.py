"""The two-pool experience replay of Dong et al. (2023), §3.2, Figs. 3-4, as SB3 replay buffers."""

from __future__ import annotations

from typing import Any

import numpy as np
from stable_baselines3.common.buffers import DictReplayBuffer, ReplayBuffer
from stable_baselines3.common.type_aliases import DictReplayBufferSamples, ReplayBufferSamples
from stable_baselines3.common.vec_env import VecNormalize

DROPPED, UNIFORM, PRIORITY, EMPTY = 0, 1, 2, 3
#: Below this share of the valid transitions a set is sampled from its index list instead of by rejection.
_REJECTION_MIN_SHARE = 0.05


class _RewardRanking:
    """The ranking shared by :class:`RewardRankedReplayBuffer` and :class:`RewardRankedDictReplayBuffer`.

    Pool B1 is SB3's ring buffer, untouched. Pool B2 is a view of it: every stored transition (each
    (position, env) pair) carries a tier label in ``tiers``: dropped, uniform set or priority set.
    A re-ranking (two ``np.partition`` calls) finds the reward thresholds that split what is stored
    exactly, with random tie-breaking; it runs in :meth:`sample` once ``rerank_fraction`` of the
    stored rows were added since the last one. Transitions added in between are labelled
    against the current thresholds when the next batch is sampled, so a label is never more stale
    than the thresholds, and ``add`` costs one counter increment more than SB3's.
    """

    # Set by the buffer classes' __init__ (SB3's ReplayBuffer attributes and ours).
    buffer_size: int
    n_envs: int
    pos: int
    full: bool
    optimize_memory_usage: bool
    rewards: np.ndarray

    def _init_ranking(
        self, priority_weight: float, priority_fraction: float, drop_fraction: float, rerank_fraction: float
    ) -> None:
        for name, value, allowed, ok in [
            ("priority_weight", priority_weight, "[0, 1]", 0 <= priority_weight <= 1),
            ("priority_fraction", priority_fraction, "[0, 1)", 0 <= priority_fraction < 1),
            ("drop_fraction", drop_fraction, "[0, 1)", 0 <= drop_fraction < 1),
            ("rerank_fraction", rerank_fraction, "(0, 1]", 0 < rerank_fraction <= 1),
        ]:
            if not ok:
                raise ValueError(f"{name} must be in {allowed}, got {value!r}")
        self.priority_weight = float(priority_weight)
        self.priority_fraction = float(priority_fraction)
        self.drop_fraction = float(drop_fraction)
        self.rerank_fraction = float(rerank_fraction)
        self.tiers = np.full((self.buffer_size, self.n_envs), EMPTY, dtype=np.int8)
        self._counts = np.array([0, 0, 0, self.tiers.size])  # transitions per tier
        self._thresholds = (np.inf, np.inf)  # (keep, priority): reward > keep is kept, > priority is priority
        self._tie_shares = (0.0, 0.0)  # chance that a reward equal to a threshold goes above it
        self._n_adds = 0
        self._n_labelled = 0  # adds whose rows carry labels
        self._n_ranked = 0  # adds at the last re-ranking

    def _stored_rows(self) -> int:
        return self.buffer_size if self.full else self.pos

    def _sync_ranking(self) -> None:
        """Re-rank if the thresholds are stale, else label the rows added since the last call."""
        stored_rows = self._stored_rows()
        if self._n_adds - self._n_ranked >= max(1.0, self.rerank_fraction * stored_rows):
            self._rerank()
            return
        new_rows = self._n_adds - self._n_labelled
        if new_rows:
            rows = (self.pos - 1 - np.arange(min(new_rows, self.buffer_size))) % self.buffer_size
            self._relabel(rows, self._label(self.rewards[rows]))
            self._n_labelled = self._n_adds

    def _label(self, rewards: np.ndarray) -> np.ndarray:
        keep, priority = self._thresholds
        tiers = (rewards > keep).astype(np.int8) + (rewards > priority)
        for threshold, share, tier in ((keep, self._tie_shares[0], UNIFORM), (priority, self._tie_shares[1], PRIORITY)):
            # Only a tie already in the set below can move up, so the sets stay nested when keep == priority.
            ties = (rewards == threshold) & (tiers == tier - 1)
            if ties.any():
                tiers[ties] += np.random.random(int(ties.sum())) < share
        return tiers

    def _relabel(self, rows: np.ndarray, tiers: np.ndarray) -> None:
        self._counts -= np.bincount(self.tiers[rows].ravel(), minlength=4)
        self._counts += np.bincount(tiers.ravel(), minlength=4)
        self.tiers[rows] = tiers

    def _rerank(self) -> None:
        n_rows = self._stored_rows()
        rewards = self.rewards[:n_rows].ravel()
        n = rewards.size
        n_keep = n - int(self.drop_fraction * n)
        n_priority = round(self.priority_fraction * n_keep)
        kth = sorted({k - 1 for k in (n_keep, n_priority) if k > 0})
        ordered = -np.partition(-rewards, kth) if kth else rewards
        keep = ordered[n_keep - 1] if n_keep > 0 else np.inf
        priority = ordered[n_priority - 1] if n_priority > 0 else np.inf
        self._thresholds = (keep, priority)
        tiers = (rewards > keep).astype(np.int8) + (rewards > priority)
        # Random tie-breaking: of the rewards equal to a threshold, exactly as many go above it as fill the set.
        shares = []
        for threshold, size, tier in ((keep, n_keep, UNIFORM), (priority, n_priority, PRIORITY)):
            ties = np.flatnonzero((rewards == threshold) & (tiers == tier - 1))
            need = size - int(np.count_nonzero(tiers >= tier))
            if len(ties) and need > 0:
                tiers[np.random.permutation(ties)[:need]] += 1
            shares.append(need / len(ties) if len(ties) else 0.0)
        self._tie_shares = (shares[0], shares[1])
        self._relabel(np.arange(n_rows), tiers.reshape(n_rows, self.n_envs))
        self._n_ranked = self._n_labelled = self._n_adds

    def _valid_rows(self, size: int) -> np.ndarray:
        """Uniform row indices that may be sampled (as ``ReplayBuffer.sample`` draws them)."""
        if self.full and self.optimize_memory_usage:
            # The row at pos holds a next observation that was overwritten.
            return (np.random.randint(1, self.buffer_size, size=size) + self.pos) % self.buffer_size
        return np.random.randint(0, self._stored_rows(), size=size)

    def _valid_count(self, tier: int) -> int:
        count = int(self._counts[tier])
        if self.full and self.optimize_memory_usage:
            count -= int(np.count_nonzero(self.tiers[self.pos] == tier))
        return count

    def _draw(self, tier: int, size: int, n_valid: int) -> tuple[np.ndarray, np.ndarray]:
        if size == 0:
            return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
        share = self._valid_count(tier) / n_valid
        if share < _REJECTION_MIN_SHARE:
            mask = self.tiers == tier
            if self.full and self.optimize_memory_usage:
                mask[self.pos] = False
            rows, envs = np.nonzero(mask)
            chosen = np.random.randint(0, len(rows), size=size)
            return rows[chosen], envs[chosen]
        picked_rows, picked_envs, missing = [], [], size
        while missing > 0:
            n_candidates = int(missing / share * 1.25) + 8
            rows = self._valid_rows(n_candidates)
            envs = np.random.randint(0, self.n_envs, size=n_candidates)
            hit = np.flatnonzero(self.tiers[rows, envs] == tier)[:missing]
            picked_rows.append(rows[hit])
            picked_envs.append(envs[hit])
            missing -= len(hit)
        return np.concatenate(picked_rows), np.concatenate(picked_envs)

    def _sample_indices(self, batch_size: int) -> tuple[np.ndarray, np.ndarray]:
        """Rows and env indices: ``round(batch_size * priority_weight)`` from the priority set, the rest uniform.

        Fallbacks, so that training never stops on a small buffer: if one set has no member, the whole
        batch comes from the other; if neither has one (everything dropped), from all transitions.
        """
        self._sync_ranking()
        n_valid = (self._stored_rows() - int(self.full and self.optimize_memory_usage)) * self.n_envs
        if n_valid == 0:
            raise ValueError("cannot sample from a replay buffer that holds no valid transition")
        n_priority = round(batch_size * self.priority_weight)
        has_priority, has_uniform = self._valid_count(PRIORITY) > 0, self._valid_count(UNIFORM) > 0
        if not (has_priority or has_uniform):
            return self._valid_rows(batch_size), np.random.randint(0, self.n_envs, size=batch_size)
        if not has_priority:
            n_priority = 0
        elif not has_uniform:
            n_priority = batch_size
        parts = [self._draw(PRIORITY, n_priority, n_valid), self._draw(UNIFORM, batch_size - n_priority, n_valid)]
        return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])


class RewardRankedReplayBuffer(_RewardRanking, ReplayBuffer):
    """SB3's ``ReplayBuffer`` sampled as the paper's pool B2 (Algorithm 1, lines 10-12).

    Transitions are ranked by their stored (raw, un-normalised) reward; the lowest ``drop_fraction`` is
    never sampled; of the rest, the top ``priority_fraction`` forms the priority set and the remainder
    the uniform set. Each batch draws ``round(batch_size * priority_weight)`` transitions uniformly from
    the priority set and the rest uniformly from the uniform set. Ranking is per transition, i.e. per
    (position, env) pair, and the returned data is that of the ranked transition.

    Use: ``DDPG("MlpPolicy", env, replay_buffer_class=RewardRankedReplayBuffer,
    replay_buffer_kwargs=dict(priority_weight=0.5))``; TD3 and SAC likewise.

    :param buffer_size: see SB3's ``ReplayBuffer`` (likewise the other positional arguments)
    :param priority_weight: the paper's w, share of each batch drawn from the priority set
    :param priority_fraction: share of the kept transitions in the priority set
    :param drop_fraction: share of the lowest-reward transitions excluded from sampling
    :param rerank_fraction: the ranking thresholds are re-derived once this share of the stored
        rows has been added since the last re-ranking (labels of new rows are always current)
    """

    def __init__(
        self,
        *args: Any,
        priority_weight: float = 0.5,
        priority_fraction: float = 0.2,
        drop_fraction: float = 0.1,
        rerank_fraction: float = 0.01,
        **kwargs: Any,
    ) -> None:
        super().__init__(*args, **kwargs)
        self._init_ranking(priority_weight, priority_fraction, drop_fraction, rerank_fraction)

    def add(self, *args: Any, **kwargs: Any) -> None:
        self._n_adds += 1
        super().add(*args, **kwargs)

    def sample(self, batch_size: int, env: VecNormalize | None = None) -> ReplayBufferSamples:
        rows, envs = self._sample_indices(batch_size)
        if self.optimize_memory_usage:
            next_obs = self.observations[(rows + 1) % self.buffer_size, envs, :]
        else:
            next_obs = self.next_observations[rows, envs, :]
        data = (
            self._normalize_obs(self.observations[rows, envs, :], env),
            self.actions[rows, envs, :],
            self._normalize_obs(next_obs, env),
            # Only dones that are not due to timeouts, as in ReplayBuffer._get_samples.
            (self.dones[rows, envs] * (1 - self.timeouts[rows, envs])).reshape(-1, 1),
            self._normalize_reward(self.rewards[rows, envs].reshape(-1, 1), env),
        )
        return ReplayBufferSamples(*tuple(map(self.to_torch, data)))


class RewardRankedDictReplayBuffer(_RewardRanking, DictReplayBuffer):
    """:class:`RewardRankedReplayBuffer` for ``Dict`` observations (``MultiInputPolicy``).

    :param buffer_size: see SB3's ``DictReplayBuffer`` (likewise the other positional arguments)
    :param priority_weight: the paper's w, share of each batch drawn from the priority set
    :param priority_fraction: share of the kept transitions in the priority set
    :param drop_fraction: share of the lowest-reward transitions excluded from sampling
    :param rerank_fraction: see :class:`RewardRankedReplayBuffer`
    """

    def __init__(
        self,
        *args: Any,
        priority_weight: float = 0.5,
        priority_fraction: float = 0.2,
        drop_fraction: float = 0.1,
        rerank_fraction: float = 0.01,
        **kwargs: Any,
    ) -> None:
        super().__init__(*args, **kwargs)
        self._init_ranking(priority_weight, priority_fraction, drop_fraction, rerank_fraction)

    def add(self, *args: Any, **kwargs: Any) -> None:
        self._n_adds += 1
        super().add(*args, **kwargs)

    def sample(  # type: ignore[override]
        self, batch_size: int, env: VecNormalize | None = None
    ) -> DictReplayBufferSamples:
        rows, envs = self._sample_indices(batch_size)
        obs = self._normalize_obs({k: v[rows, envs, :] for k, v in self.observations.items()}, env)
        next_obs = self._normalize_obs({k: v[rows, envs, :] for k, v in self.next_observations.items()}, env)
        assert isinstance(obs, dict) and isinstance(next_obs, dict)
        return DictReplayBufferSamples(
            observations={k: self.to_torch(v) for k, v in obs.items()},
            actions=self.to_torch(self.actions[rows, envs]),
            next_observations={k: self.to_torch(v) for k, v in next_obs.items()},
            dones=self.to_torch((self.dones[rows, envs] * (1 - self.timeouts[rows, envs])).reshape(-1, 1)),
            rewards=self.to_torch(self._normalize_reward(self.rewards[rows, envs].reshape(-1, 1), env)),
        )
