"""SB3's HER where a transition that reaches its goal, relabelled or not, is terminal
(:class:`SuccessTerminalHerReplayBuffer`, the base of :mod:`sb3_hybrid_ddpg.her`'s episode-ranked buffer), the checks
SB3 leaves out of HER's arguments, and a HER batch gathered at flat indices (:func:`her_samples`)."""

from __future__ import annotations

import copy
from typing import Any

import numpy as np
import torch as th
from stable_baselines3 import HerReplayBuffer
from stable_baselines3.common.type_aliases import DictReplayBufferSamples
from stable_baselines3.common.vec_env import VecNormalize

from .wrappers import goal_distance

#: SB3's HER strategies by name (``GoalSelectionStrategy``'s members, lower case).
GOAL_SELECTION_STRATEGIES = ("future", "final", "episode")


def check_her_kwargs(kwargs: dict[str, Any]) -> None:
    """Refuse, naming them, the HER values SB3 takes without a check (a negative ``n_sampled_goal`` ends in a
    ZeroDivisionError while sampling, an unknown strategy name in a KeyError)."""
    n = kwargs.get("n_sampled_goal", 4)
    if not (isinstance(n, int) and not isinstance(n, bool) and n >= 0):
        raise ValueError(f"n_sampled_goal must be an integer >= 0, got {n!r}")
    strategy = kwargs.get("goal_selection_strategy", "future")
    if isinstance(strategy, str) and strategy not in GOAL_SELECTION_STRATEGIES:
        raise ValueError(f"goal_selection_strategy must be one of {GOAL_SELECTION_STRATEGIES}, got {strategy!r}")


class SuccessTerminalHerReplayBuffer(HerReplayBuffer):
    """SB3's ``HerReplayBuffer`` where a transition that reaches its goal, relabelled or not, is terminal.

    SB3 recomputes the reward of a relabelled transition but keeps its stored ``done``: on a step that reaches the
    relabelled goal a success bonus is then paid again and again without the episode ending, and the critic's
    estimate grows towards bonus / (1 - gamma). With ``terminate_on_success`` a sampled transition whose next
    achieved goal reaches its goal (the relabelled one, or the stored one for the real part of a batch) ends its
    episode, as success ends an episode in ``KukaReach-v0``, in panda-gym and in the paper's env. Real transitions
    count too: in an env that does not end at success (gymnasium-robotics' Fetch tasks), a real success that goes on
    would otherwise teach the bonus / (1 - gamma) that the relabelled ones no longer do (docs/generalization.md).

    Success is d(next achieved goal, relabelled goal) < ``success_threshold``, the rule of panda-gym and
    gymnasium-robotics. The positional arguments and HER's keyword arguments are those of SB3's ``HerReplayBuffer``.

    :param terminate_on_success: make a relabelled transition that reaches its goal terminal
    :param success_threshold: the success radius; default: the env's (``success_threshold`` of a
        :class:`~sb3_hybrid_ddpg.wrappers.HybridRewardWrapper`, else ``distance_threshold`` of the unwrapped env or
        of its ``task``, as in panda-gym)
    """

    def __init__(
        self,
        *args: Any,
        terminate_on_success: bool = True,
        success_threshold: float | None = None,
        **kwargs: Any,
    ) -> None:
        if success_threshold is not None and not success_threshold > 0:
            raise ValueError(f"success_threshold must be > 0, got {success_threshold!r}")
        check_her_kwargs(kwargs)
        super().__init__(*args, **kwargs)
        self.terminate_on_success = bool(terminate_on_success)
        self.success_threshold = success_threshold
        self._relabelled_goals: np.ndarray | None = None

    def _threshold(self) -> float:
        if self.success_threshold is None:
            assert self.env is not None, "call set_env() after loading the buffer"
            self.success_threshold = success_threshold_of(self.env.get_attr("unwrapped", [0])[0], self.env)
        return self.success_threshold

    def _sample_goals(self, batch_indices: np.ndarray, env_indices: np.ndarray) -> np.ndarray:
        self._relabelled_goals = super()._sample_goals(batch_indices, env_indices)
        return self._relabelled_goals

    def _get_virtual_samples(
        self, batch_indices: np.ndarray, env_indices: np.ndarray, env: VecNormalize | None = None
    ) -> DictReplayBufferSamples:
        data = super()._get_virtual_samples(batch_indices, env_indices, env)
        return self._terminal_at_success(data, batch_indices, env_indices, self._relabelled_goals)

    def _get_real_samples(
        self, batch_indices: np.ndarray, env_indices: np.ndarray, env: VecNormalize | None = None
    ) -> DictReplayBufferSamples:
        data = super()._get_real_samples(batch_indices, env_indices, env)
        goals = self.observations["desired_goal"][batch_indices, env_indices]
        return self._terminal_at_success(data, batch_indices, env_indices, goals)

    def _terminal_at_success(
        self, data: DictReplayBufferSamples, batch_indices: np.ndarray, env_indices: np.ndarray, goals: Any
    ) -> DictReplayBufferSamples:
        if not self.terminate_on_success or not len(batch_indices):
            return data
        achieved = self.next_observations["achieved_goal"][batch_indices, env_indices]
        reached = goal_distance(achieved, goals) < self._threshold()
        dones = th.maximum(data.dones, self.to_torch(reached.astype(np.float32)).reshape(-1, 1))
        return data._replace(dones=dones)


