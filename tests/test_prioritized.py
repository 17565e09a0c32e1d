"""Prioritized replay (sb3_hybrid_ddpg.prioritized): the tree, the sampling law and weights against naive references,
the beta schedule, the write-back of each gradient step, the algorithms, save / load and the refusals."""

from __future__ import annotations

import copy
import pickle
import re
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from scipy import stats
from stable_baselines3 import DDPG, DQN, PPO, SAC, TD3
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.type_aliases import DictReplayBufferSamples, ReplayBufferSamples
from stable_baselines3.common.vec_env import VecNormalize

from sb3_hybrid_ddpg.prioritized import (
    PrioritizedDictReplayBuffer,
    PrioritizedHerReplayBuffer,
    PrioritizedReplayBuffer,
    prioritized,
)
from sb3_hybrid_ddpg.priority_tree import PriorityTree
from sb3_hybrid_ddpg.weighted_loss import STATE, Batch, weighted

BOX = gym.spaces.Box(-1, 1, (3,), dtype=np.float32)
ACTION = gym.spaces.Box(-1, 1, (2,), dtype=np.float32)


def filled(n_rows, n_envs=1, cls=PrioritizedReplayBuffer, size=None, **kwargs):
    """A buffer of ``n_rows`` rows whose observation's first entry is the flat index ``row * n_envs + env``."""
    space = gym.spaces.Dict({"observation": BOX, "desired_goal": BOX}) if cls is PrioritizedDictReplayBuffer else BOX
    buffer = cls(size or n_rows * n_envs, space, ACTION, n_envs=n_envs, **kwargs)  # SB3 divides by n_envs
    for row in range(n_rows):
        flat = (row * n_envs + np.arange(n_envs, dtype=np.float32))[:, None] * np.ones((1, 3), dtype=np.float32)
        obs = {"observation": flat, "desired_goal": flat} if isinstance(space, gym.spaces.Dict) else flat
        buffer.add(obs, obs, np.zeros((n_envs, 2)), flat[:, 0], np.zeros(n_envs), [{}] * n_envs)
    return buffer


def first_entry(observations):
    return (observations["observation"] if isinstance(observations, dict) else observations)[:, 0].numpy()


@pytest.mark.parametrize("capacity", [1, 5, 4096, 4097, 140000])
def test_the_tree_matches_a_naive_array_with_repeated_indices_last_winning(capacity):
    rng = np.random.default_rng(capacity)
    tree, naive = PriorityTree(capacity), np.zeros(capacity)
    for _ in range(20):
        indices = rng.integers(0, capacity, size=rng.integers(1, 40))
        values = rng.random(len(indices)) + 0.01
        tree.update(indices, values)
        for index, value in zip(indices, values, strict=True):  # one by one: the last write wins
            naive[index] = value
        assert tree.minimum == pytest.approx(naive[naive > 0].min(), rel=1e-6)
    assert np.allclose(tree.leaves(np.arange(capacity)), naive)
    assert tree.total == pytest.approx(naive.sum())
    assert tree.minimum == pytest.approx(naive[naive > 0].min())
    prefixes = rng.random(500) * naive.sum()
    expected = np.searchsorted(np.cumsum(naive), prefixes, side="right")
    assert np.array_equal(tree.find(prefixes), expected)


@pytest.mark.parametrize("cls", [PrioritizedReplayBuffer, PrioritizedDictReplayBuffer])
@pytest.mark.parametrize("n_envs", [1, 2])
def test_batches_are_drawn_in_proportion_to_priority_and_carry_their_own_data(cls, n_envs):
    np.random.seed(0)
    buffer = filled(40, n_envs, cls, alpha=0.7)
    stored = 40 * n_envs
    td_errors = np.random.default_rng(1).exponential(1.0, stored)
    buffer.update_priorities(np.arange(stored), td_errors)
    counts = np.zeros(stored)
    for _ in range(400):
        batch = buffer.sample(64)
        assert isinstance(batch, DictReplayBufferSamples if cls is PrioritizedDictReplayBuffer else ReplayBufferSamples)
        # The sample's data is the transition at its index: the first entry stores the flat index.
        assert np.array_equal(first_entry(batch.observations), batch.indices)
        assert np.array_equal(batch.rewards.numpy().ravel(), batch.indices)
        counts += np.bincount(batch.indices, minlength=stored)
    expected = (np.abs(td_errors) + 1e-6) ** 0.7
    expected = expected / expected.sum() * counts.sum()
    assert stats.chisquare(counts, expected).pvalue > 1e-3
    uniform = np.full(stored, counts.sum() / stored)  # and the test can fail: uniform counts are rejected
    assert stats.chisquare(counts, uniform).pvalue < 1e-6


