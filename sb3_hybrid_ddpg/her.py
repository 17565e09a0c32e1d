"""The paper's ranked replay in the form goal-conditioned arm tasks are learned with: HER, ranking whole episodes.

The paper (§3.2) ranks single transitions by their stored reward. HER relabels a transition's goal, and so its
reward, after it was stored, so that ranking cannot be combined with HER as it stands. Ranking whole episodes by a
score fixed when they are stored can: the score is the episode's own, HER relabels the sampled transitions exactly
as SB3 does. This is the form of the closest prior art, Energy-Based Prioritization (Zhao & Tresp, CoRL 2018:
episodes ranked by trajectory energy) and HiER (arXiv 2312.09394: a store of whole episodes above a return
threshold, mixed into each batch at a fixed ratio).
Its base, HER where reaching the goal is terminal, and HER's batches at flat indices are
:mod:`sb3_hybrid_ddpg.success_terminal`'s.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from stable_baselines3.common.type_aliases import DictReplayBufferSamples
from stable_baselines3.common.vec_env import VecNormalize

from .ranking import Tier, check_fractions
from .success_terminal import SuccessTerminalHerReplayBuffer, her_samples
from .wrappers import goal_distance

SCORES = ("return", "success", "final_distance", "progress", "movement")
FRACTIONS_OF = ("episodes", "transitions")


class EpisodeRankedHerReplayBuffer(SuccessTerminalHerReplayBuffer):
    """HER with the paper's two-pool replay (§3.2, Figs. 3-4) over whole episodes, ranked when they are stored.

    Each finished episode gets a score when its last transition is stored: its ``return`` (the env's own reward,
    as stored, not normalised), its ``success`` (``info["is_success"]`` of its last step), minus its
    ``final_distance`` (achieved to desired goal after its last step) or its ``progress`` (that distance before its
    first step minus the final one: how far the episode moved the achieved goal towards the desired one; an object
    that starts at its goal makes none) or its ``movement`` (the path length of the achieved goal over the episode:
    on pushing, how far the object was moved towards any goal, the quantity behind energy-based prioritization,
    Zhao & Tresp 2018). Of the stored episodes, the lowest ``drop_fraction`` is never sampled; of
    the rest, the top ``priority_fraction`` forms the priority set, the remainder the uniform set; ties are broken
    at random. The two fractions count the episodes' transitions (``fractions_of="transitions"``, the default), as in
    :class:`~sb3_hybrid_ddpg.buffers.RewardRankedReplayBuffer`: whole episodes from the top until their transitions
    reach ``priority_fraction`` of the kept ones. With ``fractions_of="episodes"`` they count episodes: where
    successful episodes are short (an env that ends at success), the priority set then holds a far smaller share of
    the transitions than ``priority_fraction``, each of its transitions replayed ``priority_weight`` / that share
    times as often as a uniform one, which made DDPG collapse on some seeds (docs/buffer.md; docs/generalization.md
    measures the share per task). Each batch draws ``round(batch_size * priority_weight)``
    transitions uniformly from the priority set's transitions and the rest uniformly from the uniform set's, then
    HER relabels them with its own strategy exactly as SB3 does (``n_sampled_goal``, ``goal_selection_strategy``).

    An episode that reports success within its first ``trivial_steps`` steps (a pushing task whose object starts
    at the goal) is never in the priority set: it would fill it with transitions that teach nothing.

    Use: ``DDPG("MultiInputPolicy", env, replay_buffer_class=EpisodeRankedHerReplayBuffer,
    replay_buffer_kwargs=dict(priority_weight=0.5, n_sampled_goal=4))``; TD3 and SAC likewise. The positional
    arguments and HER's keyword arguments are those of SB3's ``HerReplayBuffer``; ``success_threshold`` is
    :class:`SuccessTerminalHerReplayBuffer`'s.

    :param priority_weight: the paper's w, share of each batch drawn from the priority set
    :param priority_fraction: share of the kept episodes (or of their transitions) in the priority set
    :param drop_fraction: share of the lowest-scoring episodes (or of their transitions) excluded from sampling
    :param score: ``"return"``, ``"success"``, ``"final_distance"``, ``"progress"`` or ``"movement"``
    :param fractions_of: what ``drop_fraction`` and ``priority_fraction`` count: ``"transitions"`` or ``"episodes"``
    :param trivial_steps: an episode successful within this many first steps stays out of the priority set
    :param terminate_on_success: see :class:`SuccessTerminalHerReplayBuffer` (off by default here)
    """

    def __init__(
        self,
        *args: Any,
        priority_weight: float = 0.5,
        priority_fraction: float = 0.2,
        drop_fraction: float = 0.1,
        score: str = "return",
        fractions_of: str = "transitions",
        trivial_steps: int = 2,
        terminate_on_success: bool = False,
        **kwargs: Any,
    ) -> None:
        check_fractions(
            priority_weight=priority_weight, priority_fraction=priority_fraction, drop_fraction=drop_fraction
        )
        if score not in SCORES:
            raise ValueError(f"score must be one of {SCORES}, got {score!r}")
        if fractions_of not in FRACTIONS_OF:
            raise ValueError(f"fractions_of must be one of {FRACTIONS_OF}, got {fractions_of!r}")
        if not (isinstance(trivial_steps, int) and trivial_steps >= 0):
            raise ValueError(f"trivial_steps must be an integer >= 0, got {trivial_steps!r}")
        super().__init__(*args, terminate_on_success=terminate_on_success, **kwargs)
        self.priority_weight = float(priority_weight)
        self.priority_fraction = float(priority_fraction)
        self.drop_fraction = float(drop_fraction)
        self.score = score
        self.fractions_of = fractions_of
        self.trivial_steps = trivial_steps
        shape = (self.buffer_size, self.n_envs)
        self.step_successes = np.zeros(shape, dtype=bool)  # info["is_success"] of each stored step
        self.episode_scores = np.zeros(shape, dtype=np.float32)  # at an episode's first row: its score
        self.episode_trivial = np.zeros(shape, dtype=bool)  # at an episode's first row: successful at once
        self.trivial_episodes = 0  # finished episodes that were trivial, of
        self.finished_episodes = 0
        # The stored episodes, by flat start (row * n_envs + env) -> length: kept as SB3 stores and overwrites them,
        # so that ranking costs the episodes' count, not a scan of every stored transition.
        self._episodes: dict[int, int] = {}
        self._ranked: tuple[np.ndarray, np.ndarray] = (np.zeros(0, np.int64), np.zeros(0, np.int8))  # starts, tiers
        self._pools: dict[Tier, tuple[np.ndarray, ...]] = {}  # each sampled set as runs of rows: row, env, begin, end
        self._stale = True

    def __setstate__(self, state: dict[str, Any]) -> None:
        super().__setstate__(state)
        if "_episodes" not in state:  # pickled by a release that kept no episode table
            self.read_episodes()

    def read_episodes(self) -> None:
        """Rebuild the episode table from SB3's arrays (``ep_start``, ``ep_length``), for arrays written directly."""
        rows, cols = np.nonzero((self.ep_length > 0) & (self.ep_start == np.arange(self.buffer_size)[:, None]))
        flat = (rows * self.n_envs + cols).tolist()
        self._episodes = dict(zip(flat, self.ep_length[rows, cols].tolist(), strict=True))
        self._stale = True

    def _compute_episode_length(self, env_idx: int) -> None:
        # Every episode SB3 makes sampleable passes here: at its end (add), the last one in truncate_last_trajectory.
        start = int(self._current_ep_start[env_idx])
        super()._compute_episode_length(env_idx)
        self._episodes[start * self.n_envs + env_idx] = int(self.ep_length[start, env_idx])
        self._stale = True

    def add(  # type: ignore[override]
        self,
        obs: dict[str, np.ndarray],
        next_obs: dict[str, np.ndarray],
        action: np.ndarray,
        reward: np.ndarray,
        done: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        starts = self._current_ep_start.copy()
        # SB3's add invalidates an old episode it starts to overwrite: the sets change.
        for env_idx in np.flatnonzero(self.ep_length[self.pos]):
            del self._episodes[int(self.ep_start[self.pos, env_idx]) * self.n_envs + int(env_idx)]
            self._stale = True
        self.step_successes[self.pos] = [bool(info.get("is_success", False)) for info in infos]
        super().add(obs, next_obs, action, reward, done, infos)
        for env_idx in np.flatnonzero(done):
            self._score_episode(int(starts[env_idx]), int(env_idx))

    def _score_episode(self, start: int, env_idx: int) -> None:
        length = (self.pos - start) % self.buffer_size or self.buffer_size
        rows = (start + np.arange(length)) % self.buffer_size
        last = rows[-1]
        if self.score == "return":
            value = float(self.rewards[rows, env_idx].sum())
        elif self.score == "success":
            value = float(self.step_successes[last, env_idx])
        elif self.score == "movement":
            steps = (
                self.next_observations["achieved_goal"][rows, env_idx]
                - self.observations["achieved_goal"][rows, env_idx]
            )
            value = float(np.linalg.norm(steps, axis=-1).sum())
        else:
            goals = self.next_observations
            value = -float(goal_distance(goals["achieved_goal"][last, env_idx], goals["desired_goal"][last, env_idx]))
            if self.score == "progress":
                first = self.observations
                value += float(
                    goal_distance(first["achieved_goal"][start, env_idx], first["desired_goal"][start, env_idx])
                )
        trivial = bool(self.step_successes[rows[: self.trivial_steps], env_idx].any())
        self.episode_scores[start, env_idx] = value
        self.episode_trivial[start, env_idx] = trivial
        self.trivial_episodes += trivial
        self.finished_episodes += 1
        self._stale = True

    def _rank(self) -> None:
        """Split the stored episodes into the three tiers and list each sampled tier's episodes as runs of rows."""
        starts = np.sort(np.fromiter(self._episodes, dtype=np.int64, count=len(self._episodes)))
        rows, cols = np.divmod(starts, self.n_envs)
        scores, trivial = self.episode_scores[rows, cols], self.episode_trivial[rows, cols]
        lengths = self.ep_length[rows, cols].astype(np.int64)  # SB3 writes an episode's length into each of its rows
        n = len(rows)
        order = np.lexsort((np.random.random(n), scores))  # ascending score, ties in random order
        if self.fractions_of == "episodes":
            kept = order[int(self.drop_fraction * n) :]
            candidates = kept[~trivial[kept]]
            n_priority = min(round(self.priority_fraction * len(kept)), len(candidates))
        else:  # whole episodes: the dropped ones stay within drop_fraction, the priority set just reaches its share
            n_drop = np.searchsorted(np.cumsum(lengths[order]), self.drop_fraction * lengths.sum(), side="right")
            kept = order[n_drop:]
            candidates = kept[~trivial[kept]]
            before = np.cumsum(lengths[candidates[::-1]]) - lengths[candidates[::-1]]
            n_priority = int(np.searchsorted(before, self.priority_fraction * lengths[kept].sum(), side="left"))
        tiers = np.full(n, Tier.DROPPED, dtype=np.int8)
        tiers[kept] = Tier.UNIFORM
        tiers[candidates[len(candidates) - n_priority :]] = Tier.PRIORITY
        self._ranked = (starts, tiers)
        self._pools = {tier: self._runs(rows[tiers == tier], cols[tiers == tier], lengths[tiers == tier]) for tier in
                       (Tier.UNIFORM, Tier.PRIORITY)}  # fmt: skip
        self._stale = False

    def _runs(self, rows: np.ndarray, cols: np.ndarray, lengths: np.ndarray) -> tuple[np.ndarray, ...]:
        """Episodes as runs of consecutive rows (one that wraps past the buffer's end is two), in the order of their
        transitions' flat indices where n_envs is 1: a draw ``u`` of the set is then its ``u``-th transition in
        ``np.flatnonzero`` order, the batches of a scan of every stored transition."""
        over = rows + lengths - self.buffer_size
        wraps = over > 0
        rows = np.concatenate([rows, np.zeros(int(wraps.sum()), np.int64)])
        cols = np.concatenate([cols, cols[wraps]])
        lengths = np.concatenate([np.where(wraps, lengths - over, lengths), over[wraps]])
        order = np.argsort(rows * self.n_envs + cols, kind="stable")
        ends = np.cumsum(lengths[order])
        return rows[order], cols[order], ends - lengths[order], ends

    def _draw(self, tier: Tier, size: int) -> np.ndarray:
        """``size`` flat indices drawn uniformly from the transitions of the set ``tier``."""
        rows, cols, begins, ends = self._pools[tier]
        u = np.random.randint(0, ends[-1], size)
        run = np.searchsorted(ends, u, side="right")
        return (rows[run] + u - begins[run]) * self.n_envs + cols[run]

    def _stored(self, tier: Tier) -> int:
        """The transitions in the set ``tier``."""
        ends = self._pools[tier][3]
        return int(ends[-1]) if len(ends) else 0

    def _sample_flat(self, batch_size: int) -> np.ndarray:
        """``round(batch_size * priority_weight)`` flat indices from the priority set, the rest uniform, shuffled.

        If one set is empty the whole batch comes from the other; if both are (nothing stored is ranked yet), from
        every valid transition, as SB3 samples.
        """
        if self._stale:
            self._rank()
        priority, uniform = self._stored(Tier.PRIORITY), self._stored(Tier.UNIFORM)
        n_priority = round(batch_size * self.priority_weight) if uniform else batch_size
        if not priority:
            n_priority = 0
        if not priority and not uniform:
            valid = np.flatnonzero(self.ep_length > 0)
            if not len(valid):
                raise RuntimeError(
                    "Unable to sample before the end of the first episode: choose a learning_starts greater than "
                    "the maximum number of timesteps in an episode."
                )
            flat = valid[np.random.randint(0, len(valid), batch_size)]
        else:
            pools = [(Tier.PRIORITY, n_priority), (Tier.UNIFORM, batch_size - n_priority)]
            flat = np.concatenate([self._draw(tier, size) for tier, size in pools if size])
        # SB3 relabels the first her_ratio of a batch: both sets are spread over real and relabelled transitions.
        return flat[np.random.permutation(batch_size)]

    def sample(  # type: ignore[override]
        self, batch_size: int, env: VecNormalize | None = None
    ) -> DictReplayBufferSamples:
        return her_samples(self, self._sample_flat(batch_size), env)

    @property
    def priority_share(self) -> float:
        """The priority set's share of the sampled transitions, as the next batch sees them."""
        if self._stale:
            self._rank()
        n_priority, n_uniform = self._stored(Tier.PRIORITY), self._stored(Tier.UNIFORM)
        return n_priority / max(n_priority + n_uniform, 1)

    def tier_of(self, row: int, env_idx: int = 0) -> Tier:
        """The tier of the stored transition at ``(row, env_idx)``, as the next batch samples it."""
        if self._stale:
            self._rank()
        if not self.ep_length[row, env_idx]:
            return Tier.DROPPED
        starts, tiers = self._ranked
        index = np.searchsorted(starts, self.ep_start[row, env_idx] * self.n_envs + env_idx)
        return Tier(int(tiers[index]))