def success_threshold_of(unwrapped: Any, vec_env: Any) -> float:
    """The success radius of a goal env: a hybrid wrapper's, else the env's or its task's ``distance_threshold``."""
    try:
        wrapper_threshold = vec_env.get_attr("success_threshold", [0])[0]
    except AttributeError:
        wrapper_threshold = None
    for value in (
        wrapper_threshold,
        getattr(unwrapped, "distance_threshold", None),
        getattr(getattr(unwrapped, "task", None), "distance_threshold", None),
    ):
        if value is not None:
            return float(value)
    raise ValueError("success_threshold is needed: the env has no distance_threshold (pass success_threshold=...)")


def her_samples(buffer: HerReplayBuffer, flat: np.ndarray, env: VecNormalize | None = None) -> DictReplayBufferSamples:
    """The batch of ``buffer``'s transitions at flat indices ``row * n_envs + env``, the first ``her_ratio`` of them
    relabelled, as SB3's ``HerReplayBuffer.sample`` builds it from its indices (its ``_get_real_samples`` and
    ``_get_virtual_samples``, in one pass over the stored arrays): the real ones first, then the relabelled ones
    (``np.roll(flat, -int(her_ratio * len(flat)))`` is the batch's order)."""
    n_virtual = int(buffer.her_ratio * len(flat))
    rows, envs = np.unravel_index(np.roll(flat, -n_virtual), buffer.ep_length.shape)
    n_real = len(flat) - n_virtual
    obs = {key: array[rows, envs] for key, array in buffer.observations.items()}
    next_obs = {key: array[rows, envs] for key, array in buffer.next_observations.items()}
    rewards = buffer.rewards[rows, envs].astype(np.float32)
    if n_virtual:
        virtual_rows, virtual_envs = rows[n_real:], envs[n_real:]
        infos: Any = (
            copy.deepcopy(buffer.infos[virtual_rows, virtual_envs])
            if buffer.copy_info_dict
            else [{} for _ in range(n_virtual)]
        )
        goals = buffer._sample_goals(virtual_rows, virtual_envs)
        obs["desired_goal"][n_real:] = goals
        next_obs["desired_goal"][n_real:] = goals  # the next observation's goal is the relabelled one too
        assert buffer.env is not None, "HerReplayBuffer needs a VecEnv to compute the relabelled rewards"
        rewards[n_real:] = buffer.env.env_method(
            "compute_reward", next_obs["achieved_goal"][n_real:], goals, infos, indices=[0]
        )[0].astype(np.float32)
    goals_as_stored = obs["desired_goal"].copy()  # before normalisation: what success is measured against
    normalized: Any = buffer._normalize_obs(obs, env), buffer._normalize_obs(next_obs, env)
    samples = DictReplayBufferSamples(
        observations={key: buffer.to_torch(value) for key, value in normalized[0].items()},
        actions=buffer.to_torch(buffer.actions[rows, envs]),
        next_observations={key: buffer.to_torch(value) for key, value in normalized[1].items()},
        # Only the dones that are not timeouts, as SB3's.
        dones=buffer.to_torch(buffer.dones[rows, envs] * (1 - buffer.timeouts[rows, envs])).reshape(-1, 1),
        rewards=buffer.to_torch(buffer._normalize_reward(rewards.reshape(-1, 1), env)),
    )
    if isinstance(buffer, SuccessTerminalHerReplayBuffer):
        samples = buffer._terminal_at_success(samples, rows, envs, goals_as_stored)
    return samples
