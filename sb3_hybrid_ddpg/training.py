"""Train and evaluate stock SB3 algorithms with the paper's parts, from rl-zoo3-style hyperparameters."""

from __future__ import annotations

import json
import math
from importlib import resources
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import yaml
from stable_baselines3 import DDPG, SAC, TD3, HerReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.noise import NormalActionNoise
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.vec_env import VecEnv

from .buffers import RewardRankedDictReplayBuffer, RewardRankedReplayBuffer
from .callbacks import RewardTermsCallback
from .wrappers import HybridRewardWrapper

ALGOS: dict[str, type[OffPolicyAlgorithm]] = {"ddpg": DDPG, "td3": TD3, "sac": SAC}
#: The ablation variants: which reward (None = the env's native dense -d) and whether the buffer is ranked.
VARIANTS: dict[str, dict[str, Any]] = {
    "original": {"zone_shaping": None, "ranked_buffer": False},
    "hybrid": {"zone_shaping": "paper", "ranked_buffer": False},
    "ranked": {"zone_shaping": None, "ranked_buffer": True},
    "paper": {"zone_shaping": "paper", "ranked_buffer": True},
    "potential": {"zone_shaping": "potential", "ranked_buffer": True},
}
# Keys of the rl-zoo3 entries that this module translates itself instead of passing to the algorithm.
_ZOO_ONLY_KEYS = {
    "n_timesteps",
    "policy",
    "env_wrapper",
    "replay_buffer_class",
    "replay_buffer_kwargs",
    "noise_type",
    "noise_std",
    "env_kwargs",
    "monitor_kwargs",
    "n_envs",
    "normalize",
    "callback",
}


def load_hyperparams(algo: str, env_id: str = "KukaReach-v0") -> dict[str, Any]:
    """The shipped rl-zoo3 entry ``hyperparams/<algo>.yml`` for ``env_id``."""
    if algo not in ALGOS:
        raise ValueError(f"algo must be one of {sorted(ALGOS)}, got {algo!r}")
    # The top-level hyperparams/ folder, installed as the data package sb3_hybrid_ddpg.hyperparams.
    entries = yaml.safe_load((resources.files("sb3_hybrid_ddpg.hyperparams") / f"{algo}.yml").read_text())
    if env_id not in entries:
        raise ValueError(f"hyperparams/{algo}.yml has no entry for {env_id!r}; it has {sorted(entries)}")
    return dict(entries[env_id])


def reward_kwargs_of(hyperparams: dict[str, Any]) -> dict[str, Any]:
    """The ``HybridRewardWrapper`` kwargs of an rl-zoo3 entry's ``env_wrapper`` (empty if none)."""
    for wrapper in hyperparams.get("env_wrapper") or []:
        if isinstance(wrapper, dict) and "sb3_hybrid_ddpg.wrappers.HybridRewardWrapper" in wrapper:
            return dict(wrapper["sb3_hybrid_ddpg.wrappers.HybridRewardWrapper"] or {})
    return {}


def make_env(
    env_id: str,
    variant: str,
    n_envs: int = 1,
    seed: int | None = None,
    env_kwargs: dict[str, Any] | None = None,
    reward_kwargs: dict[str, Any] | None = None,
) -> VecEnv:
    """A vectorised env for ``variant``: Monitor outside the reward wrapper, so it reports the trained return."""
    shaping = _variant(variant)["zone_shaping"]
    env_kwargs = dict(env_kwargs or {})

    def make() -> gym.Env:
        env = gym.make(env_id, **env_kwargs)
        if shaping is not None:
            env = HybridRewardWrapper(env, **{**(reward_kwargs or {}), "zone_shaping": shaping})
        return Monitor(env, info_keywords=("is_success",))

    return make_vec_env(make, n_envs=n_envs, seed=seed)


