"""Issue #44: the sensor and actuator model of the reach envs, reach and hold, and the nominal env unchanged."""

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import sb3_hybrid_ddpg  # noqa: F401  (registers the envs)
from sb3_hybrid_ddpg.envs.kuka_reach import KukaReachEnv, KukaReachGoalEnv

GOLDEN = Path(__file__).parent / "data" / "nominal_trajectories.npz"


def trajectories(**kwargs):
    """Three seeded episodes of random actions per env and control mode (as tests/data was written)."""
    found = {}
    for name, cls in (("flat", KukaReachEnv), ("goal", KukaReachGoalEnv)):
        for mode in ("joints", "ee"):
            env = gym.wrappers.TimeLimit(cls(control_mode=mode, **kwargs), 60)
            rng = np.random.default_rng(0)
            observations, rewards = [], []
            for episode in range(3):
                env.reset(seed=episode)
                while True:
                    obs, reward, terminated, truncated, info = env.step(rng.uniform(-1, 1, env.action_space.shape))
                    observations.append(np.concatenate([obs[k] for k in sorted(obs)]) if isinstance(obs, dict) else obs)
                    rewards.append([reward, terminated, truncated, info["distance"]])
                    if terminated or truncated:
                        break
            found[f"{name}_{mode}_obs"] = np.array(observations)
            found[f"{name}_{mode}_rewards"] = np.array(rewards)
            env.close()
    return found


def test_the_nominal_envs_trajectories_are_todays_bit_for_bit():
    """Recorded at the commit before the sensor model (97c41fd): every option at its default draws nothing."""
    golden = np.load(GOLDEN)
    now = trajectories()
    assert set(now) == set(golden.files)
    for key in golden.files:
        assert np.array_equal(now[key], golden[key]), key


def test_every_option_changes_the_trajectories_it_should():
    golden = np.load(GOLDEN)
    for option in [
        {"joint_position_noise": 0.01},
        {"target_noise": 0.005},
        {"target_bias": 0.01},
        {"action_latency": 1},
        {"actuator_noise": 0.1},
        {"link_mass_scale": (1.3, 1.3)},
        {"position_gain_scale": (0.6, 0.6)},
    ]:
        now = trajectories(**option)
        assert not np.array_equal(now["flat_joints_obs"], golden["flat_joints_obs"]), option


@pytest.mark.parametrize("env_id", ["KukaReach-v0", "KukaReachGoal-v0"])
def test_a_perturbed_env_passes_gymnasiums_checker_and_is_seeded(env_id):
    options = {
        "joint_position_noise": 0.002,
        "joint_velocity_noise": 0.01,
        "target_noise": 0.003,
        "target_bias": 0.005,
        "action_latency": 2,
        "actuator_noise": 0.05,
        "observe_actions": 2,
        "link_mass_scale": (0.8, 1.3),
        "joint_damping_scale": (0.5, 2.0),
        "position_gain_scale": (0.6, 1.0),
        "max_force_scale": (0.5, 1.0),
        "end_on_success": False,
    }
    env = gym.make(env_id, **options)
    check_env(env.unwrapped, skip_render_check=True)
    runs = []
    for _ in range(2):
        obs, _ = env.reset(seed=3)
        steps = [env.step(np.full(env.action_space.shape, 0.5))[0] for _ in range(5)]
        runs.append([np.concatenate([o[k] for k in sorted(o)]) if isinstance(o, dict) else o for o in [obs, *steps]])
    np.testing.assert_array_equal(np.array(runs[0]), np.array(runs[1]))
    assert set(env.unwrapped.dynamics) == {"link_mass_scale", "joint_damping_scale", "position_gain_scale",
                                           "max_force_scale"}  # fmt: skip
    env.close()


