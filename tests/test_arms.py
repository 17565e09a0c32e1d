"""Issue #39: the reach task on any URDF arm; the Franka Panda and the xArm6 shipped beside the Kuka."""

import re
from pathlib import Path

import gymnasium as gym
import numpy as np
import pybullet_data
import pytest

import sb3_hybrid_ddpg  # noqa: F401  (registers the envs)
from sb3_hybrid_ddpg.envs.kuka_reach import EE_MARGIN
from sb3_hybrid_ddpg.envs.robot import ROBOTS, RobotDescription

DOCS = Path(__file__).resolve().parents[1] / "docs"
ARMS = {"FrankaReach-v0": 7, "XArm6Reach-v0": 6}


@pytest.mark.parametrize(("env_id", "n_joints"), ARMS.items())
def test_inverse_kinematics_reaches_every_target_of_1000_resets_within_1_cm(env_id, n_joints):
    env = gym.make(env_id).unwrapped
    assert env.action_space.shape == (n_joints,) and env.observation_space.shape == (2 * n_joints + 9,)
    missed = []
    for seed in range(1000):
        env.reset(seed=seed)
        target = env.target.copy()
        reached = env.robot.forward_kinematics(env.robot.inverse_kinematics(target))
        if np.linalg.norm(reached - target) >= 0.01:
            missed.append(seed)
        assert target[2] >= env.robot.description.min_target_height
        # Cartesian control keeps its end-effector targets in the box of 500 drawn targets grown by EE_MARGIN.
        assert np.all(target >= env.target_low - EE_MARGIN) and np.all(target <= env.target_high + EE_MARGIN)
    assert not missed, f"inverse kinematics missed the targets of seeds {missed[:10]}"
    env.close()


def test_a_shipped_arm_reaches_its_targets_with_an_inverse_kinematics_policy():
    """The task is solvable on each arm: joint steps toward the IK solution reach every target in 150 steps."""
    for env_id in ARMS:
        env = gym.make(env_id, max_episode_steps=150)
        for seed in range(5):
            obs, info = env.reset(seed=seed)
            robot = env.unwrapped.robot
            goal = robot.inverse_kinematics(env.unwrapped.target)
            for _ in range(150):
                obs, _, terminated, truncated, info = env.step(np.clip((goal - obs[: robot.n_joints]) / 0.05, -1, 1))
                if terminated or truncated:
                    break
            assert info["is_success"], (env_id, seed, info["distance"])
        env.close()


def test_the_documented_urdf_example_runs_as_written():
    """docs/env.md's "Your own arm" example, executed as it stands (its URDF is pybullet_data's xArm6 by path)."""
    text = (DOCS / "env.md").read_text()
    example = re.search(r"<!-- own-arm-example -->\s*```python\n(.*?)```", text, re.S)
    assert example, "docs/env.md lost its own-arm example"
    namespace: dict = {}
    exec(example.group(1), namespace)  # our own documentation
    env = namespace["env"]
    assert env.unwrapped.robot.n_joints == 6 and env.action_space.shape == (6,)
    env.close()


@pytest.mark.parametrize(
    ("robot", "says"),
    [
        ("no/such/arm.urdf", "no URDF at no/such/arm.urdf"),
        (RobotDescription("xarm/xarm6_robot.urdf", joints=("joint1", "elbow")), "no movable joint 'elbow'"),
        (RobotDescription("xarm/xarm6_robot.urdf", joints=("joint1", "world_joint")), "it has: joint1, joint2"),
        (RobotDescription("xarm/xarm6_robot.urdf", ee_link="tool0"), "no link 'tool0' in xarm/xarm6_robot.urdf"),
        (RobotDescription("xarm/xarm6_robot.urdf", home=(0.0,) * 5), "home has 5 angles for 6 controlled joints"),
        (RobotDescription("xarm/xarm6_robot.urdf", home=(0, 3.0, 0, 0, 0, 0)), "outside the joint limits of joint2"),
        (3, "robot must be a RobotDescription, a URDF path or one of"),
    ],
)
def test_a_bad_arm_is_refused_in_one_line_naming_what_the_urdf_has(robot, says):
    with pytest.raises(ValueError, match=re.escape(says)) as refused:
        gym.make("KukaReach-v0", robot=robot)
    assert "\n" not in str(refused.value)


def test_an_arm_from_its_urdf_path_alone():
    env = gym.make("KukaReach-v0", robot=str(Path(pybullet_data.getDataPath()) / "xarm" / "xarm6_robot.urdf"))
    assert env.unwrapped.robot.n_joints == 6  # its movable joints; the last link is the end effector
    env.reset(seed=0)
    env.step(env.action_space.sample())
    env.close()
    assert set(ROBOTS) == {"kuka_iiwa", "franka_panda", "xarm6"}
