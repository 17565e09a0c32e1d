import pickle

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3 import DDPG, SAC, TD3, HerReplayBuffer
from stable_baselines3.common.utils import set_random_seed
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

from sb3_hybrid_ddpg import EpisodeRankedHerReplayBuffer, HybridRewardWrapper, SuccessTerminalHerReplayBuffer
from sb3_hybrid_ddpg.her import Tier, her_samples
from sb3_hybrid_ddpg.prioritized import PrioritizedHerReplayBuffer

LENGTH = 5  # steps per episode of PointGoal


class PointGoal(gym.Env):
    """A point moved by its action towards a goal; the observation's first entry carries an episode tag."""

    metadata = {"render_modes": []}  # noqa: RUF012
    distance_threshold = 0.05

    def __init__(self):
        box = spaces.Box(-10, 10, (2,), np.float32)
        self.observation_space = spaces.Dict(
            {"observation": spaces.Box(-1e6, 1e6, (2,), np.float32), "achieved_goal": box, "desired_goal": box}
        )
        self.action_space = spaces.Box(-1, 1, (2,), np.float32)
        self.tag = 0.0

    def _obs(self):
        return {"observation": np.array([self.tag, self.t], np.float32), "achieved_goal": self.pos.copy(),
                "desired_goal": self.goal.copy()}  # fmt: skip

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.pos, self.goal, self.t = np.zeros(2, np.float32), np.ones(2, np.float32), 0
        return self._obs(), {}

    def step(self, action):
        self.pos = (self.pos + 0.1 * np.asarray(action, np.float32)).astype(np.float32)
        self.t += 1
        reward = float(self.compute_reward(self.pos, self.goal, {}))
        success = bool(np.linalg.norm(self.pos - self.goal) < self.distance_threshold)
        return self._obs(), reward, False, self.t >= LENGTH, {"is_success": success}

    def compute_reward(self, achieved_goal, desired_goal, info):
        d = np.linalg.norm(np.asarray(achieved_goal) - np.asarray(desired_goal), axis=-1)
        return -(d >= self.distance_threshold).astype(np.float32)


def vec_env(n_envs=1):
    return DummyVecEnv([PointGoal] * n_envs)


def make(env, size=1000, cls=EpisodeRankedHerReplayBuffer, **kwargs):
    return cls(size, env.observation_space, env.action_space, env, device="cpu", n_envs=env.num_envs, **kwargs)


def add_episode(buffer, tag, rewards, successes=None, goal=1.0, speed=0.1):
    """One whole episode per env, as long as ``rewards``, its observations tagged ``tag`` (per env); the achieved
    goal moves by ``speed`` per step and coordinate."""
    n_envs, length = buffer.n_envs, len(rewards)
    successes = successes if successes is not None else [False] * length
    tags = np.broadcast_to(np.asarray(tag, np.float32), (n_envs,))
    for t in range(length):
        obs = {
            "observation": np.stack([tags, np.full(n_envs, t, np.float32)], axis=1),
            "achieved_goal": np.full((n_envs, 2), speed * t, np.float32),
            "desired_goal": np.full((n_envs, 2), goal, np.float32),
        }
        next_obs = {**obs, "achieved_goal": np.full((n_envs, 2), speed * (t + 1), np.float32)}
        done = np.full(n_envs, t == length - 1)
        infos = [{"is_success": successes[t], "TimeLimit.truncated": t == length - 1}] * n_envs
        buffer.add(obs, next_obs, np.zeros((n_envs, 2)), np.full(n_envs, rewards[t], np.float32), done, infos)


def tags_of(batch):
    return batch.observations["observation"][:, 0].numpy()


@pytest.mark.parametrize("n_envs", [1, 2])
@pytest.mark.parametrize("weight", [0.0, 0.5, 0.8])
def test_batches_follow_the_mix_and_never_contain_dropped(n_envs, weight):
    set_random_seed(0)
    env = vec_env(n_envs)
    buffer = make(env, priority_weight=weight, priority_fraction=0.2, drop_fraction=0.1)
    for episode in range(100):  # episode e returns -e/10 per step: the higher the tag, the worse
        add_episode(buffer, episode, [-episode / 10] * LENGTH)
    n_episodes = 100 * n_envs
    tags = np.concatenate([tags_of(buffer.sample(500)) for _ in range(10)])
    # Dropped: the lowest 10 %; priority: the top 20 % of the kept 90 % (18 of every 100 episodes by tag).
    assert tags.max() < 90 and not np.isin(tags, np.arange(90, 100)).any()
    priority = np.count_nonzero(tags < 18 * n_episodes / 100 / n_envs)
    assert priority == 10 * round(500 * weight)
    # Every episode of a sampled set is drawn (weight 0: the priority set is never sampled).
    assert set(np.unique(tags)) == set(range(18 if weight == 0 else 0, 90))