@pytest.mark.parametrize("progress", [0.0, 0.3, 1.0])
def test_importance_weights_equal_the_naive_formula(progress):
    np.random.seed(2)
    buffer = filled(50, 2, alpha=0.5, beta=0.4)
    td_errors = np.random.default_rng(3).normal(0, 2, 100)
    buffer.update_priorities(np.arange(100), td_errors)
    buffer.progress = progress
    batch = buffer.sample(128)
    beta = 0.4 + 0.6 * progress
    probabilities = (np.abs(td_errors) + 1e-6) ** 0.5
    probabilities /= probabilities.sum()
    weights = (100 * probabilities) ** -beta
    naive = weights[batch.indices] / weights.max()
    assert batch.weights.shape == (128, 1)
    assert np.allclose(batch.weights.numpy().ravel(), naive, rtol=1e-6)


def test_the_minimum_follows_its_leaf_raised_cleared_and_undercut():
    tree = PriorityTree(5000)
    tree.update(np.arange(5000), np.linspace(1.0, 2.0, 5000))
    assert tree.minimum == 1.0
    tree.update(np.array([0]), np.array([3.0]))  # the minimum's leaf raised: the next smallest
    assert tree.minimum == pytest.approx(1.0 + 1 / 4999, rel=1e-6)
    tree.update(np.array([1, 2]), np.array([0.0, 0.5]))  # one cleared (not counted), one below all
    assert tree.minimum == 0.5
    tree.update(np.array([2]), np.array([0.0]))
    assert tree.minimum == pytest.approx(1.0 + 3 / 4999, rel=1e-6)


def test_lap_priorities_are_clipped_at_one_and_its_weights_are_ones():
    buffer = filled(10, loss_adjusted=True, alpha=0.5)
    buffer.update_priorities(np.arange(10), np.array([0.01, 0.5, 1, 4, 9, 16, 0, 2, 0.2, 100.0]))
    buffer._flush()
    assert np.allclose(buffer.tree.leaves(np.arange(10)), [1, 1, 1, 2, 3, 4, 1, 2**0.5, 1, 10])
    assert np.all(buffer.sample(32).weights.numpy() == 1)


def test_new_transitions_enter_at_the_largest_priority_and_repeated_updates_keep_the_last():
    buffer = filled(4, size=8, alpha=1.0, epsilon=0.0)
    buffer.update_priorities(np.array([1, 2, 1, 1]), np.array([5.0, 3.0, 7.0, 2.0]))
    buffer.add(np.zeros((1, 3)), np.zeros((1, 3)), np.zeros((1, 2)), np.zeros(1), np.zeros(1), [{}])
    buffer._flush()
    # Index 1 took its last TD error (2), index 4 (new) the largest so far (7); 0 and 3 kept the initial 1.
    assert np.allclose(buffer.tree.leaves(np.arange(5)), [1, 2, 3, 1, 7])
    assert buffer.max_priority == 7


def test_an_overwritten_transition_restarts_at_the_largest_priority():
    buffer = filled(4, alpha=1.0, epsilon=0.0)
    buffer.update_priorities(np.array([0, 1]), np.array([0.1, 9.0]))
    buffer.add(np.zeros((1, 3)), np.zeros((1, 3)), np.zeros((1, 2)), np.zeros(1), np.zeros(1), [{}])  # row 0 again
    buffer._flush()
    assert np.allclose(buffer.tree.leaves(np.arange(4)), [9, 9, 1, 1])


