import pickle

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3 import DDPG, SAC, TD3
from stable_baselines3.common.buffers import DictReplayBuffer, ReplayBuffer
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.utils import set_random_seed
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

import sb3_hybrid_ddpg  # noqa: F401
from sb3_hybrid_ddpg import RewardRankedDictReplayBuffer, RewardRankedReplayBuffer
from sb3_hybrid_ddpg.ranking import DROPPED, EMPTY, PRIORITY, UNIFORM

OBS = spaces.Box(-np.inf, np.inf, (20,), np.float32)
ACT = spaces.Box(-1, 1, (7,), np.float32)


def fill(buffer, n_adds, rewards=None, start=0, timeouts=False):
    """Add transitions whose observation encodes (reward, add index, env) so tests can pair data and rank."""
    n_envs = buffer.n_envs
    for i in range(start, start + n_adds):
        r = rewards[i] if rewards is not None else np.random.randn(n_envs)
        obs = np.zeros((n_envs, 20), np.float32)
        obs[:, 0], obs[:, 1], obs[:, 2] = r, i, np.arange(n_envs)
        infos = [{"TimeLimit.truncated": timeouts}] * n_envs
        buffer.add(obs, obs + 1, np.zeros((n_envs, 7)), np.asarray(r, np.float32), np.ones(n_envs), infos)


def make(size=1000, n_envs=1, **kwargs):
    return RewardRankedReplayBuffer(size, OBS, ACT, device="cpu", n_envs=n_envs, **kwargs)


@pytest.mark.parametrize("n_envs", [1, 3])
@pytest.mark.parametrize("n_adds", [50, 333, 500])  # not full, full, wrapped (for 3 envs: 333 rows)
@pytest.mark.parametrize("optimize_memory_usage", [False, True])
def test_shapes_dtypes_and_pairing(n_envs, n_adds, optimize_memory_usage):
    buffer = make(
        999, n_envs, optimize_memory_usage=optimize_memory_usage, handle_timeout_termination=not optimize_memory_usage
    )
    fill(buffer, n_adds)
    batch = buffer.sample(64)
    assert batch.observations.shape == (64, 20) and batch.next_observations.shape == (64, 20)
    assert batch.actions.shape == (64, 7) and batch.rewards.shape == (64, 1) and batch.dones.shape == (64, 1)
    # SB3's stock buffer returns float32 tensors from float32 storage: the ranked one must too.
    for tensor in (batch.observations, batch.next_observations, batch.actions, batch.rewards, batch.dones):
        assert tensor.dtype == th.float32, tensor.dtype
    obs = batch.observations.numpy()
    # What was ranked is what is returned: the reward belongs to the returned observation's transition.
    np.testing.assert_array_equal(obs[:, 0], batch.rewards.numpy()[:, 0])
    if not optimize_memory_usage:
        np.testing.assert_array_equal(batch.next_observations.numpy(), obs + 1)


@pytest.mark.parametrize("optimize_memory_usage", [False, True])
def test_batches_do_not_share_memory_with_the_buffer(optimize_memory_usage):
    buffer = make(100, 2, optimize_memory_usage=optimize_memory_usage, handle_timeout_termination=False)
    fill(buffer, 150)
    names = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")  # SB3's storage
    stored = {name: getattr(buffer, name).copy() for name in names if hasattr(buffer, name)}
    batch = buffer.sample(64)  # handed to torch without a second copy: they must be fresh arrays
    for tensor in (batch.observations, batch.actions, batch.next_observations, batch.dones, batch.rewards):
        tensor.add_(1.0)
    for name, before in stored.items():
        np.testing.assert_array_equal(getattr(buffer, name), before)
    spaces_dict = spaces.Dict({"a": OBS, "b": spaces.Box(-1, 1, (3,), np.float32)})
    dict_buffer = RewardRankedDictReplayBuffer(50, spaces_dict, ACT, device="cpu")
    for i in range(60):
        obs = {"a": np.full((1, 20), i, np.float32), "b": np.zeros((1, 3), np.float32)}
        dict_buffer.add(obs, obs, np.zeros((1, 7)), np.array([float(i)]), np.zeros(1), [{}])
    stored = {"rewards": dict_buffer.rewards.copy(), "actions": dict_buffer.actions.copy()}
    for part in ("observations", "next_observations"):
        stored.update({f"{part}.{k}": v.copy() for k, v in getattr(dict_buffer, part).items()})
    batch = dict_buffer.sample(16)
    for tensor in [*batch.observations.values(), *batch.next_observations.values(), batch.actions, batch.rewards]:
        tensor.add_(1.0)
    for name, before in stored.items():
        part, _, key = name.partition(".")
        now = getattr(dict_buffer, part)[key] if key else getattr(dict_buffer, part)
        np.testing.assert_array_equal(now, before)


