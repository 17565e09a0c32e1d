import resource
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pybullet
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import sb3_hybrid_ddpg
from sb3_hybrid_ddpg.envs import WORKSPACE_HIGH, WORKSPACE_LOW, KukaReachEnv
from sb3_hybrid_ddpg.envs.robot import HOME_POSITION

ENV_IDS = list(sb3_hybrid_ddpg.ENV_IDS)


def test_import_is_light_and_registers():
    code = "import sys, sb3_hybrid_ddpg, gymnasium as gym; print('pybullet' in sys.modules, 'torch' in sys.modules, "
    code += "all(i in gym.registry for i in sb3_hybrid_ddpg.ENV_IDS))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split() == ["False", "False", "True"]


@pytest.mark.parametrize("env_id", ENV_IDS)
@pytest.mark.parametrize("control_mode", ["joints", "ee"])
@pytest.mark.parametrize("reward_type", ["dense", "sparse"])
def test_checkers_pass_without_warnings(env_id, control_mode, reward_type):
    env = gym.make(env_id, control_mode=control_mode, reward_type=reward_type)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        # The render check would open the "human" GUI, which needs a display; rgb_array is tested below.
        gym_check_env(env.unwrapped, skip_render_check=True)
        sb3_check_env(env.unwrapped)
    env.close()
    assert [str(w.message) for w in caught] == []


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_registered_defaults(env_id):
    env = gym.make(env_id)
    assert env.spec.max_episode_steps == 1000
    assert env.unwrapped.distance_threshold == 0.05
    env.close()
    assert gym.make(env_id, max_episode_steps=7).spec.max_episode_steps == 7


def _rollout(env_id, seed, n_steps=60):
    env = gym.make(env_id)
    obs, _ = env.reset(seed=seed)
    env.action_space.seed(seed)
    trajectory = [obs]
    for _ in range(n_steps):
        obs, *_ = env.step(env.action_space.sample())
        trajectory.append(obs)
    env.close()
    return trajectory


def _flat(obs):
    return np.concatenate([obs[k] for k in sorted(obs)]) if isinstance(obs, dict) else obs


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_seeding_is_deterministic(env_id):
    first, second, other = (_rollout(env_id, s) for s in (3, 3, 4))
    np.testing.assert_array_equal(np.stack([_flat(o) for o in first]), np.stack([_flat(o) for o in second]))
    assert not np.allclose(_flat(first[0]), _flat(other[0]))


def test_start_pose_is_bent_and_noisy():
    env = gym.make("KukaReach-v0")
    starts = [env.reset(seed=s)[0][:7] for s in range(5)]
    env.close()
    assert all(np.abs(q - HOME_POSITION).max() <= 0.05 + 1e-6 for q in starts)
    assert np.ptp(np.stack(starts), axis=0).max() > 0.01
    assert np.abs(HOME_POSITION).max() > 1.0  # not the straight-up zero pose


def test_info_and_termination():
    env = gym.make("KukaReach-v0")
    obs, info = env.reset(seed=0)
    assert {"is_success", "distance", "ee_position", "target_position"} <= set(info)
    np.testing.assert_allclose(obs[-3:], info["target_position"] - info["ee_position"], atol=1e-5)
    # A target on the end effector is reached on the first step and ends the episode.
    ee = info["ee_position"]
    env.reset(seed=0, options={"target_position": ee})
    _, reward, terminated, truncated, info = env.step(np.zeros(7))
    assert info["is_success"] and terminated and not truncated
    assert reward == pytest.approx(-info["distance"])
    env.close()


def test_sparse_reward():
    env = gym.make("KukaReach-v0", reward_type="sparse")
    _, info = env.reset(seed=0, options={"target_position": [0.4, 0.25, 0.1]})
    _, reward, terminated, _, _ = env.step(np.zeros(7))
    assert reward == -1.0 and not terminated
    env.reset(seed=0, options={"target_position": info["ee_position"]})
    assert env.step(np.zeros(7))[1] == 0.0
    env.close()


def test_truncation_at_max_episode_steps():
    env = gym.make("KukaReach-v0", max_episode_steps=5)
    env.reset(seed=0, options={"target_position": [0.4, 0.25, 0.1]})
    flags = [env.step(np.zeros(7))[3] for _ in range(5)]
    assert flags == [False] * 4 + [True]
    env.close()


def test_commanded_joint_motion_is_physically_reached():
    env = gym.make("KukaReach-v0", home_noise=0.0).unwrapped
    env.reset(seed=0)
    q0 = env.robot.joint_state()[0]
    action = np.array([1, -1, 1, -1, 1, -1, 1], dtype=np.float32)
    env.step(action)
    moved = (env.robot.joint_state()[0] - q0) / (action * env.max_joint_step)
    env.close()
    # PyBullet's default positionGain covers about a third of the command; ours at least 85 %.
    assert moved.min() > 0.85 and moved.max() < 1.15


def test_ee_control_moves_the_end_effector():
    env = gym.make("KukaReach-v0", control_mode="ee", home_noise=0.0)
    _, info = env.reset(seed=0)
    start = info["ee_position"]
    for _ in range(10):
        _, _, _, _, info = env.step(np.array([0.0, 0.0, -1.0]))
    env.close()
    drop = start[2] - info["ee_position"][2]
    assert 0.1 < drop < 0.25  # 10 steps of at most 2 cm