def test_timeouts_are_not_terminal_and_vecnormalize_normalises():
    env = VecNormalize(make_vec_env("Pendulum-v1", n_envs=2, seed=0))
    buffer = PrioritizedReplayBuffer(300, env.observation_space, env.action_space, n_envs=2)
    env.reset()
    obs = env.get_original_obs()
    for _ in range(250):  # Pendulum truncates at 200: a timeout in every env
        action = np.array([env.action_space.sample() for _ in range(2)])
        _, _, dones, infos = env.step(action)
        next_obs = env.get_original_obs()
        buffer.add(obs, next_obs, action, env.get_original_reward(), dones, infos)
        obs = next_obs
    timeouts = np.flatnonzero(buffer.timeouts[: buffer.pos].ravel())
    assert len(timeouts) == 2
    buffer.update_priorities(timeouts, np.full(2, 1e6))  # drawn in (almost) every slice
    batch = buffer.sample(300, env)
    assert set(timeouts) <= set(batch.indices)
    assert np.all(buffer.dones.ravel()[timeouts] == 1) and np.all(batch.dones.numpy() == 0)
    stored = buffer.observations.reshape(-1, 3)[batch.indices]
    assert np.allclose(batch.observations.numpy(), env.normalize_obs(stored), atol=1e-5)


def test_the_weighted_loss_is_the_naive_weighted_mean_and_records_the_td_errors():
    weights = th.tensor([[1.0], [0.5], [0.25]])
    STATE.buffer = filled(3)
    STATE.batch = Batch(type("Samples", (), {"weights": weights, "indices": np.arange(3)})())
    try:
        q, target = th.tensor([[1.0], [2.0], [3.0]], requires_grad=True), th.tensor([[2.0], [0.0], [3.5]])
        loss = weighted(th.nn.functional.mse_loss)(q, target)
        assert loss.item() == pytest.approx(((weights * (q - target) ** 2).mean()).item())
        assert np.allclose(STATE.batch.td_errors.numpy(), [1.0, 2.0, 0.5])
    finally:
        STATE.buffer = STATE.batch = None
    # No batch out: the stock loss.
    assert weighted(th.nn.functional.mse_loss)(q, target).item() == pytest.approx(((q - target) ** 2).mean().item())


def test_each_gradient_step_writes_the_new_td_errors_back():
    model = prioritized(DDPG)(
        "MlpPolicy", "Pendulum-v1", learning_starts=100, replay_buffer_class=PrioritizedReplayBuffer, seed=0
    )
    model.learn(150)
    before, buffer_copy = copy.deepcopy(model.policy), copy.deepcopy(model.replay_buffer)
    state = np.random.get_state()
    model.train(gradient_steps=1, batch_size=32)
    np.random.set_state(state)
    batch = buffer_copy.sample(32)  # the same draw, outside an algorithm
    with th.no_grad():
        next_q = before.critic_target(batch.next_observations, before.actor_target(batch.next_observations))[0]
        target = batch.rewards + (1 - batch.dones) * model.gamma * next_q
        td = (target - before.critic(batch.observations, batch.actions)[0]).numpy().ravel()
    model.replay_buffer._flush()
    written = model.replay_buffer.tree.leaves(batch.indices)
    assert np.allclose(written, (np.abs(td) + 1e-6) ** 0.6, rtol=1e-4)


class _LogsBeta(PrioritizedReplayBuffer):
    def sample(self, batch_size, env=None):
        self.betas = [*getattr(self, "betas", []), self.current_beta]
        return super().sample(batch_size, env)


def test_beta_anneals_to_one_with_the_algorithms_progress():
    model = prioritized(TD3)(
        "MlpPolicy", "Pendulum-v1", learning_starts=50, replay_buffer_class=_LogsBeta,
        replay_buffer_kwargs={"beta": 0.4}, policy_kwargs={"net_arch": [16]}, seed=0,
    )  # fmt: skip
    model.learn(250)
    betas = np.array(model.replay_buffer.betas)
    assert np.all(np.diff(betas) >= 0)
    assert betas[0] == pytest.approx(0.4 + 0.6 * 50 / 250, abs=0.01)
    assert betas[-1] == pytest.approx(1.0, abs=0.01)


