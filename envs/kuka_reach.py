"""``KukaReach-v0`` and ``KukaReachGoal-v0``: the reaching task of Dong et al. (2023), §4 and Fig. 6."""

from __future__ import annotations

import itertools
import os
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from .quiet import quiet_output

with quiet_output():
    import pybullet
    from pybullet_utils.bullet_client import BulletClient

from .realism import DYNAMICS, ArmModel, preset_options
from .robot import KUKA_IIWA, Arm, RobotDescription

#: The Kuka's targets are drawn uniformly from this box (metres, robot base frame, table top at z = 0):
#: in front of the robot, on and above the table, and reachable within the joint limits.
WORKSPACE_LOW = np.array(KUKA_IIWA.workspace[0])  # type: ignore[index]
WORKSPACE_HIGH = np.array(KUKA_IIWA.workspace[1])  # type: ignore[index]
#: End-effector targets of ``control_mode="ee"`` are kept inside the workspace grown by this margin.
EE_MARGIN = 0.1
CONTROL_MODES = ("joints", "ee")
REWARD_TYPES = ("dense", "sparse")
#: Physics step in seconds; two substeps make one env step of 1/30 s.
PHYSICS_TIMESTEP = 1 / 60


class KukaReachEnv(gym.Env):
    """Move an arm's end effector (the Kuka iiwa's by default) to a target drawn in the workspace in front of it.

    Observation: joint positions (n, 7 for the Kuka), joint velocities (n), end-effector position (3), target
    position (3) and target minus end effector (3), all float32, then the last ``observe_actions`` actions. The
    episode terminates when the end effector is within ``distance_threshold`` of the target (unless
    ``end_on_success=False``: reach and hold, to the step limit).

    The observation is what the arm's sensors report (:mod:`~sb3_hybrid_ddpg.envs.realism`, exact by default);
    ``info`` holds the true state (``distance``, ``ee_position``, ``target_position``, ``joint_position``,
    ``joint_velocity``), on which success and the reward are judged.

    :param robot: the arm: a :class:`~sb3_hybrid_ddpg.envs.robot.RobotDescription`, a shipped arm's name
        (``"kuka_iiwa"``, ``"franka_panda"``, ``"xarm6"``) or a URDF path (every movable joint controlled, the last link
        the end effector); its description says where targets are drawn
    :param control_mode: ``"joints"``: n joint-position deltas in [-1, 1], scaled by
        ``max_joint_step``; ``"ee"``: 3 Cartesian end-effector deltas in [-1, 1], scaled by
        ``max_ee_step`` and turned into joint targets by inverse kinematics
    :param reward_type: ``"dense"``: minus the distance d in metres; ``"sparse"``: -1 until success, 0 on success
    :param distance_threshold: success radius in metres
    :param max_joint_step: largest joint move per step in radians
    :param max_ee_step: largest end-effector move per step in metres
    :param n_substeps: physics steps of ``PHYSICS_TIMESTEP`` (1/60 s) per env step
    :param home_noise: half-width in radians of the uniform noise added to the home posture at reset
    :param render_mode: ``"rgb_array"`` (headless, TinyRenderer) or ``"human"`` (PyBullet GUI)
    :param render_width: image width of ``"rgb_array"`` renders
    :param render_height: image height of ``"rgb_array"`` renders
    :param end_on_success: end the episode when the target is reached; ``False``: the episode runs to its step
        limit, so that a policy learns to stop and stay at the target (reach and hold)
    :param target_low: the lower corner of the box targets are drawn from (default :data:`WORKSPACE_LOW`)
    :param target_high: its upper corner (default :data:`WORKSPACE_HIGH`); every corner must be within reach
    :param joint_position_noise: standard deviation in radians of the joint encoders' noise, per step
    :param joint_velocity_noise: standard deviation in rad/s of the measured joint velocities' noise, per step
    :param target_noise: standard deviation in metres of the target estimate's noise per axis, per step
    :param target_bias: standard deviation in metres of the target estimate's bias per axis, drawn per episode
        (a camera's calibration error)
    :param action_latency: control steps between choosing an action and its reaching the motors
    :param actuator_noise: standard deviation of the noise added to each applied action, in action units
        (a fraction of ``max_joint_step`` / ``max_ee_step``)
    :param observe_actions: the last actions chosen that the observation holds (with ``action_latency`` k, the
        k pending ones: what a delayed observation lacks)
    :param link_mass_scale: range (low, high) of the factor on every link's mass, drawn per episode
    :param joint_damping_scale: range of the factor on the URDF's joint damping, drawn per episode
    :param position_gain_scale: range of the factor on the position controller's gain, drawn per episode
    :param max_force_scale: range of the factor on the motors' force limit, drawn per episode
    :param arm_preset: a named setting of all of the above (``realistic``, ``randomized``:
        :data:`~sb3_hybrid_ddpg.envs.realism.PRESETS`); the keywords given override its values
    """

    metadata: dict[str, Any] = {
        "render_modes": ["human", "rgb_array"],
        "render_fps": 30,
        # Read by HybridRewardWrapper: this env reports the distance to the target in ``info``.
        "info_keys": ("is_success", "distance", "ee_position", "target_position"),
    }

    def __init__(
        self,
        control_mode: str = "joints",
        reward_type: str = "dense",
        distance_threshold: float = 0.05,
        max_joint_step: float = 0.05,
        max_ee_step: float = 0.02,
        n_substeps: int = 2,
        home_noise: float = 0.05,
        render_mode: str | None = None,
        render_width: int = 320,
        render_height: int = 240,
        end_on_success: bool = True,
        target_low: Any = None,
        target_high: Any = None,
        joint_position_noise: float = 0.0,
        joint_velocity_noise: float = 0.0,
        target_noise: float = 0.0,
        target_bias: float = 0.0,
        action_latency: int = 0,
        actuator_noise: float = 0.0,
        observe_actions: int = 0,
        link_mass_scale: tuple[float, float] = DYNAMICS["link_mass_scale"],
        joint_damping_scale: tuple[float, float] = DYNAMICS["joint_damping_scale"],
        position_gain_scale: tuple[float, float] = DYNAMICS["position_gain_scale"],
        max_force_scale: tuple[float, float] = DYNAMICS["max_force_scale"],
        arm_preset: str | None = None,
        robot: RobotDescription | str | os.PathLike = "kuka_iiwa",
    ) -> None:
        _check_choice("control_mode", control_mode, CONTROL_MODES)
        _check_choice("reward_type", reward_type, REWARD_TYPES)
        _check_choice("render_mode", render_mode, (None, *self.metadata["render_modes"]))
        for name, value in [
            ("distance_threshold", distance_threshold),
            ("max_joint_step", max_joint_step),
            ("max_ee_step", max_ee_step),
        ]:
            if not value > 0:
                raise ValueError(f"{name} must be > 0, got {value!r}")
        if int(n_substeps) != n_substeps or n_substeps < 1:
            raise ValueError(f"n_substeps must be an integer >= 1, got {n_substeps!r}")
        if not home_noise >= 0:
            raise ValueError(f"home_noise must be >= 0, got {home_noise!r}")
        if not isinstance(end_on_success, bool):
            raise ValueError(f"end_on_success must be True or False, got {end_on_success!r}")
        given = {
            "joint_position_noise": joint_position_noise,
            "joint_velocity_noise": joint_velocity_noise,
            "target_noise": target_noise,
            "target_bias": target_bias,
            "action_latency": action_latency,
            "actuator_noise": actuator_noise,
            "observe_actions": observe_actions,
            "link_mass_scale": link_mass_scale,
            "joint_damping_scale": joint_damping_scale,
            "position_gain_scale": position_gain_scale,
            "max_force_scale": max_force_scale,
        }
        self.arm = ArmModel(**preset_options(arm_preset, given))
        self.end_on_success = end_on_success
        self.control_mode = control_mode
        self.reward_type = reward_type
        self.distance_threshold = float(distance_threshold)
        self.max_joint_step = float(max_joint_step)
        self.max_ee_step = float(max_ee_step)
        self.n_substeps = int(n_substeps)
        self.home_noise = float(home_noise)
        self.render_mode = render_mode
        self.render_width = render_width
        self.render_height = render_height

        if render_mode == "human" and not os.environ.get("DISPLAY"):
            raise RuntimeError('render_mode="human" opens the PyBullet GUI and needs a display; use "rgb_array"')
        mode = pybullet.GUI if render_mode == "human" else pybullet.DIRECT
        with quiet_output():
            self._client: BulletClient | None = BulletClient(connection_mode=mode)
        self._client.setTimeStep(PHYSICS_TIMESTEP)
        self._client.setGravity(0, 0, -9.81)
        try:
            self.robot = Arm(self._client, robot)  # type: ignore[arg-type]
        except ValueError:
            self.close()
            raise
        workspace = self.robot.description.workspace
        self._sample_targets = workspace is None and target_low is None and target_high is None
        if self._sample_targets:  # where the end effector is at postures around home: the box of 500 of them
            drawn = np.array([self._sampled_target(np.random.default_rng(i)) for i in range(500)])
            self.target_low, self.target_high = drawn.min(axis=0), drawn.max(axis=0)
        else:
            self.target_low, self.target_high = _target_box(target_low, target_high, self.robot, workspace)
        # The marker is the success region itself: a sphere of radius distance_threshold around the target.
        marker = self._client.createVisualShape(
            pybullet.GEOM_SPHERE, radius=distance_threshold, rgbaColor=(0.9, 0.15, 0.1, 0.55)
        )
        self._marker = self._client.createMultiBody(0, baseVisualShapeIndex=marker)

        n_actions = self.robot.n_joints if control_mode == "joints" else 3
        self.action_space = spaces.Box(-1.0, 1.0, shape=(n_actions,), dtype=np.float32)
        self.observation_space = self._make_observation_space()
        self.target = np.zeros(3)
        self.dynamics: dict[str, float] = {}  # this episode's drawn dynamics factors (none: the nominal arm)

    @property
    def control_period(self) -> float:
        """Seconds between two actions: ``n_substeps`` physics steps of 1/60 s."""
        return self.n_substeps * PHYSICS_TIMESTEP

    def _action_bounds(self) -> np.ndarray:
        return np.ones(self.arm.observe_actions * (self.robot.n_joints if self.control_mode == "joints" else 3))

    def _make_observation_space(self) -> spaces.Space:
        return _box(self._joint_bounds(), _position_bounds(3), self._action_bounds())

    def _joint_bounds(self) -> np.ndarray:
        # Velocities are clipped to the URDF's limit in the observation (collisions can exceed it).
        limits = np.maximum(np.abs(self.robot.lower_limits), np.abs(self.robot.upper_limits))
        return np.concatenate([limits, self.robot.max_velocities])

    def _make_obs(self, joint_pos: np.ndarray, joint_vel: np.ndarray, ee: np.ndarray, target: np.ndarray) -> Any:
        joint_vel = np.clip(joint_vel, -self.robot.max_velocities, self.robot.max_velocities)
        parts = [joint_pos, joint_vel, ee, target, target - ee, self.arm.observed_actions()]
        return np.concatenate(parts).astype(np.float32)

    def _observe(self) -> tuple[Any, dict[str, Any]]:
        joint_pos, joint_vel = self.robot.joint_state()
        ee = self.robot.ee_position()
        # From the float32 positions the observation holds, so compute_reward on them agrees bit for bit.
        distance = goal_distance(ee.astype(np.float32), self.target.astype(np.float32))
        info = {
            "is_success": bool(distance < self.distance_threshold),
            "distance": float(distance),
            "ee_position": ee,
            "target_position": self.target.copy(),
            "joint_position": joint_pos,
            "joint_velocity": joint_vel,
        }
        # What the sensors report: the encoders, the end effector through them (first-order forward kinematics of
        # the measured joints), the camera's target.
        seen_pos, seen_vel = self.arm.measure_joints(joint_pos, joint_vel, self.np_random)
        seen_ee = ee if seen_pos is joint_pos else ee + self.robot.jacobian(joint_pos) @ (seen_pos - joint_pos)
        self._seen = (seen_pos, seen_ee)
        seen_target = self.arm.measure_target(self.target, self.np_random)
        return self._make_obs(seen_pos, seen_vel, seen_ee, seen_target), info

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict]:
        """Start from the noisy home posture with a new target.

        ``options={"target_position": xyz}`` fixes the target instead of drawing it.
        """
        client = self._require_client()
        super().reset(seed=seed)
        options = options or {}
        noise = self.np_random.uniform(-self.home_noise, self.home_noise, size=self.robot.n_joints)
        start = np.clip(self.robot.home + noise, self.robot.lower_limits, self.robot.upper_limits)
        if "target_position" in options:
            self.target = _target_position(options["target_position"], self.robot)
        elif self._sample_targets:
            self.target = self._sampled_target(self.np_random)
        else:
            self.target = self.np_random.uniform(self.target_low, self.target_high)
        self.robot.reset(start)
        # After the target: one seed starts every episode alike, whatever the sensors and dynamics draw.
        self.dynamics = self.arm.reset(self.np_random, self.action_space.shape[0])  # type: ignore[index]
        if self.arm.randomises_dynamics:
            self.robot.set_dynamics(**self.dynamics)
        client.resetBasePositionAndOrientation(self._marker, self.target.tolist(), (0, 0, 0, 1))
        return self._observe()

    def step(self, action: np.ndarray) -> tuple[Any, float, bool, bool, dict]:
        client = self._require_client()
        action = np.asarray(action, dtype=np.float64)
        if action.shape != self.action_space.shape:
            raise ValueError(f"action must have shape {self.action_space.shape}, got {action.shape}")
        if not np.all(np.isfinite(action)):
            raise ValueError(f"action must be finite, got {action}")
        action = np.clip(action, -1.0, 1.0)
        applied = self.arm.actuate(action, self.np_random)
        # Relative to what the controller measured (exactly the state, with exact sensors).
        seen_joints, seen_ee = self._seen
        if self.control_mode == "joints":
            self.robot.command(seen_joints + applied * self.max_joint_step)
        else:
            ee_target = np.clip(
                seen_ee + applied * self.max_ee_step, self.target_low - EE_MARGIN, self.target_high + EE_MARGIN
            )
            self.robot.command(self.robot.inverse_kinematics(ee_target))
        for _ in range(self.n_substeps):
            client.stepSimulation()
        obs, info = self._observe()
        reward = float(self._reward(np.float32(info["distance"])))
        return obs, reward, bool(info["is_success"]) and self.end_on_success, False, info

    def _sampled_target(self, rng: np.random.Generator) -> np.ndarray:
        """Where the end effector is at a posture drawn around home (``target_spread``), at least
        ``min_target_height`` above the table: a target the arm can reach (drawn again until one is)."""
        description = self.robot.description
        while True:
            spread = rng.uniform(-description.target_spread, description.target_spread, self.robot.n_joints)
            posture = np.clip(self.robot.home + spread, self.robot.lower_limits, self.robot.upper_limits)
            target = self.robot.forward_kinematics(posture)
            if target[2] >= description.min_target_height:
                return target

    def _reward(self, distance: np.ndarray) -> np.ndarray:
        if self.reward_type == "sparse":
            return -(distance >= self.distance_threshold).astype(np.float32)
        return -distance.astype(np.float32)

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        client = self._require_client()
        view = client.computeViewMatrixFromYawPitchRoll(
            cameraTargetPosition=(0.4, 0.0, 0.3), distance=1.3, yaw=55, pitch=-25, roll=0, upAxisIndex=2
        )
        projection = client.computeProjectionMatrixFOV(
            fov=60, aspect=self.render_width / self.render_height, nearVal=0.05, farVal=5.0
        )
        _, _, rgba, _, _ = client.getCameraImage(
            self.render_width,
            self.render_height,
            viewMatrix=view,
            projectionMatrix=projection,
            renderer=pybullet.ER_TINY_RENDERER,
        )
        return np.asarray(rgba, dtype=np.uint8).reshape(self.render_height, self.render_width, 4)[:, :, :3]

    def close(self) -> None:
        if self._client is not None:
            self._client.disconnect()
            # BulletClient.__del__ disconnects again unless told it is done: at interpreter exit (after a Ctrl-C)
            # that printed a traceback from a half torn-down pybullet module.
            self._client._client = -1
            self._client = None

    def _require_client(self) -> BulletClient:
        if self._client is None:
            raise RuntimeError(f"{type(self).__name__} is closed: make a new env to step or reset it")
        return self._client


