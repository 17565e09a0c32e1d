"""What a run records in its ``run.json``: what was actually built and trained (the reward's and the buffer's
constants, the policy, the normalisation), the versions of the packages and the commit."""

from __future__ import annotations

import json
import subprocess
import time
from importlib import metadata
from pathlib import Path
from typing import Any

from stable_baselines3 import HerReplayBuffer
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.vec_env import VecEnv, VecNormalize

from .factory import policy_name
from .ranking import own_constants
from .wrappers import HybridRewardWrapper

_PACKAGES = (
    "sb3-hybrid-ddpg",
    "stable-baselines3",
    "sbx-rl",
    "jax",
    "gymnasium",
    "torch",
    "numpy",
    "pybullet",
    "optuna",
)


def normalization_of(env: VecEnv) -> dict[str, Any] | None:
    """What ``VecNormalize`` was built with (None: no normalisation)."""
    if not isinstance(env, VecNormalize):
        return None
    names = ("norm_obs", "norm_reward", "clip_obs", "clip_reward", "gamma", "epsilon")
    return {name: getattr(env, name) for name in names}


def describe(
    algo: str,
    env_id: str,
    variant: str,
    seed: int,
    n_envs: int,
    her: bool,
    timesteps: int,
    hyperparams: dict[str, Any],
    model: OffPolicyAlgorithm,
    env: VecEnv,
) -> dict[str, Any]:
    """``run.json``: what is actually trained, with the reward's and the buffer's constants as built."""
    wrapper = _hybrid_wrapper(env)
    buffer = model.replay_buffer
    buffer_kwargs = dict(model.replay_buffer_kwargs or {})
    for name in own_constants(type(buffer)):  # the package's buffers' constants as built (SB3's take none)
        if hasattr(buffer, name):
            buffer_kwargs[name] = getattr(buffer, name)
    # What was trained: a native-reward run does not list the entry's HybridRewardWrapper.
    recorded = {k: v for k, v in hyperparams.items() if k != "env_wrapper" or wrapper is not None}
    recorded["policy"] = policy_name(hyperparams, env)
    return {
        "status": "running",
        "algo": algo,
        "env_id": env_id,
        "variant": variant,
        "seed": seed,
        "n_envs": n_envs,
        # What was built: HER whether --her asked for it or the entry's buffer is HER's; the policy SB3 was given.
        "her": isinstance(buffer, HerReplayBuffer),
        "timesteps": timesteps,
        "reward": {"wrapper": "HybridRewardWrapper", **wrapper.constants()} if wrapper else "native",
        "buffer": {"class": f"{type(buffer).__module__}.{type(buffer).__qualname__}", "kwargs": buffer_kwargs},
        "policy_class": f"{type(model.policy).__module__}.{type(model.policy).__qualname__}",
        "backend": "sbx" if type(model).__module__.startswith("sbx.") else "sb3",
        # What was built: the observation (and reward) normalisation, as VecNormalize holds it.
        "normalization": normalization_of(env),
        "hyperparams": json.loads(json.dumps(recorded, default=str)),
        "versions": {name: _version(name) for name in _PACKAGES},
        "commit": _commit(),
        "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }


def _hybrid_wrapper(env: VecEnv) -> HybridRewardWrapper | None:
    layer = env.envs[0]  # type: ignore[attr-defined]
    while hasattr(layer, "env"):
        if isinstance(layer, HybridRewardWrapper):
            return layer
        layer = layer.env
    return None


def _version(name: str) -> str | None:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


def _commit() -> str | None:
    """The project's git commit when it runs from a checkout (an editable install), else None."""
    root = Path(__file__).resolve().parents[1]
    try:
        found = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "--show-toplevel", "HEAD"], capture_output=True, text=True, check=True
        ).stdout.split()
    except (OSError, subprocess.CalledProcessError):
        return None
    return found[1] if Path(found[0]).resolve() == root else None