def build_model(
    algo: str,
    env: VecEnv,
    variant: str,
    hyperparams: dict[str, Any],
    seed: int | None = None,
    tensorboard_log: str | None = None,
    verbose: int = 0,
) -> OffPolicyAlgorithm:
    """Stock SB3 ``algo`` configured from an rl-zoo3 entry, with the variant's buffer."""
    kwargs = {k: v for k, v in hyperparams.items() if k not in _ZOO_ONLY_KEYS}
    if hyperparams.get("noise_type") == "normal":
        n_actions = env.action_space.shape[-1]  # type: ignore[index]
        std = float(hyperparams.get("noise_std", 0.1))
        kwargs["action_noise"] = NormalActionNoise(np.zeros(n_actions), std * np.ones(n_actions))
    if _variant(variant)["ranked_buffer"]:
        dict_obs = isinstance(env.observation_space, gym.spaces.Dict)
        kwargs["replay_buffer_class"] = RewardRankedDictReplayBuffer if dict_obs else RewardRankedReplayBuffer
        kwargs["replay_buffer_kwargs"] = _zoo_dict(hyperparams.get("replay_buffer_kwargs"))
    elif hyperparams.get("replay_buffer_class") == "HerReplayBuffer":  # the goal-conditioned entries
        kwargs["replay_buffer_class"] = HerReplayBuffer
        kwargs["replay_buffer_kwargs"] = _zoo_dict(hyperparams.get("replay_buffer_kwargs"))
    return ALGOS[algo](
        hyperparams.get("policy", "MlpPolicy"),
        env,
        seed=seed,
        tensorboard_log=tensorboard_log,
        verbose=verbose,
        **kwargs,
    )


def default_callbacks() -> list[BaseCallback]:
    return [RewardTermsCallback()]


def evaluate(
    model: OffPolicyAlgorithm,
    env_id: str = "KukaReach-v0",
    n_episodes: int = 100,
    seed: int = 10_000,
    env_kwargs: dict[str, Any] | None = None,
    frames: list[np.ndarray] | None = None,
    n_recorded: int = 0,
    batch: int = 32,
) -> dict[str, float]:
    """Deterministic test episodes (the paper's "test rounds") on the native env.

    Episode ``i`` starts from ``reset(seed=seed + i)``; up to ``batch`` episodes run side by side so that
    the policy is queried once per step for all of them (1 when frames are recorded).

    :return: success rate with a Wilson 95 % interval, mean episode length and mean final distance
    """
    render = frames is not None and n_recorded > 0
    envs = [
        gym.make(env_id, render_mode="rgb_array" if render else None, **(env_kwargs or {}))
        for _ in range(1 if render else max(1, min(batch, n_episodes)))
    ]
    successes, lengths, distances = [], [], []
    # slot -> (episode index, observation, length so far); episodes are dealt to slots as they free up.
    slots: dict[int, tuple[int, Any, int]] = {}
    next_episode = 0
    while slots or next_episode < n_episodes:
        for slot, env in enumerate(envs):
            if slot not in slots and next_episode < n_episodes:
                slots[slot] = (next_episode, env.reset(seed=seed + next_episode)[0], 0)
                next_episode += 1
        order = sorted(slots)
        actions, _ = model.predict(_stack([slots[slot][1] for slot in order]), deterministic=True)
        for slot, action in zip(order, actions, strict=True):
            episode, _, length = slots[slot]
            obs, _, terminated, truncated, info = envs[slot].step(action)
            if render and episode < n_recorded and frames is not None:
                frames.append(envs[slot].render())  # type: ignore[arg-type]
            slots[slot] = (episode, obs, length + 1)
            if terminated or truncated:
                del slots[slot]
                successes.append(bool(info["is_success"]))
                lengths.append(length + 1)
                distances.append(float(info["distance"]))
    for env in envs:
        env.close()
    rate = float(np.mean(successes))
    low, high = wilson_interval(int(np.sum(successes)), n_episodes)
    return {
        "episodes": n_episodes,
        "success_rate": rate,
        "success_ci_low": low,
        "success_ci_high": high,
        "mean_episode_length": float(np.mean(lengths)),
        "mean_final_distance": float(np.mean(distances)),
    }


def _stack(observations: list[Any]) -> Any:
    """A batch of observations, flat or ``Dict``, as ``model.predict`` takes it."""
    if isinstance(observations[0], dict):
        return {key: np.stack([o[key] for o in observations]) for key in observations[0]}
    return np.stack(observations)


def wilson_interval(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion."""
    if n == 0:
        return 0.0, 1.0
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)


def save_json(path: Path, data: dict[str, Any]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, indent=2) + "\n")


def _zoo_dict(value: dict[str, Any] | str | None) -> dict[str, Any]:
    """An rl-zoo3 kwargs entry: a dict, or a string such as "dict(n_sampled_goal=4)"."""
    if isinstance(value, str):
        return dict(eval(value, {"__builtins__": {}, "dict": dict}))
    return dict(value or {})


def _variant(name: str) -> dict[str, Any]:
    if name not in VARIANTS:
        raise ValueError(f"variant must be one of {sorted(VARIANTS)}, got {name!r}")
    return VARIANTS[name]


__all__ = [
    "ALGOS",
    "VARIANTS",
    "build_model",
    "default_callbacks",
    "evaluate",
    "load_hyperparams",
    "make_env",
    "reward_kwargs_of",
    "wilson_interval",
]