def test_sets_are_shuffled_over_real_and_relabelled_transitions():
    set_random_seed(1)
    env = vec_env()
    buffer = make(env, priority_weight=0.5, priority_fraction=0.5, drop_fraction=0.0, n_sampled_goal=4)
    for episode in range(20):
        add_episode(buffer, episode, [-float(episode)] * LENGTH)
    tags = np.concatenate([tags_of(buffer.sample(400)) for _ in range(10)])
    # SB3 returns the real transitions first, then the relabelled 80 %: both halves mix the two sets.
    for part in (tags.reshape(10, 400)[:, :80], tags.reshape(10, 400)[:, 80:]):
        assert 0.4 < np.mean(part < 10) < 0.6


def test_trivial_episodes_never_fill_the_priority_set():
    set_random_seed(0)
    env = vec_env()
    buffer = make(env, priority_weight=1.0, priority_fraction=0.5, drop_fraction=0.0, trivial_steps=2)
    for episode in range(10):  # successful at their first step: the best returns, yet trivial
        add_episode(buffer, 100 + episode, [0.0] * LENGTH, successes=[True] * LENGTH)
    for episode in range(10):
        add_episode(buffer, episode, [-1.0 - episode] * LENGTH)
    assert buffer.trivial_episodes == 10 and buffer.finished_episodes == 20
    tags = tags_of(buffer.sample(1000))
    assert tags.max() < 10  # 10 of 20 kept episodes form the priority set: the best non-trivial ones
    assert set(np.unique(tags)) == set(range(10))


@pytest.mark.parametrize("score", ["success", "final_distance", "return", "progress", "movement"])
def test_scores_rank_as_documented(score):
    set_random_seed(0)
    env = vec_env()
    buffer = make(env, score=score, priority_weight=1.0, priority_fraction=0.1, drop_fraction=0.0, trivial_steps=0)
    for episode in range(10):
        best = episode == 7
        # Episode 7 alone ends successful, nearest its goal, with the highest return, the most progress and the
        # longest path of its achieved goal (twice the others'); the others move away from their goals.
        successes = [False] * (LENGTH - 1) + [best]
        rewards, goal, speed = [0.0 if best else -1.0] * LENGTH, 0.5 if best else -1.0, 0.2 if best else 0.1
        add_episode(buffer, episode, rewards, successes=successes, goal=goal, speed=speed)
    assert set(np.unique(tags_of(buffer.sample(200)))) == {7}
    if score == "movement":  # the path length, at the episode's first row: 5 steps of 0.2 in each of 2 coordinates
        assert buffer.episode_scores[7 * LENGTH, 0] == pytest.approx(5 * 0.2 * np.sqrt(2))


@pytest.mark.parametrize("n_envs", [1, 2])
def test_fractions_of_transitions_give_the_priority_set_its_share_of_the_transitions(n_envs):
    set_random_seed(0)
    env = vec_env(n_envs)
    kwargs = dict(priority_weight=0.5, priority_fraction=0.2, drop_fraction=0.1)
    by_episodes, by_transitions = (
        make(env, 1000 * n_envs, **kwargs, fractions_of=of) for of in ("episodes", "transitions")
    )
    by_default = make(env, 1000 * n_envs, **kwargs)
    for episode in range(60):  # lengths 2-21, three times: the shorter, the better (an env that ends at success)
        length = 2 + episode % 20
        for buffer in (by_episodes, by_transitions, by_default):
            add_episode(buffer, episode, [-float(length)] * length)
    assert by_default.priority_share == by_transitions.priority_share  # the default counts transitions
    # Per env 690 transitions. In episodes: 6 dropped (the three of 21 and of 20 steps), the 11 shortest of the 54
    # kept are the priority set: 2 + 2 + 2 + 3 + 3 + 3 + 4 + 4 + 4 + 5 + 5 = 37 of the kept 567 transitions.
    assert by_episodes.priority_share == pytest.approx(37 / 567)
    # In transitions: the three of 21 steps per env (63 <= 69) dropped, the shortest episodes up to the first past
    # 20 % of the kept 627 per env: 132 (every episode of 2 to 9 steps); 255 of 1254 over two envs (one 9 left out).
    assert by_transitions.priority_share == pytest.approx(132 / 627 if n_envs == 1 else 255 / 1254)
    tags = np.concatenate([tags_of(by_transitions.sample(500)) for _ in range(10)])
    assert not np.isin(tags, [19, 39, 59]).any()
    assert np.mean(np.isin(tags, [e for e in range(60) if e % 20 < 8])) == pytest.approx(0.5, abs=0.02)


