import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3 import DDPG, HerReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_checker import check_env
from stable_baselines3.common.logger import configure
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

import sb3_hybrid_ddpg  # noqa: F401  (registers the ids)
from sb3_hybrid_ddpg import HybridRewardWrapper, RewardTermsCallback
from sb3_hybrid_ddpg.wrappers import PRESETS, TERM_NAMES, goal_distance


def r1(d):
    return 2 * (math.exp(-0.99 * d) - 1)


@pytest.fixture
def wrapper():
    env = HybridRewardWrapper(gym.make("KukaReach-v0"), zone_shaping="paper")
    yield env
    env.close()


def _terms(wrapper, d, previous, success=False, terminated=False):
    out = wrapper.reward_terms(np.float64(d), np.float64(previous), np.bool_(success), np.bool_(terminated))
    return {k: float(v) for k, v in out.items()}


@pytest.mark.parametrize(
    ("d", "zone"),
    [(0.3, 0.0), (0.10001, 0.0), (0.1, 1.0), (0.07, 1.0), (0.05001, 1.0), (0.05, 5.0), (0.01, 5.0), (0.0, 0.0)],
)
def test_terms_against_hand_computed_values(wrapper, d, zone):
    terms = _terms(wrapper, d, previous=d + 0.01)
    assert terms["distance"] == pytest.approx(r1(d))
    assert terms["sparse"] == 0.0
    assert terms["direction"] == pytest.approx(0.003)
    assert terms["zone"] == zone


def test_direction_sign_and_tolerance(wrapper):
    assert _terms(wrapper, 0.2, 0.1)["direction"] == pytest.approx(-0.003)
    assert _terms(wrapper, 0.2, 0.2)["direction"] == 0.0
    assert _terms(wrapper, 0.2, 0.2 + 5e-7)["direction"] == 0.0  # inside the 1e-6 tolerance
    assert _terms(wrapper, 0.2, 0.2 + 5e-6)["direction"] == pytest.approx(0.003)
    loose = HybridRewardWrapper(gym.make("KukaReach-v0"), zone_shaping="paper", direction_tolerance=1e-4)
    assert _terms(loose, 0.2, 0.2 + 5e-5)["direction"] == 0.0
    loose.close()


def test_sparse_bonus_only_on_success(wrapper):
    assert _terms(wrapper, 0.04, 0.06, success=True)["sparse"] == 30.0
    assert _terms(wrapper, 0.04, 0.06, success=False)["sparse"] == 0.0


@pytest.mark.parametrize("off", ["distance", "sparse", "direction", "zone"])
def test_switched_off_terms(off):
    env = HybridRewardWrapper(gym.make("KukaReach-v0"), zone_shaping="paper", **{f"use_{off}": False})
    terms = _terms(env, 0.04, 0.06, success=True)
    env.close()
    assert terms[off] == 0.0
    assert all(v != 0.0 for k, v in terms.items() if k not in (off, "action"))  # r5: off without an action_cost


def test_default_shaping_is_the_hover_trap_free_one():
    env = HybridRewardWrapper(gym.make("KukaReach-v0"))
    assert env.zone_shaping == "potential"
    env.close()


def test_presets_fill_what_is_not_given():
    tuned = HybridRewardWrapper(gym.make("KukaReach-v0"), preset="kuka-tuned")
    assert tuned.constants() | PRESETS["kuka-tuned"] == tuned.constants()  # every preset value taken
    assert tuned.sparse_reward != PRESETS["paper"]["sparse_reward"]
    # A keyword passed as well wins over the preset; the rest stays the preset's.
    mixed = HybridRewardWrapper(gym.make("KukaReach-v0"), preset="kuka-tuned", sparse_reward=30.0, gamma=0.98)
    assert (mixed.sparse_reward, mixed.gamma, mixed.zone2_radius) == (30.0, 0.98, PRESETS["kuka-tuned"]["zone2_radius"])
    with pytest.raises(ValueError, match="preset must be one of"):
        HybridRewardWrapper(gym.make("KukaReach-v0"), preset="tuned")
    tuned.close()
    mixed.close()


