"""The two-pool experience replay of Dong et al. (2023), §3.2, Figs. 3-4, as SB3 replay buffers."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.buffers import DictReplayBuffer, ReplayBuffer
from stable_baselines3.common.vec_env import VecNormalize

from .gather import gather_samples
from .ranking import BAND_SLACK, EMPTY, OVERDRAW, PRIORITY, REDRAW_ROUNDS, REJECTION_MIN_SHARE, UNIFORM, check_fractions

# The structures under the names that pickles of earlier buffers hold (sb3_hybrid_ddpg.buffers._IndexPool).
from .ranking import BandedSelect as _BandedSelect
from .ranking import IndexPool as _IndexPool


class _RewardRanking:
    """The ranking shared by :class:`RewardRankedReplayBuffer` and :class:`RewardRankedDictReplayBuffer`.

    Pool B1 is SB3's ring buffer, untouched. Pool B2 is a view of it: every stored transition (each
    (position, env) pair) carries a tier label in ``tiers``: dropped, uniform set or priority set.
    A re-ranking finds the reward thresholds that split what is stored exactly, with random
    tie-breaking; it runs in :meth:`sample` once ``rerank_fraction`` of the stored rows were added (or
    as many batches sampled) since the last one. Rows added in between are labelled against the
    current thresholds when the next batch is sampled, so a label is never more stale than the
    thresholds. ``add`` is SB3's own: the new rows are read off ``pos`` and ``full``.

    The priority set is sampled from an index pool: its members' flat indices, listed at each
    re-ranking, with rows that join it in between appended. A row that was overwritten by a transition
    outside the set stays listed until the next re-ranking and is rejected when drawn, so every
    current member is listed exactly once and drawn uniformly.
    """

    # Set by SB3's buffer __init__ (arrays, or dicts of arrays for observations in the Dict buffer), and its methods.
    buffer_size: int
    n_envs: int
    pos: int
    full: bool
    optimize_memory_usage: bool
    observations: Any
    next_observations: Any
    actions: np.ndarray
    rewards: np.ndarray
    dones: np.ndarray
    timeouts: np.ndarray
    to_torch: Callable[..., Any]
    _normalize_obs: Callable[..., Any]
    _normalize_reward: Callable[..., np.ndarray]

    def __init__(
        self,
        *args: Any,
        priority_weight: float = 0.5,
        priority_fraction: float = 0.2,
        drop_fraction: float = 0.1,
        rerank_fraction: float = 0.01,
        **kwargs: Any,
    ) -> None:
        n_steps = kwargs.pop("n_steps", 1)
        if n_steps != 1:
            # SB3 >= 2.7's n-step returns: this ranking is of single transitions' rewards, not of n-step returns.
            raise ValueError(f"n_steps must be 1 for the ranked buffers (they rank single rewards), got {n_steps!r}")
        check_fractions(
            priority_weight=priority_weight,
            priority_fraction=priority_fraction,
            drop_fraction=drop_fraction,
            rerank_fraction=rerank_fraction,
        )
        space = kwargs.get("observation_space", args[1] if len(args) > 1 else None)
        if isinstance(space, spaces.Dict) != isinstance(self, DictReplayBuffer):
            flat, dict_ = "RewardRankedReplayBuffer", "RewardRankedDictReplayBuffer"
            wanted, given = (dict_, flat) if isinstance(space, spaces.Dict) else (flat, dict_)
            kind = "a Dict" if isinstance(space, spaces.Dict) else "a flat"
            raise ValueError(f"{given} got {kind} observation space: use {wanted} (MultiInputPolicy takes Dict ones)")
        # The arguments of OffPolicyAlgorithm._setup_model go to SB3's buffer, as in its NStepReplayBuffer.
        super().__init__(*args, **kwargs)
        self.priority_weight = float(priority_weight)
        self.priority_fraction = float(priority_fraction)
        self.drop_fraction = float(drop_fraction)
        self.rerank_fraction = float(rerank_fraction)
        self.tiers = np.full((self.buffer_size, self.n_envs), EMPTY, dtype=np.int8)
        self._shares = {UNIFORM: 0.0, PRIORITY: 0.0}  # of the stored transitions, at the last re-ranking
        # Sorted (keep, priority): a reward above keep is kept, above priority is in the priority set.
        self._thresholds = np.array([np.inf, np.inf], dtype=np.float32)
        self._tie_shares = (0.0, 0.0)  # chance that a reward equal to a threshold goes above it
        self._selects = (_BandedSelect(), _BandedSelect())  # the keep and the priority threshold's searches
        self._seen = (0, False)  # (pos, full) at the last sync: the rows after it are new
        self._ranked = False
        self._since_rerank = 0  # new rows plus samples since the last re-ranking
        self._pool = _IndexPool()  # flat indices of the priority set (and stale ones), see above

    def _stored_rows(self) -> int:
        return self.buffer_size if self.full else self.pos

    def _new_rows(self) -> int:
        """Rows written since the last sync, read off ``pos`` and ``full`` so that ``add`` stays SB3's own.

        Exact unless ``buffer_size`` rows or more were added between two samples (``train_freq`` of at
        least the buffer's size), which reads as 0 or as fewer rows: then the labels of those rows may be
        stale until the next re-ranking, which the sample count alone brings within ``rerank_fraction``
        of the stored rows.
        """
        last_pos, last_full = self._seen
        if not self.full:
            if self.pos < last_pos:  # reset() emptied the buffer: rank afresh
                self._ranked = False
                return self.pos
            return self.pos - last_pos
        if not last_full:
            return min(self.buffer_size, self.buffer_size - last_pos + self.pos)
        return (self.pos - last_pos) % self.buffer_size

    def _sync_ranking(self) -> None:
        """Re-rank if the thresholds are stale, else label the rows added since the last call."""
        new_rows = self._new_rows()
        self._seen = (self.pos, self.full)
        # Counting samples too bounds the staleness even when new rows went unseen (see _new_rows).
        self._since_rerank += max(new_rows, 1)
        if not self._ranked or self._since_rerank >= max(1.0, self.rerank_fraction * self._stored_rows()):
            self._rerank()
        elif new_rows == 1:  # the usual case, one add per sample: plain Python, as NumPy calls cost µs each
            row = (self.pos - 1) % self.buffer_size
            keep, priority = self._thresholds.tolist()
            rewards = self.rewards[row].tolist()
            if keep in rewards or priority in rewards:  # a tie: broken at random, as in a re-ranking
                tiers = self._label(self.rewards[row]).tolist()
            else:
                tiers = [(reward > keep) + (reward > priority) for reward in rewards]
            old = self.tiers[row].tolist()
            self.tiers[row] = tiers
            first = row * self.n_envs
            joined = [first + env for env, tier in enumerate(tiers) if tier == PRIORITY and old[env] != PRIORITY]
            if joined:
                self._pool.append(joined)
        elif new_rows:
            rows = (self.pos - 1 - np.arange(new_rows)) % self.buffer_size
            old, tiers = self.tiers[rows], self._label(self.rewards[rows])
            self.tiers[rows] = tiers
            at, envs = np.nonzero((tiers == PRIORITY) & (old != PRIORITY))
            if len(at):
                self._pool.append(rows[at] * self.n_envs + envs)

    def _label(self, rewards: np.ndarray) -> np.ndarray:
        # The number of thresholds strictly below a reward is its tier.
        tiers = np.searchsorted(self._thresholds, rewards, side="left")
        ties = np.searchsorted(self._thresholds, rewards, side="right") != tiers
        if ties.any():
            keep, priority = self._thresholds
            for threshold, share, tier in zip((keep, priority), self._tie_shares, (UNIFORM, PRIORITY), strict=True):
                # Only a tie already in the set below can move up, so the sets stay nested when keep == priority.
                up = (rewards == threshold) & (tiers == tier - 1)
                tiers[up] += np.random.random(int(up.sum())) < share
        return tiers

    def _rerank(self) -> None:
        n_rows = self._stored_rows()
        rewards = self.rewards[:n_rows].ravel()
        n = rewards.size
        n_keep = n - int(self.drop_fraction * n)
        n_priority = round(self.priority_fraction * n_keep)
        margin = int(2 * self.rerank_fraction * n) + BAND_SLACK
        keep = self._selects[0].kth_largest(rewards, n_keep, margin) if n_keep > 0 else np.inf
        priority = self._selects[1].kth_largest(rewards, n_priority, margin) if n_priority > 0 else np.inf
        self._thresholds = np.array([keep, priority], dtype=np.float32)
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
        self.tiers[:n_rows] = tiers.reshape(n_rows, self.n_envs)
        # Room for the rows that may join before the next re-ranking.
        self._pool.reset(np.flatnonzero(tiers == PRIORITY), int(self.rerank_fraction * n) + 2 * self.n_envs + 16)
        counts = [int(np.count_nonzero(tiers == t)) for t in (UNIFORM, PRIORITY)]
        self._shares = {tier: count / max(1, n) for tier, count in zip((UNIFORM, PRIORITY), counts, strict=True)}
        self._ranked, self._since_rerank = True, 0

    def _valid_draw(self, size: int) -> np.ndarray:
        """Uniform flat indices (row * n_envs + env) over the transitions that may be sampled."""
        # Scaled uniform floats: NumPy's legacy randint costs ~9 us per call whatever its size.
        uniform = np.random.random(size)
        n_envs = self.n_envs
        if self.full and self.optimize_memory_usage:
            # The row at pos holds a next observation that was overwritten: draw from the rows after it.
            flat = (uniform * ((self.buffer_size - 1) * n_envs)).astype(np.intp) + (self.pos + 1) * n_envs
            return flat % (self.buffer_size * n_envs)
        return (uniform * (self._stored_rows() * n_envs)).astype(np.intp)

    def _members(self, tier: int) -> np.ndarray:
        mask = self.tiers == tier
        if self.full and self.optimize_memory_usage:
            mask[self.pos] = False
        return np.flatnonzero(mask)

    def _draw_set(self, tier: int, size: int, draw: Callable[[int], np.ndarray]) -> np.ndarray:
        """Up to ``size`` uniform members of ``tier``, by rejection from ``draw(need)``'s candidate indices."""
        flat_tiers = self.tiers.reshape(-1)

        def hits(need: int) -> np.ndarray:
            candidates = draw(need)
            ok = flat_tiers[candidates] == tier  # pool: rejects rows overwritten since they were listed
            if tier == PRIORITY and self.full and self.optimize_memory_usage:
                ok &= candidates // self.n_envs != self.pos
            return candidates[ok]

        picked = hits(size)[:size]  # no copy in the usual case, where the first round suffices
        for _ in range(REDRAW_ROUNDS):
            if len(picked) == size:
                break
            picked = np.concatenate([picked, hits(size - len(picked))])[:size]
        return picked

    def _sample_indices(self, batch_size: int) -> np.ndarray:
        """Flat indices: ``round(batch_size * priority_weight)`` from the priority set, the rest uniform.

        The priority set is sampled from its index pool, the uniform set by rejection from uniform
        draws over the valid transitions, or from its index list when it is small. Fallbacks, so that
        training never stops on a small buffer: if one set has no member, the whole batch comes from
        the other; if neither has one (everything dropped), from all valid transitions.
        """
        self._sync_ranking()
        if self._stored_rows() - int(self.full and self.optimize_memory_usage) <= 0:
            raise ValueError("cannot sample from a replay buffer that holds no valid transition")
        n_priority = round(batch_size * self.priority_weight)
        missing = {PRIORITY: n_priority, UNIFORM: batch_size - n_priority}
        shares = self._shares
        for tier, other in ((PRIORITY, UNIFORM), (UNIFORM, PRIORITY)):
            if not shares[tier] and shares[other]:  # an empty set: its share of the batch goes to the other
                missing[other] += missing[tier]
                missing[tier] = 0
        picked: list[np.ndarray] = []
        pool = self._pool.view()
        if missing[PRIORITY] and len(pool):
            over, extra = OVERDRAW[PRIORITY]  # the pool's hit rate is about 1

            def from_pool(need: int) -> np.ndarray:
                return pool[(np.random.random(int(need * over) + extra) * len(pool)).astype(np.intp)]

            picked.append(self._draw_set(PRIORITY, missing[PRIORITY], from_pool))
            missing[PRIORITY] -= len(picked[-1])
        if missing[UNIFORM] and shares[UNIFORM] >= REJECTION_MIN_SHARE:
            share, (over, extra) = shares[UNIFORM], OVERDRAW[UNIFORM]

            def from_valid(need: int) -> np.ndarray:  # the uniform set's hit rate among them: about its share
                return self._valid_draw(int(need / share * over) + extra)

            picked.append(self._draw_set(UNIFORM, missing[UNIFORM], from_valid))
            missing[UNIFORM] -= len(picked[-1])
        for tier, other in ((PRIORITY, UNIFORM), (UNIFORM, PRIORITY)):
            if missing[tier]:  # a small set, or the draws ran short: draw from the index list
                members = self._members(tier)
                if not len(members):
                    members = self._members(other)
                if not len(members):
                    members = self._valid_draw(missing[tier])
                picked.append(members[np.random.randint(0, len(members), size=missing[tier])])
        return np.concatenate(picked) if picked else np.zeros(0, dtype=np.intp)

    def sample(self, batch_size: int, env: VecNormalize | None = None) -> Any:
        """``round(batch_size * priority_weight)`` transitions from the priority set, the rest from the uniform set."""
        return gather_samples(self, self._sample_indices(batch_size), env)


class RewardRankedReplayBuffer(_RewardRanking, ReplayBuffer):
    """SB3's ``ReplayBuffer`` sampled as the paper's pool B2 (Algorithm 1, lines 10-12).

    Transitions are ranked by their stored (raw, un-normalised) reward; the lowest ``drop_fraction`` is
    never sampled; of the rest, the top ``priority_fraction`` forms the priority set and the remainder
    the uniform set. Each batch draws ``round(batch_size * priority_weight)`` transitions uniformly from
    the priority set and the rest uniformly from the uniform set. Ranking is per transition, i.e. per
    (position, env) pair, and the returned data is that of the ranked transition.

    Use: ``DDPG("MlpPolicy", env, replay_buffer_class=RewardRankedReplayBuffer,
    replay_buffer_kwargs=dict(priority_weight=0.5))``; TD3 and SAC likewise. The positional arguments are those of
    SB3's ``ReplayBuffer``.

    :param priority_weight: the paper's w, share of each batch drawn from the priority set
    :param priority_fraction: share of the kept transitions in the priority set
    :param drop_fraction: share of the lowest-reward transitions excluded from sampling
    :param rerank_fraction: the ranking thresholds are re-derived once this share of the stored
        rows has been added (or as many batches sampled) since the last re-ranking
    """


class RewardRankedDictReplayBuffer(_RewardRanking, DictReplayBuffer):
    """:class:`RewardRankedReplayBuffer` for ``Dict`` observations (``MultiInputPolicy``), on SB3's
    ``DictReplayBuffer``; it takes the same keyword arguments."""