def test_overwritten_episodes_leave_the_sets():
    set_random_seed(0)
    env = vec_env()
    buffer = make(env, size=50, priority_weight=0.5, priority_fraction=0.2, drop_fraction=0.0)
    for episode in range(30):  # 10 episodes fit; the best ones come first and get overwritten
        add_episode(buffer, episode, [-float(episode)] * LENGTH)
    tags = tags_of(buffer.sample(1000))
    assert set(np.unique(tags)) == set(range(20, 30))
    assert buffer.tier_of(buffer.pos) == Tier.PRIORITY  # the oldest stored episode, 20, is now the best
    assert np.mean(tags < 22) == pytest.approx(0.5, abs=0.01)


def test_falls_back_to_every_valid_transition_and_refuses_an_empty_buffer():
    env = vec_env()
    buffer = make(env, priority_weight=0.5, drop_fraction=0.0)
    with pytest.raises(RuntimeError, match="learning_starts"):
        buffer.sample(8)
    add_episode(buffer, 0, [-1.0] * LENGTH)  # one episode: no priority set (0.2 of 1 rounds to 0)
    assert set(np.unique(tags_of(buffer.sample(64)))) == {0}


def test_pickle_round_trip_continues_sampling_identically(tmp_path):
    set_random_seed(0)
    env = vec_env(2)
    buffer = make(env)
    for episode in range(30):
        add_episode(buffer, episode, list(np.random.randn(LENGTH)))
    buffer.sample(32)
    copy = pickle.loads(pickle.dumps(buffer))
    copy.set_env(env)
    add_episode(buffer, 99, [0.0] * LENGTH)
    add_episode(copy, 99, [0.0] * LENGTH)
    for seed in (7, 8):
        set_random_seed(seed)
        expected = buffer.sample(64)
        set_random_seed(seed)
        got = copy.sample(64)
        for key in expected.observations:
            np.testing.assert_array_equal(expected.observations[key].numpy(), got.observations[key].numpy())
        np.testing.assert_array_equal(expected.rewards.numpy(), got.rewards.numpy())


def _scan_pools(buffer):
    """Each sampled set's transitions as a scan of every stored one lists them (the ranking of release 0.2.0): the
    valid rows, each in its episode's tier, flat indices ascending."""
    valid = buffer.ep_length > 0
    rows, cols = np.nonzero(valid & (buffer.ep_start == np.arange(buffer.buffer_size)[:, None]))
    starts, tiers = buffer._ranked
    np.testing.assert_array_equal(starts, rows * buffer.n_envs + cols)  # the table holds the stored episodes
    episode_tier = np.full(valid.shape, Tier.DROPPED, dtype=np.int8)
    episode_tier[rows, cols] = tiers
    transition_tier = np.where(valid, episode_tier[buffer.ep_start, np.arange(buffer.n_envs)], Tier.DROPPED)
    return {tier: np.flatnonzero(transition_tier == tier) for tier in (Tier.PRIORITY, Tier.UNIFORM)}


@pytest.mark.parametrize("n_envs", [1, 2])
def test_the_episode_table_ranks_what_a_scan_of_every_transition_does(n_envs):
    set_random_seed(0)
    buffer = make(vec_env(n_envs), size=97)  # a size no episode length divides: episodes wrap past the end
    for episode in range(60):  # over ten wraps, episodes of 3 to 9 steps (a partial one left at the end)
        add_episode(buffer, episode, list(np.round(np.random.randn(np.random.randint(3, 10)), 1)))
        if episode % 7 == 3:
            assert 0 <= buffer.priority_share < 1  # ranks now: the tie-breaking draws come before the batch's
            set_random_seed(episode)
            flat = buffer._sample_flat(512)
            scan = _scan_pools(buffer)
            for tier, members in scan.items():
                drawn = np.concatenate([buffer._draw(tier, 2000), members]) if len(members) else members
                np.testing.assert_array_equal(np.unique(drawn), members)  # every member drawn, nothing else
                assert buffer._stored(tier) == len(members)
            if n_envs == 1:  # the same batches as the scan's: a draw u is the u-th member
                set_random_seed(episode)
                n = round(512 * buffer.priority_weight)
                draws = [scan[Tier.PRIORITY][np.random.randint(0, len(scan[Tier.PRIORITY]), n)],
                         scan[Tier.UNIFORM][np.random.randint(0, len(scan[Tier.UNIFORM]), 512 - n)]]  # fmt: skip
                np.testing.assert_array_equal(flat, np.concatenate(draws)[np.random.permutation(512)])
    # A pickle of a release without the table rebuilds it from SB3's arrays.
    state = buffer.__getstate__()
    del state["_episodes"]
    old = EpisodeRankedHerReplayBuffer.__new__(EpisodeRankedHerReplayBuffer)
    old.__setstate__(state)
    assert old._episodes == buffer._episodes and len(buffer._episodes) >= 97 // 9