@pytest.mark.parametrize(
    ("algo", "env_id"), [(DDPG, "Pendulum-v1"), (TD3, "Pendulum-v1"), (SAC, "Pendulum-v1"), (DQN, "CartPole-v1")]
)
@pytest.mark.parametrize("loss_adjusted", [False, True])
def test_algorithms_train_update_priorities_and_survive_save_load(algo, env_id, loss_adjusted, tmp_path):
    kwargs = {"policy_kwargs": {"net_arch": [16]}, "learning_starts": 50, "seed": 0}
    cls = prioritized(algo)
    model = cls(
        "MlpPolicy", make_vec_env(env_id, n_envs=2, seed=0), replay_buffer_class=PrioritizedReplayBuffer,
        replay_buffer_kwargs={"loss_adjusted": loss_adjusted}, **kwargs,
    )  # fmt: skip
    model.learn(200)
    buffer = model.replay_buffer
    buffer._flush()
    stored = buffer.tree.leaves(np.arange(buffer.pos * 2))
    assert len(np.unique(stored)) > (1 if loss_adjusted else 50)  # priorities moved off their initial value
    model.save(tmp_path / "model")
    model.save_replay_buffer(tmp_path / "buffer")
    loaded = cls.load(tmp_path / "model", env=make_vec_env(env_id, n_envs=2, seed=1))
    loaded.load_replay_buffer(tmp_path / "buffer")
    state = np.random.get_state()
    first = buffer.sample_indices(64)
    np.random.set_state(state)
    again = loaded.replay_buffer.sample_indices(64)
    assert np.array_equal(first, again)
    assert np.array_equal(buffer.importance_weights(first), loaded.replay_buffer.importance_weights(again))
    loaded.learn(60, reset_num_timesteps=False)


def test_pickle_round_trip_keeps_pending_writes():
    buffer = filled(20, 2)
    buffer.update_priorities(np.arange(5), np.arange(5.0))
    copied = pickle.loads(pickle.dumps(buffer))
    np.random.seed(4)
    first = buffer.sample_indices(16)
    np.random.seed(4)
    again = copied.sample_indices(16)
    assert np.array_equal(first, again) and np.array_equal(
        buffer.importance_weights(first), copied.importance_weights(again)
    )


def test_sb3_contrib_algorithms_train_with_it():
    sb3_contrib = pytest.importorskip("sb3_contrib")
    for algo, kwargs in ((sb3_contrib.TQC, {"net_arch": [16]}), (sb3_contrib.CrossQ, {"net_arch": [16]})):
        model = prioritized(algo)(
            "MlpPolicy", "Pendulum-v1", learning_starts=50, batch_size=32, policy_kwargs=kwargs,
            replay_buffer_class=PrioritizedReplayBuffer, seed=0,
        )  # fmt: skip
        model.learn(120)
        model.replay_buffer._flush()
        assert len(np.unique(model.replay_buffer.tree.leaves(np.arange(120)))) > 50


def test_a_stock_algorithm_is_refused_at_its_first_batch():
    model = DDPG("MlpPolicy", "Pendulum-v1", learning_starts=20, replay_buffer_class=PrioritizedReplayBuffer)
    with pytest.raises(TypeError, match=r"DDPG ignores PrioritizedReplayBuffer.*prioritized\(DDPG\)"):
        model.learn(40)


def test_other_buffers_train_as_the_algorithm_itself():
    model = prioritized(TD3)("MlpPolicy", "Pendulum-v1", learning_starts=20, policy_kwargs={"net_arch": [8]})
    assert type(model.replay_buffer) is ReplayBuffer
    model.learn(40)


@pytest.mark.parametrize("algo", [PPO, int, "TD3"])
def test_prioritized_refuses_what_is_not_a_supported_algorithm(algo):
    with pytest.raises(TypeError, match="prioritized"):
        prioritized(algo)