def test_arm_cannot_go_through_the_table():
    env = gym.make("KukaReach-v0", control_mode="ee", max_episode_steps=None)
    env.reset(seed=0, options={"target_position": [0.5, 0.0, -0.2]})  # under the table
    for _ in range(150):
        _, _, _, _, info = env.step(np.array([0.0, 0.0, -1.0]))
    env.close()
    assert info["ee_position"][2] > 0.0


def test_every_drawn_target_is_reachable():
    env = gym.make("KukaReach-v0")
    env.reset(seed=0)
    robot = env.unwrapped.robot
    rng = np.random.default_rng(0)
    corners = np.array(np.meshgrid(*zip(WORKSPACE_LOW, WORKSPACE_HIGH, strict=True))).reshape(3, -1).T
    targets = np.concatenate([corners, rng.uniform(WORKSPACE_LOW, WORKSPACE_HIGH, size=(300, 3))])
    errors = []
    for target in targets:
        joints = HOME_POSITION
        for _ in range(3):  # PyBullet's IK refines from the current pose
            joints = robot.inverse_kinematics(target, joints)
            robot.reset(joints)
        assert np.all(joints >= robot.lower_limits) and np.all(joints <= robot.upper_limits)
        errors.append(np.linalg.norm(robot.ee_position() - target))
    env.close()
    assert max(errors) < 0.01  # well inside the 5 cm success radius


def test_targets_are_drawn_from_the_workspace():
    env = gym.make("KukaReach-v0")
    targets = np.stack([env.reset(seed=s)[1]["target_position"] for s in range(200)])
    env.close()
    assert np.all(targets >= WORKSPACE_LOW) and np.all(targets <= WORKSPACE_HIGH)
    assert np.all(np.ptp(targets, axis=0) > 0.8 * (WORKSPACE_HIGH - WORKSPACE_LOW))


def test_goal_env_compute_reward_matches_step_reward_vectorised():
    env = gym.make("KukaReachGoal-v0")
    obs, _ = env.reset(seed=1)
    achieved, desired, rewards = [], [], []
    for _ in range(20):
        obs, reward, *_ = env.step(env.action_space.sample())
        achieved.append(obs["achieved_goal"])
        desired.append(obs["desired_goal"])
        rewards.append(reward)
    batch = env.unwrapped.compute_reward(np.stack(achieved), np.stack(desired), [{}] * 20)
    env.close()
    np.testing.assert_array_equal(batch, np.array(rewards, dtype=np.float32))


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_render_rgb_array(env_id):
    env = gym.make(env_id, render_mode="rgb_array", render_width=64, render_height=48)
    env.reset(seed=0)
    frame = env.render()
    env.close()
    assert frame.shape == (48, 64, 3) and frame.dtype == np.uint8
    assert frame.std() > 5  # not a blank image


def test_human_render_without_display_is_a_clear_error(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    with pytest.raises(RuntimeError, match="display"):
        gym.make("KukaReach-v0", render_mode="human")


def test_close_twice_and_no_client_left_behind():
    env = gym.make("KukaReach-v0")
    client_id = env.unwrapped._client._client
    env.close()
    env.close()
    assert not pybullet.isConnected(client_id)


def test_make_close_cycles_leak_nothing():
    def cycle(n):
        for _ in range(n):
            env = gym.make("KukaReach-v0")
            env.reset(seed=0)
            env.step(env.action_space.sample())
            last = env.unwrapped._client._client
            env.close()
        return last

    cycle(20)
    rss_before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    last = cycle(200)
    rss_growth_mb = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - rss_before) / 1024
    assert not any(pybullet.isConnected(i) for i in range(last + 1))
    assert rss_growth_mb < 50


@pytest.mark.parametrize(
    "kwargs",
    [
        {"control_mode": "torque"},
        {"reward_type": "shaped"},
        {"distance_threshold": -0.1},
        {"distance_threshold": 0.0},
        {"max_joint_step": 0},
        {"n_substeps": 0},
        {"home_noise": -1},
        {"render_mode": "video"},
    ],
)
def test_bad_constructor_arguments(kwargs):
    name = next(iter(kwargs))
    with pytest.raises(ValueError, match=name):
        KukaReachEnv(**kwargs)  # the class itself: gym.make would warn first about an unknown render_mode


def test_bad_actions():
    env = gym.make("KukaReach-v0")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([np.nan] + [0.0] * 6))
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(3))
    # Out-of-range actions are clipped to [-1, 1]: a huge action moves like a full one.
    q0 = env.unwrapped.robot.joint_state()[0]
    env.step(np.full(7, 1e6))
    step = env.unwrapped.robot.joint_state()[0] - q0
    env.close()
    assert np.abs(step).max() < 1.2 * env.unwrapped.max_joint_step


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_a_closed_env_says_so(env_id):
    env = gym.make(env_id)
    env.reset(seed=0)
    env.close()
    env.close()  # closing twice is fine
    for call in (lambda: env.step(env.action_space.sample()), lambda: env.reset(seed=0)):
        with pytest.raises(RuntimeError, match="is closed"):
            call()


def test_close_leaves_nothing_for_bullet_clients_del():
    env = gym.make("KukaReach-v0")
    env.reset(seed=0)
    client = env.unwrapped._client
    env.close()
    # BulletClient.__del__ would disconnect again; at interpreter exit after a Ctrl-C that printed a traceback.
    assert client._client == -1
