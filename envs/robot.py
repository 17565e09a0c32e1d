"""The arms of the reach envs: a robot description (a URDF and what to control of it) and the arm it loads.

:data:`KUKA_IIWA` is the Kuka iiwa 7-DOF arm the paper's task uses; :data:`FRANKA_PANDA` and :data:`XARM6` are the
Franka Panda (its fingers held still) and the UFactory xArm6, all three from ``pybullet_data``, each standing on the
same table. A user's own arm is a :class:`RobotDescription` of its URDF, or the URDF's path alone
(:func:`describe`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pybullet
import pybullet_data
from pybullet_utils.bullet_client import BulletClient

#: Table: a box whose top is the plane z = 0 that the robot base stands on.
TABLE_HALF_EXTENTS = (0.65, 0.6, 0.025)
TABLE_CENTER = (0.35, 0.0, -0.025)


@dataclass(frozen=True)
class RobotDescription:
    """An arm for the reach envs.

    :param urdf: the URDF, a path or a name in ``pybullet_data`` (``"franka_panda/panda.urdf"``)
    :param joints: the controlled joints, by name or index, in action order (default: every revolute or prismatic
        joint); the others are held where they load
    :param ee_link: the end-effector link, by name or index (default: the last link); its frame origin is the
        end-effector point
    :param home: the start posture of the controlled joints in rad (default: the middle of each joint's limits)
    :param base_position: where the base stands, in metres (the table top is z = 0)
    :param table: stand the arm on the table (``TABLE_HALF_EXTENTS``, ``TABLE_CENTER``)
    :param workspace: a box ``(low, high)`` that targets are drawn from uniformly; None: a target is where the end
        effector is at a posture drawn around the home posture (``target_spread``), above the table by
        ``min_target_height``: reachable by construction, for any arm
    :param target_spread: half-width in rad of the uniform draw around the home posture (``workspace=None``)
    :param min_target_height: metres above the table every drawn target is (``workspace=None``)
    :param position_gain: PyBullet ``positionGain`` of every controlled joint's motor
    :param max_force: each joint's motor torque limit in N m (default: the URDF's effort limit)
    """

    urdf: str
    joints: tuple[int | str, ...] | None = None
    ee_link: int | str | None = None
    home: tuple[float, ...] | None = None
    base_position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    table: bool = True
    workspace: tuple[tuple[float, ...], tuple[float, ...]] | None = None
    target_spread: float = 0.6
    min_target_height: float = 0.1
    position_gain: float = 0.8
    max_force: float | None = None
    name: str = field(default="", compare=False)


#: The Kuka iiwa of the paper's task: the flange (``lbr_iiwa_link_7``) is the end-effector point; a bent home posture
#: (end effector about 0.59 m in front of the base, 0.42 m above the table); targets in a box in front of it, on and
#: above the table, within the joint limits.
KUKA_IIWA = RobotDescription(
    urdf="kuka_iiwa/model.urdf",
    joints=tuple(range(7)),
    ee_link=6,
    home=(0.0, 0.6, 0.0, -1.5, 0.0, 1.0, 0.0),
    workspace=((0.35, -0.3, 0.1), (0.7, 0.3, 0.35)),
    max_force=300.0,
    name="kuka_iiwa",
)
#: The Franka Panda: seven arm joints (the fingers held still, open), the point between the fingertips
#: (``panda_grasptarget``) as the end effector, its "ready" posture as home.
FRANKA_PANDA = RobotDescription(
    urdf="franka_panda/panda.urdf",
    joints=tuple(f"panda_joint{i}" for i in range(1, 8)),
    ee_link="panda_grasptarget",
    home=(0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785),
    name="franka_panda",
)
#: The UFactory xArm6: six joints, the flange (``link6``) as the end effector.
XARM6 = RobotDescription(
    urdf="xarm/xarm6_robot.urdf",
    joints=tuple(f"joint{i}" for i in range(1, 7)),
    ee_link="link6",
    home=(0.0, 0.0, -1.0, 0.0, 1.0, 0.0),
    name="xarm6",
)
ROBOTS = {robot.name: robot for robot in (KUKA_IIWA, FRANKA_PANDA, XARM6)}

#: The Kuka's home posture (the tests read it).
HOME_POSITION = np.array(KUKA_IIWA.home)


def describe(robot: RobotDescription | str | Path) -> RobotDescription:
    """A description from ``robot``: a description as it is, a shipped arm's name (:data:`ROBOTS`), or a URDF path
    (every revolute or prismatic joint controlled, the last link the end effector)."""
    if isinstance(robot, RobotDescription):
        return robot
    if isinstance(robot, str) and robot in ROBOTS:
        return ROBOTS[robot]
    if isinstance(robot, str | Path):
        return RobotDescription(urdf=str(robot), name=Path(robot).stem)
    raise ValueError(f"robot must be a RobotDescription, a URDF path or one of {sorted(ROBOTS)}, got {robot!r}")


class Arm:
    """An arm (and its table) in one PyBullet client, loaded from its description.

    Joint targets go through PyBullet's position controller. The gain is raised from PyBullet's
    default (``positionGain=0.1``, which covers only about a third of a 0.05 rad command in four
    substeps) to 0.8, which covers about 95 % of it in the env's two 1/60 s substeps
    (``tests/test_env.py`` checks this).

    :param client: the PyBullet client that owns the bodies
    :param robot: the arm (:func:`describe`); a name, a joint, a link or a home posture that the URDF does not have
        is refused in one line naming what the URDF has
    """

    def __init__(self, client: BulletClient, robot: RobotDescription | str | Path = KUKA_IIWA) -> None:
        self.description = description = describe(robot)
        self._p = client
        client.setAdditionalSearchPath(pybullet_data.getDataPath())
        urdf = description.urdf
        if not (Path(urdf).is_file() or (Path(pybullet_data.getDataPath()) / urdf).is_file()):
            raise ValueError(
                f"robot: no URDF at {urdf} (a path, or a file in pybullet_data such as kuka_iiwa/model.urdf)"
            )
        try:
            self.body = client.loadURDF(urdf, basePosition=description.base_position, useFixedBase=True)
        except pybullet.error as error:
            raise ValueError(f"robot: PyBullet cannot load {urdf}: {error}") from None
        if description.table:
            table_shape = client.createCollisionShape(pybullet.GEOM_BOX, halfExtents=TABLE_HALF_EXTENTS)
            table_visual = client.createVisualShape(
                pybullet.GEOM_BOX, halfExtents=TABLE_HALF_EXTENTS, rgbaColor=(0.55, 0.4, 0.3, 1)
            )
            self.table = client.createMultiBody(0, table_shape, table_visual, basePosition=TABLE_CENTER)
        infos = [client.getJointInfo(self.body, j) for j in range(client.getNumJoints(self.body))]
        # PyBullet's inverse kinematics and Jacobian take every movable joint; the controlled ones are a subset.
        self._movable = [j for j, info in enumerate(infos) if info[2] != pybullet.JOINT_FIXED]
        self._joints = self._indices(description.joints, infos)
        self.n_joints = len(self._joints)
        self.ee_link = self._link(description.ee_link, infos)
        controlled = [infos[j] for j in self._joints]
        self.lower_limits = np.array([info[8] for info in controlled])
        self.upper_limits = np.array([info[9] for info in controlled])
        self.max_velocities = np.array([info[11] for info in controlled])
        if not np.all(self.lower_limits < self.upper_limits) or not np.all(self.max_velocities > 0):
            raise ValueError(f"robot: every controlled joint of {urdf} needs limits and a velocity limit in the URDF")
        if description.home is None:
            self.home = (self.lower_limits + self.upper_limits) / 2
        else:
            self.home = np.asarray(description.home, dtype=float)
            if self.home.shape != (self.n_joints,):
                raise ValueError(f"robot: home has {self.home.size} angles for {self.n_joints} controlled joints")
            outside = [name for name, q, lo, hi in zip(self._names(), self.home, self.lower_limits, self.upper_limits,
                                                        strict=True) if not lo <= q <= hi]  # fmt: skip
            if outside:
                raise ValueError(f"robot: home posture outside the joint limits of {', '.join(outside)}")
        self._held = {j: client.getJointState(self.body, j)[0] for j in self._movable if j not in self._joints}
        # Inverse kinematics' null space: every movable joint's limits (a held joint's too: a zero range hangs it).
        self._ik_low = [infos[j][8] for j in self._movable]
        self._ik_high = [infos[j][9] for j in self._movable]
        for joint in self._held:  # held where they load (the Panda's fingers), by their own motors
            client.setJointMotorControl2(self.body, joint, pybullet.POSITION_CONTROL, targetPosition=self._held[joint])
        # As loaded, every joint is at 0: the end effector's distance from the first moving link's origin (the
        # shoulder) bounds the arm's reach.
        self.shoulder = np.array(client.getLinkState(self.body, self._joints[min(1, self.n_joints - 1)])[4])
        straight = float(np.linalg.norm(np.array(client.getLinkState(self.body, self.ee_link)[4]) - self.shoulder))
        # An arm that does not stand straight at 0 (the xArm6): the farthest of postures drawn within the limits too
        # (not for an arm with a workspace box, whose corners are checked against the straight reach: the Kuka).
        postures = np.random.default_rng(0).uniform(self.lower_limits, self.upper_limits, size=(300, self.n_joints))
        farthest = (
            0.0
            if description.workspace
            else max(float(np.linalg.norm(self.forward_kinematics(q) - self.shoulder)) for q in postures)
        )
        self.reach = max(straight, farthest)
        forces = [description.max_force or info[10] for info in controlled]
        self._gains = [description.position_gain] * self.n_joints
        self._forces = forces
        # The nominal dynamics, which set_dynamics scales: the URDF's link masses and joint damping.
        self.position_gain, self.max_forces = description.position_gain, np.array(forces)
        self.masses = np.array([client.getDynamicsInfo(self.body, j)[0] for j in self._joints])
        self.damping = np.array([info[6] for info in controlled])

    def _names(self) -> list[str]:
        return [self._p.getJointInfo(self.body, j)[1].decode() for j in self._joints]

    def _indices(self, joints: tuple[int | str, ...] | None, infos: list[Any]) -> list[int]:
        names = [info[1].decode() for info in infos]
        if joints is None:
            return list(self._movable)
        indices = []
        for joint in joints:
            index = names.index(joint) if isinstance(joint, str) and joint in names else joint
            if not (isinstance(index, int) and index in self._movable):
                movable = ", ".join(names[j] for j in self._movable)
                raise ValueError(f"robot: no movable joint {joint!r} in {self.description.urdf}; it has: {movable}")
            indices.append(index)
        return indices

    def _link(self, link: int | str | None, infos: list[Any]) -> int:
        names = [info[12].decode() for info in infos]
        if link is None:
            return len(infos) - 1
        index = names.index(link) if isinstance(link, str) and link in names else link
        if not (isinstance(index, int) and 0 <= index < len(infos)):
            raise ValueError(f"robot: no link {link!r} in {self.description.urdf}; it has: {', '.join(names)}")
        return index

    def set_dynamics(
        self,
        link_mass_scale: float = 1.0,
        joint_damping_scale: float = 1.0,
        position_gain_scale: float = 1.0,
        max_force_scale: float = 1.0,
    ) -> None:
        """Scale the nominal link masses, joint damping, position gain and motor force limit (one factor each)."""
        for joint, mass, damping in zip(self._joints, self.masses, self.damping, strict=True):
            self._p.changeDynamics(
                self.body, joint, mass=float(mass * link_mass_scale), jointDamping=float(damping * joint_damping_scale)
            )
        self._gains = [self.position_gain * position_gain_scale] * self.n_joints
        self._forces = [float(f * max_force_scale) for f in self.max_forces]

    def _all_joints(self, joint_positions: np.ndarray) -> list[float]:
        """Every movable joint's position: the controlled ones given, the held ones where they are held."""
        given = dict(zip(self._joints, joint_positions, strict=True))
        return [float(given[j]) if j in given else float(self._held[j]) for j in self._movable]

    def jacobian(self, joint_positions: np.ndarray) -> np.ndarray:
        """The end-effector point's 3 x n position Jacobian at ``joint_positions`` (controlled joints)."""
        zeros = [0.0] * len(self._movable)
        linear, _ = self._p.calculateJacobian(
            self.body, self.ee_link, [0.0, 0.0, 0.0], self._all_joints(joint_positions), zeros, zeros
        )
        columns = [self._movable.index(j) for j in self._joints]
        return np.array(linear)[:, columns]

    def reset(self, joint_positions: np.ndarray) -> None:
        """Teleport the joints to ``joint_positions`` at rest (the held ones where they are held) and hold them."""
        for joint, angle in zip(self._joints, joint_positions, strict=True):
            self._p.resetJointState(self.body, joint, float(angle), 0.0)
        for joint, angle in self._held.items():
            self._p.resetJointState(self.body, joint, float(angle), 0.0)
        self.command(joint_positions)

    def command(self, joint_positions: np.ndarray) -> None:
        """Set the position controller's targets, clipped to the joint limits."""
        targets = np.clip(joint_positions, self.lower_limits, self.upper_limits)
        self._p.setJointMotorControlArray(
            self.body,
            self._joints,
            pybullet.POSITION_CONTROL,
            targetPositions=targets.tolist(),
            forces=self._forces,
            positionGains=self._gains,
        )

    def joint_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Joint positions (rad) and velocities (rad/s)."""
        states = self._p.getJointStates(self.body, self._joints)
        return np.array([s[0] for s in states]), np.array([s[1] for s in states])

    def ee_position(self) -> np.ndarray:
        """World position of the end-effector frame."""
        return np.array(self._p.getLinkState(self.body, self.ee_link, computeForwardKinematics=True)[4])

    def inverse_kinematics(self, position: np.ndarray, rest_pose: np.ndarray | None = None) -> np.ndarray:
        """Joint positions within the limits that put the end effector at ``position`` (from ``rest_pose``, by
        default the home posture)."""
        rest = self.home if rest_pose is None else rest_pose
        low, high = self._ik_low, self._ik_high
        solution = self._p.calculateInverseKinematics(
            self.body,
            self.ee_link,
            position.tolist(),
            lowerLimits=low,
            upperLimits=high,
            jointRanges=(np.array(high) - np.array(low)).tolist(),
            restPoses=self._all_joints(rest),
            maxNumIterations=100,
            residualThreshold=1e-4,
        )
        columns = [self._movable.index(j) for j in self._joints]
        return np.clip(np.array(solution)[columns], self.lower_limits, self.upper_limits)

    def forward_kinematics(self, joint_positions: np.ndarray) -> np.ndarray:
        """Where the end effector is at ``joint_positions`` (the arm is moved there: call before :meth:`reset`)."""
        for joint, angle in zip(self._joints, joint_positions, strict=True):
            self._p.resetJointState(self.body, joint, float(angle), 0.0)
        return self.ee_position()


#: The name the Kuka's arm had (``KukaIiwa(client)``).
KukaIiwa = Arm