def test_prioritized_refuses_an_algorithm_with_its_own_train():
    class Custom(TD3):
        def train(self, gradient_steps, batch_size=100):
            super().train(gradient_steps, batch_size)

    with pytest.raises(TypeError, match=r"Custom.train\(\) is not theirs"):
        prioritized(Custom)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"alpha": -1}, "alpha"),
        ({"alpha": float("inf")}, "alpha"),
        ({"beta": 1.5}, "beta"),
        ({"beta": "0.4"}, "beta"),
        ({"epsilon": -1e-6}, "epsilon"),
        ({"loss_adjusted": 1}, "loss_adjusted"),
        ({"optimize_memory_usage": True}, "optimize_memory_usage"),
    ],
)
def test_bad_arguments_are_refused_by_name(kwargs, name):
    with pytest.raises((TypeError, ValueError), match=name):
        PrioritizedReplayBuffer(10, BOX, ACTION, **kwargs)


def test_an_empty_buffer_and_mismatched_updates_are_refused():
    with pytest.raises(ValueError, match="empty"):
        PrioritizedReplayBuffer(10, BOX, ACTION).sample(4)
    with pytest.raises(ValueError, match="3 indices and 2 TD errors"):
        filled(5).update_priorities(np.arange(3), np.ones(2))


def test_the_documented_example_runs_as_written():
    text = (Path(__file__).resolve().parents[1] / "docs" / "prioritized.md").read_text()
    example = re.search(r"<!-- per-example -->\s*```python\n(.*?)```", text, re.S)
    assert example, "docs/prioritized.md lost its example"
    namespace: dict = {}
    exec(example.group(1), namespace)  # our own documentation
    model = namespace["model"]
    assert type(model).__name__ == "PrioritizedTD3" and model.num_timesteps == 300
    model.replay_buffer._flush()
    assert len(np.unique(model.replay_buffer.tree.leaves(np.arange(300)))) > 100  # the TD errors came back


def _goal_env(n_envs=1):
    return make_vec_env("KukaReachGoal-v0", n_envs=n_envs, seed=0, env_kwargs={"max_episode_steps": 10})


def _her(env, size=200, **kwargs):
    return PrioritizedHerReplayBuffer(
        size, env.observation_space, env.action_space, env=env, n_envs=env.num_envs, **kwargs
    )


def _play(buffer, env, steps):
    obs = env.reset()
    for _ in range(steps):
        action = np.array([env.action_space.sample() for _ in range(env.num_envs)])
        next_obs, rewards, dones, infos = env.step(action)
        stored_next = {k: v.copy() for k, v in next_obs.items()}
        for i, done in enumerate(dones):  # the real next observation of a finished episode, as SB3 stores it
            if done:
                stored_next = {k: v.copy() for k, v in stored_next.items()}
                for k in stored_next:
                    stored_next[k][i] = infos[i]["terminal_observation"][k]
        buffer.add(obs, stored_next, action, rewards, dones, infos)
        obs = next_obs


@pytest.mark.parametrize("n_envs", [1, 2])
def test_her_samples_only_finished_episodes_and_writes_back_to_the_drawn_transition(n_envs):
    env = _goal_env(n_envs)
    buffer = _her(env, size=60 * n_envs, alpha=1.0, epsilon=0.0)
    with pytest.raises(RuntimeError, match="end of the first episode"):
        _play(buffer, env, 3)
        buffer.sample(8)
    _play(buffer, env, 40)  # past the buffer's end (60 rows): old episodes overwritten
    buffer._flush()
    leaves = buffer.tree.leaves(np.arange(buffer.buffer_size * n_envs))
    # A transition has a priority exactly when SB3 would sample it (its episode finished, not overwritten).
    assert np.array_equal(leaves > 0, (buffer.ep_length > 0).ravel())
    np.random.seed(0)
    batch = buffer.sample(64)
    assert np.all(buffer.ep_length.ravel()[batch.indices] > 0)
    # The batch is in SB3's order (real, then relabelled): each real sample's action is the drawn transition's.
    n_real = 64 - int(buffer.her_ratio * 64)
    stored = buffer.actions.reshape(-1, buffer.actions.shape[-1])[batch.indices]
    assert np.allclose(batch.actions.numpy(), stored)
    assert n_real < 64
    buffer.update_priorities(batch.indices, np.arange(64.0) + 1)
    buffer._flush()
    last = {index: position for position, index in enumerate(batch.indices)}  # repeated: the last wins
    assert np.allclose(buffer.tree.leaves(np.array(list(last))), np.array(list(last.values())) + 1)