def _two_part_samples(buffer, flat, env=None):
    """SB3's way to the batch of ``flat``: its ``_get_real_samples`` and ``_get_virtual_samples``, concatenated."""
    rows, envs = np.unravel_index(flat, buffer.ep_length.shape)
    n_virtual = int(buffer.her_ratio * len(flat))
    virtual = buffer._get_virtual_samples(rows[:n_virtual], envs[:n_virtual], env)
    real = buffer._get_real_samples(rows[n_virtual:], envs[n_virtual:], env)
    return real, virtual


@pytest.mark.parametrize(
    "cls, kwargs",
    [
        (EpisodeRankedHerReplayBuffer, {}),
        (EpisodeRankedHerReplayBuffer, {"terminate_on_success": True, "copy_info_dict": True}),
        (SuccessTerminalHerReplayBuffer, {"goal_selection_strategy": "episode"}),
        (PrioritizedHerReplayBuffer, {"n_sampled_goal": 2}),
    ],
)
@pytest.mark.parametrize("normalize", [False, True])
def test_the_one_pass_batch_is_sb3s_two_part_batch(cls, kwargs, normalize):
    set_random_seed(0)
    env = vec_env(2)
    buffer = make(env, size=200, cls=cls, **kwargs)
    for episode in range(50):  # wraps: old episodes overwritten
        successes = [False] * (LENGTH - 1) + [episode % 3 == 0]
        add_episode(buffer, episode, list(np.random.randn(LENGTH)), successes, speed=np.random.choice([0.1, 0.2]))
    normalizer = VecNormalize(env, gamma=0.9) if normalize else None
    if normalizer is not None:
        normalizer.obs_rms["achieved_goal"].update(np.random.randn(100, 2))
        normalizer.ret_rms.update(np.random.randn(100))
    valid = np.flatnonzero(buffer.ep_length > 0)
    flat = valid[np.random.randint(0, len(valid), 64)]
    set_random_seed(5)
    got = her_samples(buffer, flat, normalizer)
    set_random_seed(5)
    real, virtual = _two_part_samples(buffer, flat, normalizer)
    for field in ("actions", "dones", "rewards"):
        expected = th.cat((getattr(real, field), getattr(virtual, field))).numpy()
        np.testing.assert_array_equal(getattr(got, field).numpy(), expected, err_msg=field)
    for field in ("observations", "next_observations"):
        for key in getattr(got, field):
            expected = th.cat((getattr(real, field)[key], getattr(virtual, field)[key])).numpy()
            np.testing.assert_array_equal(getattr(got, field)[key].numpy(), expected, err_msg=f"{field} {key}")
    assert got.dones.sum() > 0 or not getattr(buffer, "terminate_on_success", False)  # success made some terminal


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"priority_weight": 1.5}, "priority_weight"),
        ({"priority_fraction": 1.0}, "priority_fraction"),
        ({"drop_fraction": -0.1}, "drop_fraction"),
        ({"score": "energy"}, "score"),
        ({"fractions_of": "steps"}, "fractions_of"),
        ({"trivial_steps": -1}, "trivial_steps"),
        ({"success_threshold": 0.0}, "success_threshold"),
    ],
)
def test_bad_arguments(kwargs, name):
    with pytest.raises(ValueError, match=rf"{name} must be"):
        make(vec_env(), **kwargs)


