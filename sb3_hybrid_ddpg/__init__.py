"""The improved DDPG of Dong et al. (2023) as drop-in parts for Stable-Baselines3.

Importing this package registers the Gymnasium ids in :data:`ENV_IDS` with string entry points, so
PyBullet (and torch) are only imported when an environment (or a class below) is used.
"""

from __future__ import annotations

import importlib
from typing import Any

from gymnasium.envs.registration import register, registry

__version__ = "0.2.0"

#: Gymnasium ids registered by this package, with their entry points and default kwargs.
ENV_IDS: dict[str, tuple[str, dict[str, Any]]] = {
    "KukaReach-v0": ("sb3_hybrid_ddpg.envs.kuka_reach:KukaReachEnv", {}),
    "KukaReachGoal-v0": ("sb3_hybrid_ddpg.envs.kuka_reach:KukaReachGoalEnv", {}),
    # The same task on other arms of pybullet_data (issue #39); panda-gym has PandaReach-v3, hence Franka.
    "FrankaReach-v0": ("sb3_hybrid_ddpg.envs.kuka_reach:KukaReachEnv", {"robot": "franka_panda"}),
    "FrankaReachGoal-v0": ("sb3_hybrid_ddpg.envs.kuka_reach:KukaReachGoalEnv", {"robot": "franka_panda"}),
    "XArm6Reach-v0": ("sb3_hybrid_ddpg.envs.kuka_reach:KukaReachEnv", {"robot": "xarm6"}),
    "XArm6ReachGoal-v0": ("sb3_hybrid_ddpg.envs.kuka_reach:KukaReachGoalEnv", {"robot": "xarm6"}),
}

for _env_id, (_entry_point, _kwargs) in ENV_IDS.items():
    if _env_id not in registry:
        # 1,000 steps per episode, as in the paper (§4.2).
        register(id=_env_id, entry_point=_entry_point, max_episode_steps=1000, kwargs=_kwargs)

_LAZY = {
    "HybridRewardWrapper": "sb3_hybrid_ddpg.wrappers",
    "SeededResets": "sb3_hybrid_ddpg.seeding",
    "RewardTermsCallback": "sb3_hybrid_ddpg.callbacks",
    "RewardRankedReplayBuffer": "sb3_hybrid_ddpg.buffers",
    "RewardRankedDictReplayBuffer": "sb3_hybrid_ddpg.buffers",
    "EpisodeRankedHerReplayBuffer": "sb3_hybrid_ddpg.her",
    "SuccessTerminalHerReplayBuffer": "sb3_hybrid_ddpg.her",
    "train_run": "sb3_hybrid_ddpg.runs",
}

__all__ = ["ENV_IDS", "__version__", *_LAZY]


def __getattr__(name: str) -> Any:
    # Lazy imports keep ``import sb3_hybrid_ddpg`` free of torch and PyBullet.
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