@pytest.mark.parametrize("n_envs", [1, 2])
def test_per_episode_priorities_give_each_drawn_episode_the_mean_of_its_samples(n_envs):
    env = _goal_env(n_envs)
    buffer = _her(env, size=55 * n_envs, alpha=1.0, epsilon=0.0, priority_scope="episode")
    _play(buffer, env, 75)  # past the buffer's end (55 rows): an episode wraps around it, old ones overwritten
    np.random.seed(0)
    batch = buffer.sample(64)
    td_errors = np.random.default_rng(0).exponential(1.0, 64)
    before = buffer.tree.leaves(np.arange(buffer.buffer_size * n_envs))
    buffer.update_priorities(batch.indices, td_errors)
    buffer._flush()
    after = buffer.tree.leaves(np.arange(buffer.buffer_size * n_envs))
    # The naive reference: each stored transition's episode (its env and first row), the drawn ones' mean |TD|.
    rows, envs = np.divmod(np.arange(buffer.buffer_size * n_envs), n_envs)
    episode = list(zip(envs, buffer.ep_start[rows, envs], strict=True))
    drawn: dict = {}
    for index, td in zip(batch.indices, td_errors, strict=True):
        drawn.setdefault(episode[index], []).append(td)
    expected = np.array([np.mean(drawn[e]) if e in drawn else old for e, old in zip(episode, before, strict=True)])
    assert np.allclose(after, expected, rtol=1e-6)
    assert len(drawn) > 1 and any(len(tds) > 1 for tds in drawn.values())  # several episodes, some drawn twice
    ends = (buffer.ep_start + buffer.ep_length).ravel()[batch.indices]
    assert np.any(ends > buffer.buffer_size)  # a drawn episode wrapped around the buffer's end
    with pytest.raises(ValueError, match="priority_scope must be 'transition' or 'episode', got 'batch'"):
        _her(env, priority_scope="batch")


@pytest.mark.parametrize("scope", ["transition", "episode"])
def test_prioritized_her_trains_and_survives_save_load(tmp_path, scope):
    env = _goal_env(2)
    for algo in (SAC,):  # DDPG + HER: the command line's test (tests/test_cli.py)
        model = prioritized(algo)(
            "MultiInputPolicy", env, replay_buffer_class=PrioritizedHerReplayBuffer, learning_starts=30,
            replay_buffer_kwargs={"priority_scope": scope}, policy_kwargs={"net_arch": [16]}, batch_size=32, seed=0,
        )  # fmt: skip
        model.learn(120)
        buffer = model.replay_buffer
        buffer._flush()
        valid = np.flatnonzero((buffer.ep_length > 0).ravel())
        priorities = len(np.unique(buffer.tree.leaves(valid)))
        episodes = len(np.unique(buffer.ep_start.ravel()[valid] * 2 + valid % 2))  # first row and env of each
        # Per transition: the TD errors came back one by one; per episode: one priority each, all of them moved.
        assert priorities > 20 if scope == "transition" else priorities == episodes > 10
        model.save(tmp_path / "model")
        model.save_replay_buffer(tmp_path / "buffer")
        loaded = prioritized(algo).load(tmp_path / "model", env=env)
        loaded.load_replay_buffer(tmp_path / "buffer")
        assert loaded.replay_buffer.priority_scope == scope
        loaded.learn(40, reset_num_timesteps=False)


def test_a_train_that_never_meets_the_weighted_loss_is_refused(monkeypatch):
    import stable_baselines3.td3.td3 as td3_module

    model = prioritized(TD3)(
        "MlpPolicy", "Pendulum-v1", learning_starts=20, replay_buffer_class=PrioritizedReplayBuffer,
        policy_kwargs={"net_arch": [8]}, seed=0,
    )  # fmt: skip
    monkeypatch.setattr(td3_module, "F", th.nn.functional)  # as a release whose loss this package does not weight
    with pytest.raises(RuntimeError, match="computed no loss through the function this package weights"):
        model.learn(40)