class KukaReachGoalEnv(KukaReachEnv):
    """``KukaReachEnv`` with a goal-conditioned ``Dict`` observation for HER.

    ``observation``: joint positions, joint velocities and end-effector position (17);
    ``achieved_goal``: end-effector position; ``desired_goal``: target position.
    """

    def _make_observation_space(self) -> spaces.Space:
        goal = _box(_position_bounds(1))
        return spaces.Dict(
            {
                "observation": _box(self._joint_bounds(), _position_bounds(1), self._action_bounds()),
                "achieved_goal": goal,
                "desired_goal": goal,
            }
        )

    def _make_obs(
        self, joint_pos: np.ndarray, joint_vel: np.ndarray, ee: np.ndarray, target: np.ndarray
    ) -> dict[str, np.ndarray]:
        joint_vel = np.clip(joint_vel, -self.robot.max_velocities, self.robot.max_velocities)
        # achieved_goal is where the robot measures its end effector: what HER relabels with is what it knows.
        return {
            "observation": np.concatenate([joint_pos, joint_vel, ee, self.arm.observed_actions()]).astype(np.float32),
            "achieved_goal": ee.astype(np.float32),
            "desired_goal": target.astype(np.float32),
        }

    def compute_reward(self, achieved_goal: np.ndarray, desired_goal: np.ndarray, info: Any) -> np.ndarray:
        """The native reward, vectorised over leading dimensions (as ``HerReplayBuffer`` calls it)."""
        return self._reward(goal_distance(np.asarray(achieved_goal), np.asarray(desired_goal)))