@pytest.mark.parametrize("cls", [SuccessTerminalHerReplayBuffer, EpisodeRankedHerReplayBuffer])
def test_a_relabelled_transition_that_reaches_its_goal_is_terminal(cls):
    set_random_seed(0)
    env = vec_env()
    # "final": every relabelled goal is the episode's last achieved goal, reached by the last transition only.
    buffer = make(env, cls=cls, goal_selection_strategy="final", n_sampled_goal=4, terminate_on_success=True)
    stock = make(env, cls=HerReplayBuffer, goal_selection_strategy="final", n_sampled_goal=4)
    for b in (buffer, stock):
        for episode in range(20):
            add_episode(b, episode, [-1.0] * LENGTH)
    for b, terminal in ((buffer, True), (stock, False)):
        batch = b.sample(400)
        n_real = 400 - int(b.her_ratio * 400)  # SB3 returns the real transitions first
        last = batch.observations["observation"][:, 1].numpy() == LENGTH - 1
        dones = batch.dones.numpy()[:, 0]
        assert not dones[:n_real].any()  # real transitions: the stored done, a timeout here
        assert (dones[n_real:] == (last[n_real:] & terminal)).all()
        assert last[n_real:].any() and (~last[n_real:]).any()


def test_the_success_radius_comes_from_the_hybrid_wrapper_then_the_env():
    env = DummyVecEnv([lambda: HybridRewardWrapper(PointGoal(), success_threshold=0.2)])
    assert make(env, cls=SuccessTerminalHerReplayBuffer)._threshold() == 0.2
    assert make(vec_env(), cls=SuccessTerminalHerReplayBuffer)._threshold() == PointGoal.distance_threshold


@pytest.mark.parametrize("algo", [DDPG, TD3, SAC])
@pytest.mark.parametrize("n_envs", [1, 2])
@pytest.mark.parametrize("cls", [EpisodeRankedHerReplayBuffer, SuccessTerminalHerReplayBuffer])
def test_algorithms_learn_with_it_and_the_buffer_survives_save_load(algo, n_envs, cls, tmp_path):
    env = vec_env(n_envs)
    if n_envs == 2:
        env = VecNormalize(env, norm_reward=False)
    model = algo(
        "MultiInputPolicy",
        env,
        replay_buffer_class=cls,
        replay_buffer_kwargs={"copy_info_dict": True, "terminate_on_success": True},
        buffer_size=400,
        learning_starts=20,
        batch_size=32,
        policy_kwargs={"net_arch": [16]},
        seed=0,
    )
    model.learn(100)
    buffer = model.replay_buffer
    assert type(buffer) is cls and buffer.terminate_on_success
    model.save_replay_buffer(tmp_path / "buffer.pkl")
    model.load_replay_buffer(tmp_path / "buffer.pkl")
    loaded = model.replay_buffer
    assert loaded is not buffer and loaded.env is not None
    np.testing.assert_array_equal(loaded.ep_length, buffer.ep_length)
    model.learn(40, reset_num_timesteps=False)
    if cls is EpisodeRankedHerReplayBuffer:
        assert buffer.finished_episodes == 100 // LENGTH and loaded.finished_episodes == 140 // LENGTH
        assert loaded.success_threshold == PointGoal.distance_threshold  # found from the env, kept over save/load


def test_tqc_learns_with_it():
    TQC = pytest.importorskip("sb3_contrib").TQC
    model = TQC(
        "MultiInputPolicy",
        vec_env(2),
        replay_buffer_class=EpisodeRankedHerReplayBuffer,
        buffer_size=400,
        learning_starts=20,
        batch_size=32,
        policy_kwargs={"net_arch": [16]},
        seed=0,
    )
    model.learn(60)
    assert model.replay_buffer.finished_episodes == 60 // LENGTH


def test_a_real_transition_that_reaches_its_goal_is_terminal_too():
    set_random_seed(0)
    env = vec_env()
    buffer = make(env, cls=SuccessTerminalHerReplayBuffer, n_sampled_goal=1)
    stock = make(env, cls=HerReplayBuffer, n_sampled_goal=1)
    for b in (buffer, stock):
        for episode in range(20):  # the last step reaches the stored goal; the env (like Fetch) does not end there
            add_episode(b, episode, [-1.0] * LENGTH, goal=0.1 * LENGTH)
    for b, terminal in ((buffer, True), (stock, False)):
        batch = b.sample(400)
        n_real = 400 - int(b.her_ratio * 400)
        last = batch.observations["observation"][:n_real, 1].numpy() == LENGTH - 1
        assert last.any() and (batch.dones.numpy()[:n_real, 0] == (last & terminal)).all()