def test_the_observation_sees_the_sensors_and_success_the_true_state():
    env = KukaReachEnv(target_bias=0.05, target_noise=0.0)
    obs, info = env.reset(seed=0)
    bias = obs[17:20] - info["target_position"]
    assert np.linalg.norm(bias) > 0 and np.allclose(obs[17:20] - info["target_position"], env.arm.bias, atol=1e-6)
    # The same bias all episode long, a new one next episode.
    obs, _, _, _, info = env.step(np.zeros(7))
    np.testing.assert_allclose(obs[17:20] - info["target_position"], bias, atol=1e-6)
    obs, info = env.reset(seed=1)
    assert not np.allclose(obs[17:20] - info["target_position"], bias, atol=1e-3)
    # A target on the end effector: success (the true state), whatever the camera says.
    env.reset(seed=0, options={"target_position": info["ee_position"]})
    _, reward, terminated, _, info = env.step(np.zeros(7))
    assert info["is_success"] and terminated and reward == pytest.approx(-info["distance"])
    env.close()


def test_measured_end_effector_follows_the_measured_joints():
    """achieved_goal is what the robot measures: the forward kinematics of its encoders, to first order."""
    env = KukaReachGoalEnv(joint_position_noise=0.002)
    obs, info = env.reset(seed=0)
    error = obs["observation"][:7] - info["joint_position"]
    assert np.abs(error).max() > 0
    predicted = info["ee_position"] + env.robot.jacobian(info["joint_position"]) @ error
    np.testing.assert_allclose(obs["achieved_goal"], predicted, atol=1e-6)
    # The first order is the forward kinematics of the measured joints within a fraction of a millimetre.
    env.robot.reset(obs["observation"][:7].astype(np.float64))
    assert np.linalg.norm(env.robot.ee_position() - obs["achieved_goal"]) < 5e-4
    env.close()


def test_latency_applies_each_action_that_many_steps_later_and_observes_the_pending_ones():
    env = KukaReachEnv(action_latency=2, observe_actions=2)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (23 + 14,) and not obs[23:].any()
    first = np.full(7, 0.7, dtype=np.float32)
    start = env.robot.joint_state()[0]
    for step, action in enumerate([first, np.zeros(7), np.zeros(7)]):
        obs, *_ = env.step(action)
        moved = np.abs(env.robot.joint_state()[0] - start).max()
        assert (moved > 0.01) == (step == 2), (step, moved)  # the first action reaches the motors at step 3
        if step == 0:
            np.testing.assert_allclose(obs[30:], first)  # the newest chosen action last
    env.close()


def test_reach_and_hold_runs_to_the_step_limit():
    env = gym.make("KukaReach-v0", end_on_success=False, max_episode_steps=20)
    _, info = env.reset(seed=0)
    env.unwrapped.reset(seed=0, options={"target_position": info["ee_position"]})
    for step in range(20):
        _, _, terminated, truncated, info = env.step(np.zeros(7))
        assert info["is_success"] and not terminated and truncated == (step == 19)
    env.close()


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"joint_position_noise": -0.1}, "joint_position_noise"),
        ({"target_noise": float("nan")}, "target_noise"),
        ({"target_bias": "1cm"}, "target_bias"),
        ({"action_latency": 1.5}, "action_latency"),
        ({"action_latency": -1}, "action_latency"),
        ({"observe_actions": 1000}, "observe_actions"),
        ({"link_mass_scale": (1.3, 0.7)}, "link_mass_scale"),
        ({"link_mass_scale": 1.3}, "link_mass_scale"),
        ({"max_force_scale": (0.0, 1.0)}, "max_force_scale"),
        ({"position_gain_scale": (1.0, 1.5)}, "position_gain_scale"),
        ({"joint_damping_scale": (-1.0, 1.0)}, "joint_damping_scale"),
        ({"end_on_success": "no"}, "end_on_success"),
        ({"target_low": [0.3, -0.3]}, "target_low"),
        ({"target_high": [2.0, 0.3, 0.35]}, "beyond its reach"),
        ({"target_low": [0.7, 0.0, 0.1], "target_high": [0.4, 0.3, 0.3]}, "target_low"),
    ],
)
def test_every_invalid_option_is_one_line_naming_it(kwargs, message):
    with pytest.raises(ValueError, match=message) as error:
        KukaReachEnv(**kwargs)
    assert "\n" not in str(error.value)


