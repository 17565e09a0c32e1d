"""The Kuka iiwa 7-DOF arm shipped with ``pybullet_data``, standing on a table."""

from __future__ import annotations

import numpy as np
import pybullet
import pybullet_data
from pybullet_utils.bullet_client import BulletClient

N_JOINTS = 7
#: ``lbr_iiwa_link_7``, the flange: its frame origin is the end-effector point.
EE_LINK = 6
#: A bent home posture (end effector about 0.59 m in front of the base, 0.42 m above the table).
HOME_POSITION = np.array([0.0, 0.6, 0.0, -1.5, 0.0, 1.0, 0.0])
#: Table: a box whose top is the plane z = 0 that the robot base stands on.
TABLE_HALF_EXTENTS = (0.65, 0.6, 0.025)
TABLE_CENTER = (0.35, 0.0, -0.025)


class KukaIiwa:
    """The arm and its table in one PyBullet client.

    Joint targets go through PyBullet's position controller. The gain is raised from PyBullet's
    default (``positionGain=0.1``, which covers only about a third of a 0.05 rad command in four
    substeps) to 0.8, which covers about 95 % of it in the env's two 1/60 s substeps
    (``tests/test_env.py`` checks this).

    :param client: the PyBullet client that owns the bodies
    :param position_gain: PyBullet ``positionGain`` of every joint motor
    :param max_force: maximum motor torque in N m (the URDF's effort limit)
    """

    def __init__(self, client: BulletClient, position_gain: float = 0.8, max_force: float = 300.0) -> None:
        self._p = client
        client.setAdditionalSearchPath(pybullet_data.getDataPath())
        self.body = client.loadURDF("kuka_iiwa/model.urdf", basePosition=(0, 0, 0), useFixedBase=True)
        table_shape = client.createCollisionShape(pybullet.GEOM_BOX, halfExtents=TABLE_HALF_EXTENTS)
        table_visual = client.createVisualShape(
            pybullet.GEOM_BOX, halfExtents=TABLE_HALF_EXTENTS, rgbaColor=(0.55, 0.4, 0.3, 1)
        )
        self.table = client.createMultiBody(0, table_shape, table_visual, basePosition=TABLE_CENTER)
        infos = [client.getJointInfo(self.body, j) for j in range(N_JOINTS)]
        self.lower_limits = np.array([info[8] for info in infos])
        self.upper_limits = np.array([info[9] for info in infos])
        self.max_velocities = np.array([info[11] for info in infos])
        # As loaded, every joint is at 0 and the arm stands straight up: the flange's distance from the shoulder
        # (joint 2) is the arm's reach; nothing farther from the shoulder can be reached.
        self.shoulder = np.array(client.getLinkState(self.body, 1)[4])
        self.reach = float(np.linalg.norm(np.array(client.getLinkState(self.body, EE_LINK)[4]) - self.shoulder))
        self._joints = list(range(N_JOINTS))
        self._gains = [position_gain] * N_JOINTS
        self._forces = [max_force] * N_JOINTS
        # The nominal dynamics, which set_dynamics scales: the URDF's link masses and joint damping.
        self.position_gain, self.max_force = position_gain, max_force
        self.masses = np.array([client.getDynamicsInfo(self.body, j)[0] for j in range(N_JOINTS)])
        self.damping = np.array([info[6] for info in infos])

    def set_dynamics(
        self,
        link_mass_scale: float = 1.0,
        joint_damping_scale: float = 1.0,
        position_gain_scale: float = 1.0,
        max_force_scale: float = 1.0,
    ) -> None:
        """Scale the nominal link masses, joint damping, position gain and motor force limit (one factor each)."""
        for joint in self._joints:
            self._p.changeDynamics(
                self.body,
                joint,
                mass=float(self.masses[joint] * link_mass_scale),
                jointDamping=float(self.damping[joint] * joint_damping_scale),
            )
        self._gains = [self.position_gain * position_gain_scale] * N_JOINTS
        self._forces = [self.max_force * max_force_scale] * N_JOINTS

    def jacobian(self, joint_positions: np.ndarray) -> np.ndarray:
        """The end-effector point's 3 x 7 position Jacobian at ``joint_positions``."""
        zeros = [0.0] * N_JOINTS
        linear, _ = self._p.calculateJacobian(
            self.body, EE_LINK, [0.0, 0.0, 0.0], [float(q) for q in joint_positions], zeros, zeros
        )
        return np.array(linear)

    def reset(self, joint_positions: np.ndarray) -> None:
        """Teleport the joints to ``joint_positions`` at rest and hold them there."""
        for joint, angle in zip(self._joints, joint_positions, strict=True):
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
        return np.array(self._p.getLinkState(self.body, EE_LINK, computeForwardKinematics=True)[4])

    def inverse_kinematics(self, position: np.ndarray, rest_pose: np.ndarray = HOME_POSITION) -> np.ndarray:
        """Joint positions within the limits that put the end effector at ``position``."""
        solution = self._p.calculateInverseKinematics(
            self.body,
            EE_LINK,
            position.tolist(),
            lowerLimits=self.lower_limits.tolist(),
            upperLimits=self.upper_limits.tolist(),
            jointRanges=(self.upper_limits - self.lower_limits).tolist(),
            restPoses=rest_pose.tolist(),
            maxNumIterations=100,
            residualThreshold=1e-4,
        )
        return np.clip(np.array(solution[:N_JOINTS]), self.lower_limits, self.upper_limits)