def test_paper_defaults(wrapper):
    assert (wrapper.sparse_reward, wrapper.direction_reward, wrapper.zone1_reward, wrapper.zone2_reward) == (
        30.0,
        0.003,
        1.0,
        5.0,
    )
    assert (wrapper.zone1_radius, wrapper.zone2_radius, wrapper.distance_scale, wrapper.distance_decay) == (
        0.1,
        0.05,
        2.0,
        0.99,
    )


def test_step_reward_is_the_sum_of_terms_and_success_step_pays_bonus(wrapper):
    _, info = wrapper.reset(seed=0)
    ee = info["ee_position"]
    _, reward, _, _, info = wrapper.step(np.zeros(7))
    assert reward == pytest.approx(sum(info["reward_terms"].values()))
    assert info["reward_terms"]["distance"] == pytest.approx(r1(info["distance"]))
    assert info["reward_terms"]["sparse"] == 0.0
    wrapper.reset(seed=0, options={"target_position": ee})
    _, reward, terminated, _, info = wrapper.step(np.zeros(7))
    assert terminated and info["reward_terms"]["sparse"] == 30.0


def _goal_rollout(env, n_steps=30, seed=0):
    obs, _ = env.reset(seed=seed)
    env.action_space.seed(seed)
    rows = []
    for _ in range(n_steps):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        rows.append((obs["achieved_goal"], obs["desired_goal"], reward, info))
        if terminated or truncated:
            break
    return rows


@pytest.mark.parametrize("zone_shaping", ["paper", "potential"])
def test_compute_reward_equals_step_reward_vectorised_and_relabelled(zone_shaping):
    env = HybridRewardWrapper(gym.make("KukaReachGoal-v0"), zone_shaping=zone_shaping)
    rows = _goal_rollout(env)
    achieved = np.stack([r[0] for r in rows])
    desired = np.stack([r[1] for r in rows])
    infos = np.array([r[3] for r in rows])
    np.testing.assert_array_equal(env.compute_reward(achieved, desired, infos), [r[2] for r in rows])
    assert env.compute_reward(achieved[3], desired[3], rows[3][3]) == rows[3][2]
    # Relabel every transition with the goal "where the end effector got to at step 10".
    new_goal = np.repeat(achieved[10:11], len(rows), axis=0)
    relabelled = env.compute_reward(achieved, new_goal, infos)
    d = goal_distance(achieved, new_goal)
    d_prev = goal_distance(np.stack([i["previous_achieved_goal"] for i in infos]), new_goal)
    expected = env.reward_terms(d, d_prev, d < 0.05, np.array([i["terminated"] for i in infos]))
    np.testing.assert_allclose(relabelled, sum(expected.values()))
    assert expected["sparse"][10] == 30.0 and relabelled[10] > 20  # success under the new goal, not the stored one
    assert not infos[10]["is_success"]
    env.close()


def test_compute_reward_without_infos_says_what_is_needed():
    env = HybridRewardWrapper(gym.make("KukaReachGoal-v0"))
    env.reset(seed=0)
    with pytest.raises(ValueError, match="copy_info_dict=True"):
        env.compute_reward(np.zeros((2, 3)), np.ones((2, 3)), np.array([{}, {}]))
    env.close()


def test_flat_env_has_no_compute_reward(wrapper):
    assert not hasattr(wrapper, "compute_reward")


@pytest.mark.parametrize("env_id", ["KukaReach-v0", "KukaReachGoal-v0"])
@pytest.mark.parametrize("zone_shaping", ["paper", "potential"])
def test_sb3_check_env_on_wrapped_env(env_id, zone_shaping):
    env = HybridRewardWrapper(gym.make(env_id), zone_shaping=zone_shaping)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env)
    env.close()
    assert [str(w.message) for w in caught] == []


def test_env_without_distance_is_a_type_error():
    with pytest.raises(TypeError, match="achieved_goal"):
        HybridRewardWrapper(gym.make("Pendulum-v1"))


@pytest.mark.parametrize(
    "kwargs", [{"zone_shaping": "once"}, {"zone2_radius": 0.2}, {"gamma": 1.5}, {"direction_tolerance": -1}]
)
def test_bad_arguments(kwargs):
    with pytest.raises(ValueError, match=next(iter(kwargs))):
        HybridRewardWrapper(gym.make("KukaReach-v0"), **kwargs)


