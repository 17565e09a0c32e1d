"""A batch of a flat or Dict replay buffer's transitions at flat indices ``row * n_envs + env``, built as the buffer's
own ``sample`` builds it: the ranked and the prioritized buffers draw their indices, this makes SB3's batch of them."""

from __future__ import annotations

from functools import partial
from typing import Any

import numpy as np
from stable_baselines3.common.type_aliases import DictReplayBufferSamples, ReplayBufferSamples
from stable_baselines3.common.vec_env import VecNormalize


def take(buffer: Any, array: Any, flat: np.ndarray) -> Any:
    """``array`` (or each array of a dict) of ``buffer`` at flat indices ``row * n_envs + env``: one fancy index on a
    ``(buffer_size * n_envs, ...)`` view is cheaper than ``(rows, envs)`` on the array."""
    if isinstance(array, dict):
        return {key: take(buffer, value, flat) for key, value in array.items()}
    return array.reshape(buffer.buffer_size * buffer.n_envs, *array.shape[2:])[flat]


def gather_samples(buffer: Any, flat: np.ndarray, env: VecNormalize | None = None) -> Any:
    """The batch of ``buffer``'s transitions at flat indices ``row * n_envs + env``, as its own ``sample`` returns it
    (observations and rewards normalised by ``env``; dones without the timeouts, as ``ReplayBuffer._get_samples``)."""
    if buffer.optimize_memory_usage:  # the next observation is the same env's in the next row (flat buffers only)
        next_obs = take(buffer, buffer.observations, (flat + buffer.n_envs) % (buffer.buffer_size * buffer.n_envs))
    else:
        next_obs = take(buffer, buffer.next_observations, flat)
    obs = buffer._normalize_obs(take(buffer, buffer.observations, flat), env)
    next_obs = buffer._normalize_obs(next_obs, env)
    dones = (take(buffer, buffer.dones, flat) * (1 - take(buffer, buffer.timeouts, flat))).reshape(-1, 1)
    rewards = buffer._normalize_reward(take(buffer, buffer.rewards, flat).reshape(-1, 1), env)
    # Fancy indexing gathered fresh arrays, not views of the buffer: torch may take them without a second copy.
    tensor = partial(buffer.to_torch, copy=False)
    actions, dones, rewards = tensor(take(buffer, buffer.actions, flat)), tensor(dones), tensor(rewards)
    if isinstance(obs, dict):
        return DictReplayBufferSamples(
            {k: tensor(v) for k, v in obs.items()},
            actions,
            {k: tensor(v) for k, v in next_obs.items()},
            dones,
            rewards,
        )
    return ReplayBufferSamples(tensor(obs), actions, tensor(next_obs), dones, rewards)
