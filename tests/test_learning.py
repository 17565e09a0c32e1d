"""Learning works: the shipped defaults on a bounded budget (``make test-slow``, a few minutes per test)."""

import numpy as np
import pytest

from sb3_hybrid_ddpg.config import DEFAULT_VARIANT, load_hyperparams, reward_kwargs_of
from sb3_hybrid_ddpg.evaluation import evaluate
from sb3_hybrid_ddpg.factory import build_model, make_env


class RandomPolicy:
    def __init__(self, seed):
        self.rng = np.random.default_rng(seed)

    def predict(self, obs, deterministic=True):
        return self.rng.uniform(-1, 1, size=(len(obs), 7)), None


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1])
def test_default_configuration_learns_to_reach(seed):
    hp = load_hyperparams("ddpg")
    env = make_env(
        "KukaReach-v0", DEFAULT_VARIANT, seed=seed, env_kwargs=hp["env_kwargs"], reward_kwargs=reward_kwargs_of(hp)
    )
    model = build_model("ddpg", env, DEFAULT_VARIANT, hp, seed=seed)
    model.learn(hp["n_timesteps"])  # the shipped budget
    env.close()
    trained = evaluate(model, n_episodes=20)["success_rate"]
    random = evaluate(RandomPolicy(seed), n_episodes=20)["success_rate"]
    # The default was at 99.9-100 % on 5 seeds at its 25k steps (speed_final3, docs/benchmarks.md).
    assert trained >= 0.8 and trained > random + 0.4, (trained, random)