def test_works_on_panda_gym():
    pytest.importorskip("panda_gym")
    env = HybridRewardWrapper(gym.make("PandaReach-v3"))
    assert env.success_threshold == 0.05
    rows = _goal_rollout(env, n_steps=5)
    infos = np.array([r[3] for r in rows])
    rewards = env.compute_reward(np.stack([r[0] for r in rows]), np.stack([r[1] for r in rows]), infos)
    np.testing.assert_allclose(rewards, [r[2] for r in rows])
    env.close()


def _monitored(env_id, max_episode_steps, **kwargs):
    # Monitor outside the wrapper, so that its episode return is the hybrid one.
    return lambda: Monitor(HybridRewardWrapper(gym.make(env_id, max_episode_steps=max_episode_steps), **kwargs))


def test_ddpg_learns_with_it_and_logged_term_sums_add_up_to_the_episode_return(tmp_path):
    env = DummyVecEnv([_monitored("KukaReach-v0", 40)])
    model = DDPG("MlpPolicy", env, learning_starts=50, buffer_size=500, seed=0)
    model.set_logger(configure(str(tmp_path), ["csv"]))
    callback = RewardTermsCallback()
    monitor_returns = []

    class MonitorReturns(BaseCallback):
        def _on_step(self):
            monitor_returns.extend(i["episode"]["r"] for i in self.locals["infos"] if "episode" in i)
            return True

    model.learn(160, callback=[callback, MonitorReturns()], log_interval=1)
    assert len(callback.episodes) == 4
    for episode, monitor_return in zip(callback.episodes, monitor_returns, strict=True):
        assert episode["episode_return"] == pytest.approx(monitor_return, abs=1e-4)
        assert episode["episode_return"] == pytest.approx(sum(episode[k] for k in TERM_NAMES))
    log = (tmp_path / "progress.csv").read_text().splitlines()[0].split(",")
    assert {f"reward_terms/{k}" for k in (*TERM_NAMES, "episode_return", "success_rate")} <= set(log)
    env.close()


def test_ddpg_her_learns_with_it():
    env = DummyVecEnv([_monitored("KukaReachGoal-v0", 30)])
    model = DDPG(
        "MultiInputPolicy",
        env,
        replay_buffer_class=HerReplayBuffer,
        replay_buffer_kwargs={"n_sampled_goal": 4, "goal_selection_strategy": "future", "copy_info_dict": True},
        learning_starts=60,
        buffer_size=1000,
        seed=0,
    )
    model.learn(100)
    samples = model.replay_buffer.sample(256)
    assert samples.rewards.shape == (256, 1)
    # Relabelled "future" goals lie a few steps ahead: many count as reached and carry R_sparse,
    # which no stored (original-goal) reward of these random episodes does.
    assert model.replay_buffer.rewards[: model.replay_buffer.pos].max() < 25
    assert samples.rewards.max().item() > 25
    env.close()


def _value(rewards, gamma):
    return sum(r * gamma**t for t, r in enumerate(rewards))


@pytest.mark.parametrize("gamma", [0.98, 0.99])
def test_hover_trap_and_the_potential_variant_removes_it(gamma):
    """Hovering at d = 7 cm for ever vs stepping in to d = 4 cm and finishing at once."""
    values = {}
    for shaping in ("paper", "potential"):
        env = HybridRewardWrapper(gym.make("KukaReach-v0"), zone_shaping=shaping, gamma=gamma)
        horizon = 5000  # long enough that gamma**horizon is negligible (SB3 bootstraps through time limits)
        hover = sum(_terms(env, 0.07, 0.07).values())
        finish = sum(_terms(env, 0.04, 0.07, success=True, terminated=True).values())
        values[shaping] = (_value([hover] * horizon, gamma), finish)
        env.close()
    hover_value, finish_value = values["paper"]
    # Paper constants: hovering is worth about (1 + r1(0.07)) / (1 - gamma) > R_sparse + R_zone2 for finishing.
    assert hover_value == pytest.approx((1 + r1(0.07)) / (1 - gamma), rel=1e-3)
    assert hover_value > finish_value > 34
    hover_value, finish_value = values["potential"]
    assert hover_value < 0 < finish_value