def goal_distance(achieved_goal: np.ndarray, desired_goal: np.ndarray) -> np.ndarray:
    """Euclidean distance over the last axis (paper eq. 6), the same formula for one goal or a batch."""
    return np.sqrt(np.sum(np.square(achieved_goal - desired_goal), axis=-1))


def _position_bounds(n_vectors: int) -> np.ndarray:
    # The arm reaches about 1.3 m from its base: 2 m bounds every position and difference of positions.
    return np.full(3 * n_vectors, 2.0)


def _box(*bounds: np.ndarray) -> spaces.Box:
    high = np.concatenate(bounds).astype(np.float32)
    return spaces.Box(-high, high, dtype=np.float32)


def _check_choice(name: str, value: object, allowed: tuple) -> None:
    if value not in allowed:
        raise ValueError(f"{name} must be one of {allowed}, got {value!r}")


def _target_box(low: Any, high: Any, robot: Arm, workspace: Any) -> tuple[np.ndarray, np.ndarray]:
    """``target_low`` / ``target_high`` (default: the robot's workspace): a box of three-number corners, every corner
    within the arm's reach."""
    box = []
    for name, value, index in (("target_low", low, 0), ("target_high", high, 1)):
        if value is None and workspace is None:
            raise ValueError(f"{name}: give target_low and target_high both (the robot has no workspace box)")
        try:
            corner = (
                np.array(workspace[index], dtype=np.float64) if value is None else np.asarray(value, dtype=np.float64)
            )
        except (TypeError, ValueError):
            corner = np.empty(0)
        if corner.shape != (3,) or not np.all(np.isfinite(corner)):
            raise ValueError(f"{name} must be three finite numbers x, y, z in metres, got {value!r}")
        box.append(corner)
    if np.any(box[0] > box[1]):
        raise ValueError(f"target_low {box[0].tolist()} must be <= target_high {box[1].tolist()} on every axis")
    for point in itertools.product(*zip(*box, strict=True)):
        _target_position(np.array(point), robot, name="a corner of the target box")
    return box[0], box[1]


def _target_position(value: Any, robot: Arm, name: str = "target_position") -> np.ndarray:
    """``reset(options={"target_position": xyz})``: three finite numbers within the arm's reach."""
    try:
        target = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        target = np.empty(0)
    if target.shape != (3,) or not np.all(np.isfinite(target)):
        raise ValueError(f"{name} must be three finite numbers x, y, z in metres, got {value!r}")
    distance = float(np.linalg.norm(target - robot.shoulder))
    if distance > robot.reach:
        raise ValueError(
            f"{name} {target.tolist()} is {distance:.2f} m from the arm's shoulder "
            f"{robot.shoulder.round(3).tolist()}, beyond its reach of {robot.reach:.2f} m"
        )
    return target
