"""PyBullet environments of sb3-hybrid-ddpg, installed as ``sb3_hybrid_ddpg.envs``.

The source lives in the repository's top-level ``envs/`` folder; ``pyproject.toml`` maps it onto the
``sb3_hybrid_ddpg.envs`` package (``package-dir``), so no generic ``envs`` module reaches site-packages.
"""

from .kuka_reach import WORKSPACE_HIGH, WORKSPACE_LOW, KukaReachEnv, KukaReachGoalEnv

__all__ = ["WORKSPACE_HIGH", "WORKSPACE_LOW", "KukaReachEnv", "KukaReachGoalEnv"]