def _tier_of(buffer, obs):
    rows = obs[:, 1].astype(int) % buffer.buffer_size
    return buffer.tiers[rows, obs[:, 2].astype(int)]


@pytest.mark.parametrize("n_envs", [1, 3])
@pytest.mark.parametrize("weight", [0.0, 0.3, 0.5, 1.0])
def test_batches_follow_the_mix_and_never_contain_dropped(n_envs, weight):
    buffer = make(3000, n_envs, priority_weight=weight, priority_fraction=0.2, drop_fraction=0.1)
    fill(buffer, 1000 // n_envs)
    rewards = buffer.rewards[: buffer.pos].ravel()
    n = rewards.size
    order = np.sort(rewards)[::-1]
    keep, priority = order[n - int(0.1 * n) - 1], order[round(0.2 * (n - int(0.1 * n))) - 1]
    shares = []
    for _ in range(40):
        batch = buffer.sample(100)
        r = batch.rewards.numpy()[:, 0]
        assert r.min() >= keep  # the lowest 10 % is never sampled
        tiers = _tier_of(buffer, batch.observations.numpy())
        assert not np.any(tiers == DROPPED)
        np.testing.assert_array_equal(tiers == PRIORITY, r >= priority)
        shares.append(np.mean(tiers == PRIORITY))
    # Uniform sampling would give about 0.2 priority members; a ranked buffer gives w exactly.
    assert np.allclose(shares, round(100 * weight) / 100)


def test_sets_are_sampled_uniformly():
    buffer = make(1000, priority_weight=0.5, priority_fraction=0.25, drop_fraction=0.2)
    fill(buffer, 100)
    ids = np.concatenate([buffer.sample(256).observations.numpy()[:, 1] for _ in range(200)]).astype(int)
    counts = np.bincount(ids, minlength=100)
    tiers = buffer.tiers[:100, 0]
    assert counts[tiers == DROPPED].sum() == 0
    # 20 priority members share half of 51,200 draws: 1,280 each; 60 uniform members 427 each.
    for tier, expected, members in ((PRIORITY, 25600 / 20, 20), (UNIFORM, 25600 / 60, 60)):
        observed = counts[tiers == tier]
        assert len(observed) == members  # the sets hold what the fractions say, so the check below checks something
        assert np.all(np.abs(observed - expected) < 6 * np.sqrt(expected))


def test_ties_are_broken_randomly_with_exact_set_sizes():
    members = []
    for seed in range(2):
        set_random_seed(seed)
        buffer = make(1000, priority_fraction=0.2, drop_fraction=0.1)
        fill(buffer, 200, rewards=np.zeros((200, 1)))
        buffer.sample(8)
        tiers = buffer.tiers[:200, 0]
        assert (np.sum(tiers == DROPPED), np.sum(tiers == UNIFORM), np.sum(tiers == PRIORITY)) == (20, 144, 36)
        members.append(set(np.flatnonzero(tiers == PRIORITY)))
    assert members[0] != members[1]


def test_wrap_around_relabels_overwritten_rows():
    buffer = make(100, rerank_fraction=1.0)
    fill(buffer, 100, rewards=np.zeros((100, 1)))
    buffer.sample(8)
    # Overwrite 10 rows with rewards far above the old priority threshold: they join the priority set
    # at the next sample, before any re-ranking.
    fill(buffer, 10, rewards=np.full((110, 1), 5.0), start=100)
    batch = buffer.sample(200)
    assert buffer._since_rerank == 10  # no re-ranking happened since the 10 new rows
    assert np.all(buffer.tiers[:10, 0] == PRIORITY)
    tiers = _tier_of(buffer, batch.observations.numpy())
    assert np.sum(tiers == PRIORITY) == 100
    r = batch.rewards.numpy()[:, 0]
    assert np.all(r[tiers == UNIFORM] == 0.0) and np.sum(r == 5.0) > 10


def test_optimize_memory_usage_never_samples_the_invalid_row():
    buffer = make(50, optimize_memory_usage=True, handle_timeout_termination=False)
    rewards = np.arange(70, dtype=np.float32).reshape(-1, 1)  # the newest transition has the top reward
    fill(buffer, 70, rewards=rewards)
    assert buffer.full and buffer.pos == 20
    rows = np.concatenate([buffer.sample(256).observations.numpy()[:, 1] for _ in range(50)]).astype(int) % 50
    assert buffer.pos not in rows


def test_timeouts_are_not_dones():
    buffer = make(100)
    fill(buffer, 30, timeouts=True)
    assert buffer.sample(32).dones.sum() == 0
    buffer = make(100)
    fill(buffer, 30, timeouts=False)
    assert buffer.sample(32).dones.min() == 1


def test_small_buffers_fall_back_without_errors():
    buffer = make(1, drop_fraction=0.5)
    fill(buffer, 3)
    assert buffer.sample(16).rewards.shape == (16, 1)
    buffer = make(10, priority_fraction=0.0)  # no priority set: everything from the uniform set
    fill(buffer, 4)
    assert buffer.sample(16).rewards.shape == (16, 1)
    buffer = make(10, drop_fraction=0.9)  # 2 stored, 1 dropped, 0 priority (round(0.2 * 1))
    fill(buffer, 2, rewards=np.array([[1.0], [2.0]]))
    assert set(buffer.sample(32).rewards.numpy()[:, 0]) == {2.0}


def test_vecnormalize_ranks_raw_rewards():
    venv = VecNormalize(DummyVecEnv([lambda: gym.make("Pendulum-v1")]), norm_obs=False)
    venv.ret_rms.var = np.array(16.0)
    buffer = make(100, priority_weight=1.0, priority_fraction=0.1, drop_fraction=0.0)
    fill(buffer, 100, rewards=np.arange(100, dtype=np.float32).reshape(-1, 1))
    batch = buffer.sample(64, env=venv)
    raw = batch.observations.numpy()[:, 0]
    assert raw.min() >= 90
    np.testing.assert_allclose(batch.rewards.numpy()[:, 0], np.clip(raw / np.sqrt(16.0 + 1e-8), -10, 10), rtol=1e-5)


def test_pickle_round_trip_continues_sampling_identically():
    set_random_seed(0)
    buffer = make(500, n_envs=2)
    fill(buffer, 300)
    buffer.sample(32)
    copy = pickle.loads(pickle.dumps(buffer))
    set_random_seed(7)
    expected = [buffer.sample(32).observations.numpy() for _ in range(3)]
    set_random_seed(7)
    got = [copy.sample(32).observations.numpy() for _ in range(3)]
    for a, b in zip(expected, got, strict=True):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"priority_weight": 1.5}, "priority_weight"),
        ({"priority_weight": -0.1}, "priority_weight"),
        ({"priority_fraction": 1.0}, "priority_fraction"),
        ({"drop_fraction": -0.2}, "drop_fraction"),
        ({"drop_fraction": 1.0}, "drop_fraction"),
        ({"rerank_fraction": 0.0}, "rerank_fraction"),
    ],
)
def test_bad_arguments(kwargs, name):
    with pytest.raises(ValueError, match=rf"{name} must be in"):
        make(**kwargs)


