"""SeededResets: every episode follows from the seed, for envs that re-seed themselves at an unseeded reset."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from sb3_hybrid_ddpg.seeding import SeededResets


class Reseeding(gym.Env):
    """A start drawn from a generator made anew at each reset, from OS entropy without a seed (as panda-gym's task)."""

    observation_space = gym.spaces.Box(0, 1, (1,))
    action_space = gym.spaces.Box(0, 1, (1,))

    def reset(self, *, seed=None, options=None):
        return np.random.default_rng(seed).random(1).astype(np.float32), {}


def starts(env: gym.Env, seed: int | None, episodes: int = 5) -> list[float]:
    return [float(env.reset(seed=seed if i == 0 else None)[0][0]) for i in range(episodes)]


def test_every_episode_follows_from_the_seed() -> None:
    assert starts(Reseeding(), 0)[0] == starts(Reseeding(), 0)[0]  # the env alone repeats its first episode
    assert starts(Reseeding(), 0)[1:] != starts(Reseeding(), 0)[1:]  # and no other
    wrapped = starts(SeededResets(Reseeding()), 0)
    assert wrapped == starts(SeededResets(Reseeding()), 0) and len(set(wrapped)) == 5  # every one, all different
    assert wrapped[0] == starts(Reseeding(), 0)[0]  # the seeded reset is the env's own
    assert wrapped[1:] != starts(SeededResets(Reseeding()), 1)[1:]
    # A new seed starts the sequence again; with no seed ever given the env is left to itself.
    env = SeededResets(Reseeding())
    assert starts(env, 0) == starts(env, 0)
    assert starts(SeededResets(Reseeding()), None)[1:] != starts(SeededResets(Reseeding()), None)[1:]


def test_panda_push_repeats_every_episode_wrapped() -> None:
    pytest.importorskip("panda_gym")

    def goals(wrap: bool) -> list[np.ndarray]:
        env = gym.make("PandaPush-v3")
        env = SeededResets(env) if wrap else env
        found = [env.reset(seed=3 if i == 0 else None)[0]["desired_goal"] for i in range(3)]
        env.close()
        return found

    assert not np.array_equal(goals(False)[1], goals(False)[1])  # panda-gym issue #94: if this fails, it is fixed
    first, second = goals(True), goals(True)
    assert all(np.array_equal(a, b) for a, b in zip(first, second, strict=True))
    assert not np.array_equal(first[1], first[2])


def test_the_package_envs_repeat_every_episode_of_a_seed() -> None:
    pytest.importorskip("panda_gym")
    from sb3_hybrid_ddpg.factory import make_env

    def goals(seed: int) -> list[np.ndarray]:
        env = make_env("PandaPush-v3", "original", seed=seed)
        found = [env.reset()["desired_goal"].copy()]
        for _ in range(2 * 50):  # two episodes of 50 steps: the vectorised env resets itself
            obs, _, dones, _ = env.step(np.zeros((1, 3)))
            if dones[0]:
                found.append(obs["desired_goal"].copy())
        env.close()
        return found

    first = goals(0)
    assert len(first) == 3 and all(np.array_equal(a, b) for a, b in zip(first, goals(0), strict=True))
    assert not np.array_equal(first[1], goals(1)[1])
