"""The sensor and actuator model of the reach envs: what a real arm's controller sees and does.

The simulation keeps the true state; :class:`ArmModel` stands between it and the policy. The policy observes the
joints through encoders (Gaussian noise per step), the end effector through those joints (the forward kinematics of
the measured joints, to first order: the Jacobian times the joint error), and the target through a camera (a bias
drawn once per episode, as a calibration error, plus noise per step). Its actions reach the motors
``action_latency`` control steps later, with actuator noise. Each episode may draw other dynamics: link masses (a
payload, a model error), the joints' damping, the position controller's gain and its force limit. Success and the
reward are judged on the true state. Every option at its default draws nothing, so the nominal env's trajectories
are unchanged bit for bit.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

#: The per-episode dynamics factors and the values that leave the nominal arm (a range (low, high) each).
DYNAMICS = {
    "link_mass_scale": (1.0, 1.0),
    "joint_damping_scale": (1.0, 1.0),
    "position_gain_scale": (1.0, 1.0),
    "max_force_scale": (1.0, 1.0),
}


#: Named settings of the model (``arm_preset=`` of the envs; explicit keywords override a preset's values).
#: ``realistic``: a real KUKA iiwa with a depth camera and a 30 Hz policy loop, each value's source in docs/env.md.
#: ``randomized``: wider ranges to train under (domain randomisation), with the pending action observed.
PRESETS: dict[str, dict[str, Any]] = {
    "realistic": {
        "joint_position_noise": 0.0002,
        "joint_velocity_noise": 0.005,
        "target_noise": 0.003,
        "target_bias": 0.005,
        "action_latency": 1,
        "actuator_noise": 0.02,
        "link_mass_scale": (1.0, 1.2),
        "joint_damping_scale": (0.8, 1.5),
        "position_gain_scale": (0.8, 1.0),
        "max_force_scale": (0.8, 1.0),
    },
    "randomized": {
        "joint_position_noise": 0.0005,
        "joint_velocity_noise": 0.01,
        "target_noise": 0.005,
        "target_bias": 0.008,
        "action_latency": 1,
        "observe_actions": 1,
        "actuator_noise": 0.05,
        "link_mass_scale": (0.9, 1.4),
        "joint_damping_scale": (0.5, 2.0),
        "position_gain_scale": (0.6, 1.0),
        "max_force_scale": (0.6, 1.0),
    },
}


def preset_options(preset: str | None, given: dict[str, Any]) -> dict[str, Any]:
    """The model's keywords: ``preset``'s values, then the ``given`` ones that differ from the defaults."""
    if preset is not None and preset not in PRESETS:
        raise ValueError(f"arm_preset must be one of {sorted(PRESETS)} or None, got {preset!r}")
    defaults = {f.name: f.default for f in fields(ArmModel) if f.repr}
    changed = {k: v for k, v in given.items() if not _same(v, defaults[k])}
    return {**(PRESETS[preset] if preset else {}), **changed}


def _same(a: Any, b: Any) -> bool:
    return (tuple(a) == tuple(b)) if isinstance(a, tuple | list) and isinstance(b, tuple | list) else a == b


@dataclass
class ArmModel:
    """The sensor, actuator and dynamics options of a reach env (its constructor keywords, documented there)."""

    joint_position_noise: float = 0.0
    joint_velocity_noise: float = 0.0
    target_noise: float = 0.0
    target_bias: float = 0.0
    action_latency: int = 0
    actuator_noise: float = 0.0
    observe_actions: int = 0
    link_mass_scale: tuple[float, float] = DYNAMICS["link_mass_scale"]
    joint_damping_scale: tuple[float, float] = DYNAMICS["joint_damping_scale"]
    position_gain_scale: tuple[float, float] = DYNAMICS["position_gain_scale"]
    max_force_scale: tuple[float, float] = DYNAMICS["max_force_scale"]
    bias: np.ndarray = field(default_factory=lambda: np.zeros(3), repr=False)
    pending: deque = field(default_factory=deque, repr=False)
    chosen: deque = field(default_factory=deque, repr=False)

    def __post_init__(self) -> None:
        for name in ("joint_position_noise", "joint_velocity_noise", "target_noise", "target_bias", "actuator_noise"):
            value = getattr(self, name)
            if not (_is_number(value) and 0 <= value < np.inf):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        for name in ("action_latency", "observe_actions"):
            value = getattr(self, name)
            if not (isinstance(value, int | np.integer) and not isinstance(value, bool) and 0 <= value <= 100):
                raise ValueError(f"{name} must be an integer from 0 to 100 (control steps), got {value!r}")
        for name in DYNAMICS:
            value = getattr(self, name)
            try:
                low, high = (float(v) for v in value)
            except (TypeError, ValueError):
                raise ValueError(f"{name} must be a range (low, high), got {value!r}") from None
            positive = name != "joint_damping_scale"
            if not (np.isfinite([low, high]).all() and low <= high and (low > 0 if positive else low >= 0)):
                floor = "0 < low" if positive else "0 <= low"
                raise ValueError(f"{name} must be a range (low, high) with {floor} <= high, got {value!r}")
            if name == "position_gain_scale" and high * 0.8 > 1:  # the env's gain 0.8: PyBullet takes at most 1
                raise ValueError(f"position_gain_scale must keep the gain <= 1 (high <= 1.25), got {value!r}")
            setattr(self, name, (low, high))

    @classmethod
    def options(cls) -> tuple[str, ...]:
        """The constructor keywords this model takes."""
        return tuple(f.name for f in fields(cls) if f.repr)

    @property
    def randomises_dynamics(self) -> bool:
        return any(getattr(self, name) != nominal for name, nominal in DYNAMICS.items())

    def reset(self, rng: np.random.Generator, n_actions: int) -> dict[str, float]:
        """A new episode: the camera's bias and the dynamics drawn (only those that are not nominal), the pending
        actions cleared to "hold still"; returns the drawn dynamics."""
        if self.target_bias > 0:
            self.bias = rng.normal(0.0, self.target_bias, size=3)
        self.pending = deque(np.zeros(n_actions) for _ in range(self.action_latency))
        self.chosen = deque((np.zeros(n_actions) for _ in range(self.observe_actions)), maxlen=self.observe_actions)
        return {
            name: float(rng.uniform(*getattr(self, name)))
            for name, nominal in DYNAMICS.items()
            if getattr(self, name) != nominal
        }

    def actuate(self, action: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """The action the motors get this step: the one chosen ``action_latency`` steps ago, with actuator noise."""
        if self.observe_actions:
            self.chosen.append(action.copy())
        if self.action_latency:
            self.pending.append(action)
            action = self.pending.popleft()
        if self.actuator_noise > 0:
            action = action + rng.normal(0.0, self.actuator_noise, size=action.shape)
        return action

    def measure_joints(
        self, position: np.ndarray, velocity: np.ndarray, rng: np.random.Generator
    ) -> tuple[np.ndarray, np.ndarray]:
        if self.joint_position_noise > 0:
            position = position + rng.normal(0.0, self.joint_position_noise, size=position.shape)
        if self.joint_velocity_noise > 0:
            velocity = velocity + rng.normal(0.0, self.joint_velocity_noise, size=velocity.shape)
        return position, velocity

    def measure_target(self, target: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        if self.target_bias > 0:
            target = target + self.bias
        if self.target_noise > 0:
            target = target + rng.normal(0.0, self.target_noise, size=3)
        return target

    def observed_actions(self) -> np.ndarray:
        """The last ``observe_actions`` actions chosen, oldest first (zeros before the first)."""
        return np.concatenate(list(self.chosen)) if self.observe_actions else np.zeros(0)


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float | np.integer | np.floating) and not isinstance(value, bool)
