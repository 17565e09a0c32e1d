"""Episodes that follow from a run's seed, for envs that re-seed themselves at an unseeded reset."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np


class SeededResets(gym.Wrapper):
    """Every episode a function of the last seed given: a reset without a seed passes the env one drawn from a
    generator seeded by the last seeded reset (none before any: the env's own behaviour).

    Gymnasium's envs keep drawing from their generator at ``reset(seed=None)``, and SB3 seeds a vectorised env once,
    at its first reset. panda-gym's tasks instead make a new generator at every reset, from OS entropy when no seed
    comes (``self.task.np_random, seed = seeding.np_random(seed)`` in ``RobotTaskEnv.reset``; panda-gym issue #94,
    open): with ``seed=`` alone, a PandaPush-v3 run repeats its first episode and no other. Wrapped, it repeats
    every episode. The episodes' distribution is unchanged: each is the env's own reset under a seed.
    """

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self._seeds: np.random.Generator | None = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        if seed is not None:
            self._seeds = np.random.default_rng(seed)
        elif self._seeds is not None:
            seed = int(self._seeds.integers(2**31))
        return self.env.reset(seed=seed, options=options)