def test_hover_trap_threshold_gamma():
    env = HybridRewardWrapper(gym.make("KukaReach-v0"), zone_shaping="paper")
    hover = sum(_terms(env, 0.07, 0.07).values())
    finish = sum(_terms(env, 0.04, 0.07, success=True, terminated=True).values())
    env.close()
    threshold = 1 - hover / finish  # hovering wins for gamma above this
    assert 0.97 < threshold < 0.98


@pytest.mark.parametrize("end_on_success", [False, True])
def test_end_on_success_ends_an_episode_that_goes_on_after_success(end_on_success):
    pytest.importorskip("gymnasium_robotics")
    gym.register_envs(__import__("gymnasium_robotics"))
    env = HybridRewardWrapper(gym.make("FetchReach-v4"), preset="kuka-tuned", end_on_success=end_on_success)
    obs, _ = env.reset(seed=0)
    for _ in range(50):  # straight at the goal: FetchReach itself never ends an episode
        move = np.clip(20 * (obs["desired_goal"] - obs["achieved_goal"]), -1, 1)
        obs, _, terminated, truncated, info = env.step(np.append(move, 0.0))
        if info["is_success"] or terminated or truncated:
            break
    assert info["is_success"] and terminated is end_on_success and not truncated
    assert info["terminated"] is end_on_success  # what compute_reward redoes a relabelled step with
    # Ended: the zone potential after the step is 0 (Ng et al.): it pays -Phi(before), not gamma Phi - Phi.
    before = env.zone_potential(np.asarray(goal_distance(info["previous_achieved_goal"], obs["desired_goal"])))
    after = (
        0.0
        if end_on_success
        else env.zone_potential(np.asarray(goal_distance(obs["achieved_goal"], obs["desired_goal"])))
    )
    assert info["reward_terms"]["zone"] == pytest.approx(env.gamma * after - before)
    assert env.constants()["end_on_success"] is end_on_success
    env.close()


def test_the_action_cost_is_a_fifth_term_that_relabelling_keeps():
    pytest.importorskip("panda_gym")
    with pytest.raises(ValueError, match="action_cost must be >= 0"):
        HybridRewardWrapper(gym.make("PandaReach-v3"), action_cost=-1)
    env = HybridRewardWrapper(gym.make("PandaReach-v3"), preset="kuka-tuned", action_cost=0.5)
    env.reset(seed=0)
    obs, reward, *_, info = env.step(np.array([1.0, -0.5, 0.0], dtype=np.float32))
    assert info["reward_terms"]["action"] == pytest.approx(-0.5 * (1 + 0.25) / 3)
    assert reward == pytest.approx(sum(info["reward_terms"].values()))
    # Relabelled to the goal it reached, every term but r5 changes; r5 stays, as the action does.
    relabelled = env.compute_reward(obs["achieved_goal"][None], obs["achieved_goal"][None], np.array([info]))
    terms = env.reward_terms(
        np.zeros(1),
        goal_distance(info["previous_achieved_goal"], obs["achieved_goal"])[None],
        np.ones(1, bool),
        np.zeros(1, bool),
        info["action"][None],
    )
    assert relabelled == pytest.approx(sum(terms.values())) and terms["action"] == pytest.approx(-0.5 * 1.25 / 3)
    older = {k: v for k, v in info.items() if k != "action"}  # an info from before the action was stored
    with pytest.raises(ValueError, match="needs the steps' info\\['action'\\]"):
        env.compute_reward(obs["achieved_goal"], obs["desired_goal"], older)
    assert HybridRewardWrapper(gym.make("PandaReach-v3"), **env.constants()).action_cost == 0.5
    env.close()
    plain = HybridRewardWrapper(gym.make("PandaReach-v3"), preset="kuka-tuned")  # no cost: no action in the infos
    plain.reset(seed=0)
    *_, info = plain.step(np.array([1.0, -0.5, 0.0], dtype=np.float32))
    assert "action" not in info and info["reward_terms"]["action"] == 0.0
    plain.close()