@pytest.mark.parametrize("algo", [DDPG, TD3, SAC])
@pytest.mark.parametrize("n_envs", [1, 2])
def test_algorithms_learn_with_it(algo, n_envs, tmp_path):
    env = make_vec_env("KukaReach-v0", n_envs=n_envs, seed=0, env_kwargs={"max_episode_steps": 50})
    model = algo(
        "MlpPolicy",
        env,
        replay_buffer_class=RewardRankedReplayBuffer,
        buffer_size=400,
        learning_starts=40,
        batch_size=32,
        policy_kwargs={"net_arch": [32]},
        seed=0,
    )
    model.learn(120)
    assert isinstance(model.replay_buffer, RewardRankedReplayBuffer)
    buffer = model.replay_buffer
    labelled = np.count_nonzero(buffer.tiers[: buffer.pos] != EMPTY)
    assert labelled >= (120 // n_envs - 1) * n_envs  # all but the row added after the last sample
    model.save_replay_buffer(tmp_path / "buffer.pkl")
    model.load_replay_buffer(tmp_path / "buffer.pkl")
    np.testing.assert_array_equal(model.replay_buffer.tiers, buffer.tiers)
    model.learn(40, reset_num_timesteps=False)
    env.close()


def test_save_load_continuation_through_the_model(tmp_path):
    env = make_vec_env("KukaReach-v0", n_envs=1, seed=0, env_kwargs={"max_episode_steps": 50})
    model = DDPG(
        "MlpPolicy",
        env,
        replay_buffer_class=RewardRankedReplayBuffer,
        buffer_size=400,
        learning_starts=50,
        policy_kwargs={"net_arch": [32]},
        seed=0,
    )
    model.learn(100)
    model.save_replay_buffer(tmp_path / "buffer.pkl")
    set_random_seed(3)
    expected = model.replay_buffer.sample(16).observations.numpy()
    model.load_replay_buffer(tmp_path / "buffer.pkl")
    set_random_seed(3)
    np.testing.assert_array_equal(model.replay_buffer.sample(16).observations.numpy(), expected)
    env.close()


@pytest.mark.parametrize("algo", [DDPG, TD3, SAC])
def test_dict_twin_with_multi_input_policy(algo, tmp_path):
    env = make_vec_env("KukaReachGoal-v0", n_envs=2, seed=0, env_kwargs={"max_episode_steps": 50})
    model = algo(
        "MultiInputPolicy",
        env,
        replay_buffer_class=RewardRankedDictReplayBuffer,
        replay_buffer_kwargs={"priority_weight": 0.7},
        buffer_size=400,
        learning_starts=40,
        batch_size=20,
        policy_kwargs={"net_arch": [32]},
        seed=0,
    )
    model.learn(100)
    buffer = model.replay_buffer
    batch = buffer.sample(20)
    assert batch.observations["achieved_goal"].shape == (20, 3) and batch.rewards.shape == (20, 1)
    # The returned reward is the native -d of the returned transition's next achieved and desired goals.
    d = np.linalg.norm(
        batch.next_observations["achieved_goal"].numpy() - batch.next_observations["desired_goal"].numpy(), axis=1
    )
    np.testing.assert_allclose(batch.rewards.numpy()[:, 0], -d, atol=1e-5)
    model.save_replay_buffer(tmp_path / "buffer.pkl")
    model.load_replay_buffer(tmp_path / "buffer.pkl")
    np.testing.assert_array_equal(model.replay_buffer.tiers, buffer.tiers)
    model.learn(40, reset_num_timesteps=False)
    env.close()


@pytest.mark.parametrize("n_envs", [1, 2])
def test_incremental_reranking_finds_the_exact_thresholds(n_envs):
    buffer = make(4000, n_envs, priority_fraction=0.2, drop_fraction=0.1, rerank_fraction=0.01)
    rng = np.random.default_rng(0)
    checked = 0
    for block in range(60):
        # Drifting rewards with many ties (one decimal), wrapping the ring several times.
        rewards = np.round(rng.normal(block * 0.05, 1.0, size=(100, n_envs)), 1)
        fill(buffer, 100, rewards=rewards)
        buffer.sample(8)
        if buffer._since_rerank:
            continue
        checked += 1
        stored = np.sort(buffer.rewards[: buffer._stored_rows()].ravel())[::-1]
        n_keep = stored.size - int(0.1 * stored.size)
        assert buffer._thresholds[0] == stored[n_keep - 1]
        assert buffer._thresholds[1] == stored[round(0.2 * n_keep) - 1]
        tiers = buffer.tiers[: buffer._stored_rows()]
        assert np.count_nonzero(tiers >= UNIFORM) == n_keep
        assert np.count_nonzero(tiers == PRIORITY) == round(0.2 * n_keep)
    assert checked >= 40  # the thresholds were checked after most blocks, not skipped to the end


def test_add_is_sb3s_own_and_a_full_lap_between_samples_heals_within_rerank_fraction():
    assert RewardRankedReplayBuffer.add is ReplayBuffer.add
    assert RewardRankedDictReplayBuffer.add is DictReplayBuffer.add
    buffer = make(1000, rerank_fraction=0.01)
    fill(buffer, 1000, rewards=np.zeros((1000, 1)))
    buffer.sample(8)
    # Exactly buffer_size adds between two samples leave pos and full unchanged: unseen, by design.
    fill(buffer, 1000, rewards=np.ones((2000, 1)), start=1000)
    for _ in range(10):  # the sample count alone triggers a re-ranking within 1 % of the stored rows
        buffer.sample(8)
    assert not buffer._since_rerank
    assert np.count_nonzero(buffer.tiers == PRIORITY) == round(0.2 * 900)


def test_reset_buffer_is_ranked_afresh():
    buffer = make(100)
    fill(buffer, 50, rewards=np.zeros((50, 1)))
    buffer.sample(8)
    buffer.reset()
    fill(buffer, 20, rewards=np.arange(20, dtype=np.float32).reshape(-1, 1))
    assert buffer.sample(64).rewards.min() >= 2  # the lowest 10 % of the 20 new rewards are dropped


@pytest.mark.parametrize("n_envs", [1, 2])
def test_rows_added_one_per_sample_are_labelled_like_a_ranking(n_envs):
    buffer = make(1000, n_envs, rerank_fraction=1.0)
    fill(buffer, 100, rewards=np.zeros((100, n_envs)))
    buffer.sample(8)
    for i, reward in enumerate([5.0, -5.0, 0.5]):  # above priority, below keep, between: one add per sample
        fill(buffer, 1, rewards=np.full((101 + i, n_envs), reward), start=100 + i)
        buffer.sample(8)
    assert buffer._since_rerank == 3  # labelled incrementally, no re-ranking
    np.testing.assert_array_equal(buffer.tiers[100:103], [[PRIORITY] * n_envs, [DROPPED] * n_envs, [PRIORITY] * n_envs])


@pytest.mark.parametrize("n_envs", [1, 3])
def test_priority_pool_lists_each_member_once_between_rerankings(n_envs):
    buffer = make(200, n_envs, rerank_fraction=0.5)
    rewards = np.random.randn(900, n_envs) + np.linspace(0, 3, 900)[:, None]  # drifting upwards, wrapping 4x
    for start in range(0, 900, 3):
        fill(buffer, 3, rewards=rewards, start=start)
        buffer.sample(16)
        pool = buffer._pool.view()
        listed = pool[buffer.tiers.reshape(-1)[pool] == PRIORITY]  # stale entries are rejected when drawn
        members = np.flatnonzero(buffer.tiers == PRIORITY)
        assert len(listed) == len(set(listed)) and set(listed) == set(members)
    assert buffer._pool.size > len(members)  # there were stale entries, and rows that joined in between


def _contrib(name):
    return getattr(pytest.importorskip("sb3_contrib"), name)


@pytest.mark.parametrize(
    ("algo", "env_id", "buffer_class"),
    [
        ("TQC", "KukaReach-v0", RewardRankedReplayBuffer),
        ("TQC", "KukaReachGoal-v0", RewardRankedDictReplayBuffer),
        ("CrossQ", "KukaReach-v0", RewardRankedReplayBuffer),  # CrossQ has no MultiInputPolicy
    ],
)
def test_sb3_contrib_algorithms_train_and_save_load_with_it(algo, env_id, buffer_class, tmp_path):
    env = make_vec_env(env_id, n_envs=2, seed=0, env_kwargs={"max_episode_steps": 50})
    policy = "MultiInputPolicy" if env_id == "KukaReachGoal-v0" else "MlpPolicy"
    model = _contrib(algo)(
        policy,
        env,
        replay_buffer_class=buffer_class,
        buffer_size=400,
        learning_starts=40,
        batch_size=32,
        policy_kwargs={"net_arch": [32]},
        seed=0,
    )
    model.learn(100)
    buffer = model.replay_buffer
    assert type(buffer) is buffer_class and np.count_nonzero(buffer.tiers != EMPTY) > 0
    model.save_replay_buffer(tmp_path / "buffer.pkl")
    model.load_replay_buffer(tmp_path / "buffer.pkl")
    np.testing.assert_array_equal(model.replay_buffer.tiers, buffer.tiers)
    model.learn(40, reset_num_timesteps=False)
    env.close()


def test_n_step_returns_are_refused_in_one_line():
    with pytest.raises(ValueError, match="n_steps must be 1"):
        make(n_steps=3, gamma=0.99)
    make(n_steps=1)  # the value SB3 would pass for single steps is accepted


def test_a_buffers_own_constants_are_read_from_its_signature():
    from stable_baselines3 import HerReplayBuffer

    from sb3_hybrid_ddpg.her import EpisodeRankedHerReplayBuffer
    from sb3_hybrid_ddpg.prioritized import PrioritizedHerReplayBuffer
    from sb3_hybrid_ddpg.ranking import own_constants

    assert own_constants(RewardRankedReplayBuffer) == [
        "priority_weight",
        "priority_fraction",
        "drop_fraction",
        "rerank_fraction",
    ]
    # Its own __init__ passes the prioritized constants on in **kwargs: they are read from the mixin's.
    assert own_constants(PrioritizedHerReplayBuffer) == ["priority_scope", "alpha", "beta", "epsilon", "loss_adjusted"]
    assert "n_sampled_goal" not in own_constants(EpisodeRankedHerReplayBuffer)  # SB3's HER's own, not the package's
    assert own_constants(HerReplayBuffer) == own_constants(ReplayBuffer) == []