def test_a_wider_target_box_draws_targets_across_it():
    low, high = [0.3, -0.4, 0.1], [0.7, 0.4, 0.4]
    env = KukaReachEnv(target_low=low, target_high=high)
    targets = np.array([env.reset(seed=i)[1]["target_position"] for i in range(200)])
    assert np.all(targets >= low) and np.all(targets <= high)
    assert targets[:, 1].min() < -0.33 and targets[:, 1].max() > 0.33  # beyond the default box's +-0.3
    env.close()


class _Still:
    """A policy that holds the arm still (zero joint deltas)."""

    def predict(self, observation, deterministic=True):
        return np.zeros((len(observation), 7), dtype=np.float32), None


class _Toward:
    """A policy that steps every joint toward the inverse-kinematics solution of the target: reaches, then stays."""

    def __init__(self):
        self.env = KukaReachEnv()
        self.env.reset(seed=0)

    def predict(self, observation, deterministic=True):
        actions = []
        for obs in observation:
            goal = self.env.robot.inverse_kinematics(obs[17:20].astype(np.float64))
            actions.append(np.clip((goal - obs[:7]) / 0.05, -1, 1))
        return np.array(actions, dtype=np.float32), None


def test_the_arm_figures_of_a_policy_that_reaches_and_holds():
    from sb3_hybrid_ddpg.evaluation import evaluate

    hold = {"max_episode_steps": 150, "end_on_success": False}
    result = evaluate(_Toward(), "KukaReach-v0", n_episodes=8, env_kwargs=hold, hold_time=1.0, hold_radius=0.02)
    assert result["hold_rate"] == 1.0 and result["reach_rate"] == 1.0
    assert result["final_error_mm_p95"] < 10 and 0 < result["time_to_reach_s_median"] < 3
    assert 0.5 < result["path_efficiency_median"] <= 1.0
    assert result["joint_limit_margin_min"] > 0 and 0 < result["peak_velocity_ratio_max"] < 1
    still = evaluate(_Still(), "KukaReach-v0", n_episodes=8, env_kwargs=hold, hold_time=1.0)
    assert still["hold_rate"] == 0.0 and still["reach_rate"] < 1 and still["action_change_mean"] == 0.0
    assert still["final_error_mm_median"] > 50 and "hold_ci_high" in still
    with pytest.raises(ValueError, match="hold_time"):
        evaluate(_Still(), "KukaReach-v0", n_episodes=1, hold_time=-1.0)


@pytest.mark.parametrize(
    "reward",
    [
        None,
        {"zone_shaping": "paper"},
        {"zone_shaping": "potential"},
        {"zone_shaping": "potential", "preset": "kuka-tuned"},
    ],
    ids=["native", "hybrid-paper", "hybrid-potential", "kuka-tuned"],
)
def test_every_shipped_reward_pays_more_for_holding_than_for_leaving(reward):
    """Issue #44: with end_on_success=False, staying at the target must be worth more than reaching it and moving
    on; the hybrid reward pays its sparse bonus on every step inside the radius, not once."""
    from sb3_hybrid_ddpg import HybridRewardWrapper

    returns = {}
    for name, action in (("hold", np.zeros(7)), ("leave", np.full(7, 0.5))):
        env = gym.make("KukaReach-v0", end_on_success=False, max_episode_steps=40)
        if reward is not None:
            env = HybridRewardWrapper(env, **reward)
        _, info = env.reset(seed=0)
        env.reset(seed=0, options={"target_position": info["ee_position"]})  # reached at the start
        returns[name] = sum(env.step(action)[1] for _ in range(40))
        env.close()
    assert returns["hold"] > returns["leave"], returns
