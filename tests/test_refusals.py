"""Issue #41 (item 24): the library's parts refuse a bad value in one message that names it."""

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3 import DDPG

import sb3_hybrid_ddpg  # noqa: F401  (registers the envs)
from sb3_hybrid_ddpg import (
    EpisodeRankedHerReplayBuffer,
    HybridRewardWrapper,
    RewardRankedDictReplayBuffer,
    RewardRankedReplayBuffer,
)


@pytest.mark.parametrize(
    ("env_id", "buffer", "kwargs", "error", "message"),
    [
        ("KukaReachGoal-v0", RewardRankedReplayBuffer, {}, ValueError, "use RewardRankedDictReplayBuffer"),
        ("KukaReach-v0", RewardRankedDictReplayBuffer, {}, ValueError, "use RewardRankedReplayBuffer"),
        ("KukaReach-v0", RewardRankedReplayBuffer, {"priority_weight": "0.5"}, TypeError, "priority_weight"),
        ("KukaReach-v0", RewardRankedReplayBuffer, {"drop_fraction": float("nan")}, ValueError, "drop_fraction"),
        ("KukaReach-v0", RewardRankedReplayBuffer, {"rerank_fraction": True}, TypeError, "rerank_fraction"),
        ("KukaReachGoal-v0", EpisodeRankedHerReplayBuffer, {"n_sampled_goal": -1}, ValueError, "n_sampled_goal"),
        ("KukaReachGoal-v0", EpisodeRankedHerReplayBuffer, {"goal_selection_strategy": "bogus"}, ValueError, "bogus"),
        ("KukaReachGoal-v0", EpisodeRankedHerReplayBuffer, {"priority_fraction": "x"}, TypeError, "priority_fraction"),
    ],
)
def test_a_buffer_refuses_a_bad_value_naming_it(env_id, buffer, kwargs, error, message):
    policy = "MultiInputPolicy" if "Goal" in env_id else "MlpPolicy"
    with pytest.raises(error, match=message):
        DDPG(policy, env_id, replay_buffer_class=buffer, replay_buffer_kwargs=kwargs, buffer_size=100)


@pytest.mark.parametrize(
    ("kwargs", "error", "message"),
    [
        ({"sparse_reward": float("nan")}, ValueError, "sparse_reward must be a finite number"),
        ({"zone1_reward": float("inf")}, ValueError, "zone1_reward"),
        ({"direction_reward": "1"}, TypeError, "direction_reward must be a number"),
        ({"distance_scale": float("nan")}, ValueError, "distance_scale"),
        ({"success_threshold": float("inf")}, ValueError, "success_threshold"),
    ],
)
def test_the_hybrid_reward_refuses_a_constant_that_is_not_a_finite_number(kwargs, error, message):
    env = gym.make("KukaReach-v0")
    with pytest.raises(error, match=message):
        HybridRewardWrapper(env, **kwargs)
    env.close()


@pytest.mark.parametrize(
    ("target", "message"),
    [
        ([1, 2], "three finite numbers"),
        ("abc", "three finite numbers"),
        ([0.5, 0.0, float("nan")], "three finite numbers"),
        ([5, 5, 5], "beyond its reach"),
    ],
)
@pytest.mark.parametrize("env_id", ["KukaReach-v0", "KukaReachGoal-v0"])
def test_a_target_that_is_not_a_reachable_point_is_refused(env_id, target, message):
    env = gym.make(env_id)
    with pytest.raises(ValueError, match=message):
        env.reset(seed=0, options={"target_position": target})
    _, info = env.reset(seed=0, options={"target_position": [0.5, 0.0, 0.2]})  # a reachable one is taken as given
    np.testing.assert_allclose(info["target_position"], [0.5, 0.0, 0.2])
    env.close()
