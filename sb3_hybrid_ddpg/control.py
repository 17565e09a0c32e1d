"""A fixed-rate control loop for an exported actor, with the clamps a real arm needs.

The arm is one small interface, :class:`Arm`: read the joints and the policy's observation, command joint
targets, stop. :class:`SimulatedArm` is the simulated Kuka standing in for the hardware; a user with a real arm
writes the same three methods over their controller's API. :func:`run_loop` calls the policy once per cycle at a
fixed rate and, before a command reaches the arm, clamps it: no joint moves more than ``max_joint_step`` per cycle,
none leaves its limits less a margin, and a cycle that overruns its deadline (a late observation, a slow policy)
stops the arm (the watchdog) instead of sending a stale command.

    python -m sb3_hybrid_ddpg.control actor.onnx --rate 30 --seconds 5     # on the simulated arm
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np


class Arm(Protocol):
    """The hardware behind the loop.

    ``lower`` / ``upper``: the joint limits in rad; :meth:`read`: the policy's observation and the measured joint
    positions; :meth:`command`: joint position targets (already clamped); :meth:`stop`: hold still (brakes, or the
    controller's hold mode)."""

    lower: np.ndarray
    upper: np.ndarray

    def read(self) -> tuple[Any, np.ndarray]: ...

    def command(self, joint_targets: np.ndarray) -> None: ...

    def stop(self) -> None: ...


class CartesianArm(Arm, Protocol):
    """An arm for a policy whose actions are end-effector steps (``control_mode="ee"``): also the measured
    end-effector position (m, the base frame) and the controller's inverse kinematics (joint positions that put the end
    effector at a position)."""

    def end_effector(self) -> np.ndarray: ...

    def inverse_kinematics(self, position: np.ndarray) -> np.ndarray: ...


class SimulatedArm:
    """The simulated Kuka (``KukaReach-v0`` or ``KukaReachGoal-v0``) as an :class:`Arm` (and a
    :class:`CartesianArm`): a command sets the position controller's targets and runs the simulation for one control
    period.

    :param env_id: the env whose arm and target to use
    :param seed: the reset seed (its target and start posture)
    :param env_kwargs: the env's keywords (the sensor model, say)
    """

    def __init__(self, env_id: str = "KukaReach-v0", seed: int = 0, env_kwargs: dict[str, Any] | None = None) -> None:
        import gymnasium as gym

        import sb3_hybrid_ddpg  # noqa: F401  (registers the env ids)

        made: Any = gym.make(env_id, **{"end_on_success": False, **(env_kwargs or {})})
        self.env: Any = made.unwrapped
        self.obs, self.info = self.env.reset(seed=seed)
        self.lower, self.upper = self.env.robot.lower_limits, self.env.robot.upper_limits
        self.stopped = False

    def read(self) -> tuple[Any, np.ndarray]:
        return self.obs, self.env._seen[0]  # the encoders' reading, as the observation holds it

    def end_effector(self) -> np.ndarray:
        return self.env._seen[1]  # through the measured joints, as the observation holds it

    def inverse_kinematics(self, position: np.ndarray) -> np.ndarray:
        return self.env.robot.inverse_kinematics(np.asarray(position, dtype=float))

    def command(self, joint_targets: np.ndarray) -> None:
        self.env.robot.command(joint_targets)
        for _ in range(self.env.n_substeps):
            self.env._require_client().stepSimulation()
        self.obs, self.info = self.env._observe()

    def stop(self) -> None:
        self.env.robot.command(self.env.robot.joint_state()[0])  # hold where it is
        self.stopped = True

    def close(self) -> None:
        self.env.close()


@dataclass
class LoopReport:
    """What one run of the loop measured: each cycle's policy and whole-cycle time (s), the cycles whose command
    was clamped, and whether (and at which cycle) the watchdog stopped the arm."""

    policy_s: list[float] = field(default_factory=list)
    cycle_s: list[float] = field(default_factory=list)
    clamped: int = 0
    stopped_at: int | None = None

    def summary(self) -> dict[str, Any]:
        policy, cycle = np.array(self.policy_s) * 1000, np.array(self.cycle_s) * 1000
        return {
            "cycles": len(self.cycle_s),
            "policy_ms_p50": float(np.percentile(policy, 50)) if len(policy) else None,
            "policy_ms_p99": float(np.percentile(policy, 99)) if len(policy) else None,
            "cycle_ms_p99": float(np.percentile(cycle, 99)) if len(cycle) else None,
            "clamped_cycles": self.clamped,
            "stopped_by_watchdog_at": self.stopped_at,
        }


def run_loop(
    policy: Any,
    arm: Arm,
    rate_hz: float = 30.0,
    cycles: int = 150,
    max_joint_step: float = 0.05,
    limit_margin: float = 0.02,
    watchdog_s: float | None = None,
    realtime: bool = True,
    max_ee_step: float | None = None,
) -> LoopReport:
    """Run ``policy`` on ``arm`` for ``cycles`` cycles at ``rate_hz``.

    :param policy: anything with SB3's ``predict(obs, deterministic=True)`` (``OnnxPolicy``, an SB3 model)
        returning actions in [-1, 1] per joint, as this package's envs take them
    :param max_joint_step: the largest joint move per cycle in rad (the env's ``max_joint_step``): an action of 1
        is this step, and no command moves a joint farther from its measured position
    :param limit_margin: rad kept from each joint limit
    :param watchdog_s: the deadline from the start of a cycle to its command (default: one period); a cycle past it
        stops the arm and ends the loop
    :param realtime: wait for each period to end (False: as fast as the arm steps, for tests and benchmarks)
    :param max_ee_step: a policy of end-effector steps (``control_mode="ee"``, the env's ``max_ee_step`` in m): an
        action of 1 per axis is this step from the measured end effector, turned into joint targets by the arm's
        inverse kinematics (a :class:`CartesianArm`), then clamped as above; None: joint actions
    """
    if max_ee_step is not None and not (np.isfinite(max_ee_step) and max_ee_step > 0):
        raise ValueError(f"max_ee_step must be a finite number > 0 or None, got {max_ee_step!r}")
    if max_ee_step is not None and not all(hasattr(arm, n) for n in ("end_effector", "inverse_kinematics")):
        raise ValueError("max_ee_step (end-effector actions) needs an arm with end_effector and inverse_kinematics")
    for name, value in (("rate_hz", rate_hz), ("max_joint_step", max_joint_step)):
        if not (np.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    if not (isinstance(cycles, int) and cycles >= 1):
        raise ValueError(f"cycles must be an integer >= 1, got {cycles!r}")
    if not (np.isfinite(limit_margin) and limit_margin >= 0):
        raise ValueError(f"limit_margin must be a finite number >= 0, got {limit_margin!r}")
    period = 1.0 / rate_hz
    deadline = period if watchdog_s is None else watchdog_s
    report = LoopReport()
    start = time.perf_counter()
    for cycle in range(cycles):
        begin = time.perf_counter()
        obs, joints = arm.read()
        action, _ = policy.predict(obs, deterministic=True)
        computed = time.perf_counter()
        report.policy_s.append(computed - begin)
        action = np.asarray(action, dtype=float).reshape(-1)
        if max_ee_step is None:
            asked = joints + action * max_joint_step
        else:  # the Cartesian step from where the arm measures its end effector, in joint targets
            asked = arm.inverse_kinematics(arm.end_effector() + np.clip(action, -1, 1) * max_ee_step)  # type: ignore[attr-defined]
        step = np.clip(asked - joints, -max_joint_step, max_joint_step)
        target = np.clip(joints + step, arm.lower + limit_margin, arm.upper - limit_margin)
        report.clamped += int(not np.array_equal(target, asked))
        if computed - begin > deadline or not np.all(np.isfinite(asked)):
            arm.stop()
            report.stopped_at = cycle
            break
        arm.command(target)
        report.cycle_s.append(time.perf_counter() - begin)
        if realtime:
            time.sleep(max(0.0, start + (cycle + 1) * period - time.perf_counter()))
    return report


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("onnx", help="an actor exported by python -m sb3_hybrid_ddpg export")
    parser.add_argument("--env", default="KukaReach-v0", help="the simulated arm's env (its observation)")
    parser.add_argument("--rate", type=float, default=30.0, help="control rate in Hz (the env's is 30)")
    parser.add_argument("--seconds", type=float, default=5.0, help="how long to run")
    parser.add_argument("--seed", type=int, default=0, help="the target and start posture")
    parser.add_argument(
        "--env-kwargs", default="{}", help='the env\'s keywords as the run trained, e.g. \'{"control_mode": "ee"}\''
    )
    args = parser.parse_args(argv)
    import json

    from .export import OnnxPolicy

    arm = SimulatedArm(args.env, args.seed, json.loads(args.env_kwargs))
    cartesian = arm.env.max_ee_step if arm.env.control_mode == "ee" else None
    try:
        cycles = max(1, round(args.seconds * args.rate))
        report = run_loop(OnnxPolicy(args.onnx), arm, args.rate, cycles, max_ee_step=cartesian)
        summary = report.summary()
        error = 1000 * arm.info["distance"]
        print(
            f"{summary['cycles']} cycles at {args.rate:g} Hz; policy p50 {summary['policy_ms_p50']:.3f} ms, p99 "
            f"{summary['policy_ms_p99']:.3f} ms; {summary['clamped_cycles']} cycles clamped; "
            f"watchdog: {summary['stopped_by_watchdog_at'] or 'never fired'}; final error {error:.0f} mm"
        )
    finally:
        arm.close()


if __name__ == "__main__":
    main()
