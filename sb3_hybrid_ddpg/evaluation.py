"""Testing a model: deterministic test episodes (:func:`evaluate`), a GIF of them, and what a roboticist reads of
them: error in millimetres, time to reach, holding, path, smoothness, limits.

:func:`evaluate` keeps each test episode's true states (the env's ``info``: the end-effector-to-target ``distance``,
``ee_position``, ``joint_position``, ``joint_velocity``) and the actions chosen, and :func:`summarise` turns the
episodes into the figures ``eval.json`` holds; :func:`sb3_hybrid_ddpg.plots.plot_test_episodes` draws them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env import VecNormalize

from .config import NORMALIZATION, algorithms, is_number
from .envs.quiet import quiet_output
from .rundir import RunError
from .wrappers import goal_distance


@dataclass
class Trace:
    """One test episode's true states and chosen actions, step by step."""

    distance: list[float] = field(default_factory=list)
    ee: list[np.ndarray] = field(default_factory=list)
    joints: list[np.ndarray] = field(default_factory=list)
    velocities: list[np.ndarray] = field(default_factory=list)
    actions: list[np.ndarray] = field(default_factory=list)

    def add(self, info: dict[str, Any], action: np.ndarray) -> None:
        self.distance.append(float(info["distance"]))
        self.ee.append(np.asarray(info["ee_position"], dtype=float))
        self.joints.append(np.asarray(info["joint_position"], dtype=float))
        self.velocities.append(np.asarray(info["joint_velocity"], dtype=float))
        self.actions.append(np.asarray(action, dtype=float))


@dataclass(frozen=True)
class Arm:
    """What the figures are judged against: the control period, the radius, the URDF's joint limits."""

    control_period: float
    radius: float
    lower: np.ndarray
    upper: np.ndarray
    max_velocity: np.ndarray

    @classmethod
    def of(cls, env: Any, hold_radius: float | None = None) -> Arm | None:
        """The arm of one of this package's reach envs (None for another env: no arm figures)."""
        unwrapped = env.unwrapped
        robot = getattr(unwrapped, "robot", None)
        if robot is None or not hasattr(unwrapped, "control_period"):
            return None
        radius = unwrapped.distance_threshold if hold_radius is None else hold_radius
        return cls(unwrapped.control_period, radius, robot.lower_limits, robot.upper_limits, robot.max_velocities)


def episode_figures(trace: Trace, arm: Arm, start_ee: np.ndarray, hold_time: float | None) -> dict[str, Any]:
    """One episode's figures (see :func:`summarise`)."""
    distance = np.array(trace.distance)
    within = distance < arm.radius
    reached = int(np.argmax(within)) if within.any() else None
    ee = np.array([start_ee, *trace.ee])
    steps = np.linalg.norm(np.diff(ee, axis=0), axis=1)
    until = len(steps) if reached is None else reached + 1  # the path to the first reach, or the whole episode
    travelled = float(steps[:until].sum())
    joints, actions = np.array(trace.joints), np.array(trace.actions)
    figures = {
        "final_error": float(distance[-1]),
        "time_to_reach": None if reached is None else (reached + 1) * arm.control_period,
        "path_efficiency": float(np.linalg.norm(ee[until] - ee[0]) / travelled) if travelled > 0 else None,
        "action_change": float(np.linalg.norm(np.diff(actions, axis=0), axis=1).mean()) if len(actions) > 1 else 0.0,
        "joint_limit_margin": float(np.minimum(joints - arm.lower, arm.upper - joints).min()),
        "peak_velocity_ratio": float((np.abs(np.array(trace.velocities)) / arm.max_velocity).max()),
        "distance": trace.distance,
    }
    if hold_time is not None:  # the farthest the end effector strays over the episode's last hold_time seconds
        window = max(1, round(hold_time / arm.control_period))
        strayed = float(distance[-window:].max()) if len(distance) >= window else None  # too short to have held
        figures.update(hold_distance=strayed, held=strayed is not None and strayed < arm.radius)
    return figures


def summarise(episodes: list[dict[str, Any]], hold_time: float | None, radius: float) -> dict[str, Any]:
    """The episodes' figures: final error in mm (median, 95th percentile), the share that reached the radius and their
    median time to reach in s, the hold rate (within ``radius`` for the last ``hold_time`` s) with a Wilson 95 %
    interval, the median path efficiency (straight line over the end effector's path to the first reach), the mean
    per-step action change (smoothness), the smallest joint-limit margin in rad and the peak joint velocity as a
    share of the URDF's limit."""

    errors = 1000 * np.array([e["final_error"] for e in episodes])
    times = [e["time_to_reach"] for e in episodes if e["time_to_reach"] is not None]
    efficiencies = [e["path_efficiency"] for e in episodes if e["path_efficiency"] is not None]
    result: dict[str, Any] = {
        "radius_mm": 1000 * radius,
        "final_error_mm_median": float(np.median(errors)),
        "final_error_mm_p95": float(np.percentile(errors, 95)),
        "reach_rate": len(times) / len(episodes),
        "time_to_reach_s_median": float(np.median(times)) if times else None,
        "path_efficiency_median": float(np.median(efficiencies)) if efficiencies else None,
        "action_change_mean": float(np.mean([e["action_change"] for e in episodes])),
        "joint_limit_margin_min": float(min(e["joint_limit_margin"] for e in episodes)),
        "peak_velocity_ratio_max": float(max(e["peak_velocity_ratio"] for e in episodes)),
    }
    if hold_time is not None:
        held = sum(e["held"] for e in episodes)
        low, high = wilson_interval(held, len(episodes))
        result.update(hold_time_s=hold_time, hold_rate=held / len(episodes), hold_ci_low=low, hold_ci_high=high)
    return result


def act(model: Any, observation: Any) -> np.ndarray:
    """``model``'s deterministic action, the observation normalised first where it trained on ``VecNormalize``'s
    (:meth:`~stable_baselines3.common.base_class.BaseAlgorithm.get_vec_normalize_env`)."""
    normalizer = model.get_vec_normalize_env() if hasattr(model, "get_vec_normalize_env") else None
    if normalizer is not None:
        observation = normalizer.normalize_obs(observation)
    return model.predict(observation, deterministic=True)[0]


def load_model(model_path: str | Path, algo: str, env: Any, backend: str = "sb3") -> Any:
    """A saved model on ``env`` (SB3 checks the spaces; a HER model needs an env to load), with the observation
    statistics of ``vecnormalize.pkl`` beside it where the run normalised (frozen: testing does not update them)."""
    model_path = Path(model_path)
    statistics = model_path.with_name(NORMALIZATION)
    if statistics.is_file():
        env = VecNormalize.load(str(statistics), env)
        env.training, env.norm_reward = False, False
    try:
        return algorithms(backend)[algo].load(model_path, env=env, device="cpu")
    except Exception as error:
        raise RunError(f"cannot load {model_path} as an {backend} {algo.upper()} model: {error}") from error


def evaluate(
    model: Any,
    env_id: str = "KukaReach-v0",
    n_episodes: int = 100,
    seed: int = 10_000,
    env_kwargs: dict[str, Any] | None = None,
    batch: int = 8,
    hold_time: float | None = None,
    hold_radius: float | None = None,
    keep_episodes: bool = False,
) -> dict[str, Any]:
    """Deterministic test episodes (the paper's "test rounds") on the native env.

    Episode ``i`` starts from ``reset(seed=seed + i)``; up to ``batch`` episodes run side by side so that
    the policy is queried once per step for all of them.

    :param model: anything with SB3's ``predict(observation, deterministic=True)`` (a model that trained on
        normalised observations gets them normalised: :func:`act`)
    :param hold_time: also report whether each episode ends with the end effector within ``hold_radius`` for this
        many seconds (meaningful on an env that runs on after the target is reached: ``end_on_success=False``)
    :param hold_radius: the radius of ``hold_time`` and of the time to reach, in metres (default: the env's
        success radius)
    :param keep_episodes: also return each episode's arm figures, in episode order, under ``"per_episode"``
        (``hold_distance``: the farthest the end effector strayed over the last ``hold_time``; ``distance``: the true
        distance to the target after each step, in metres)
    :return: mean and std of the native return and the mean episode length; where the env reports them, the
        success rate with a Wilson 95 % interval (``info["is_success"]``) and the mean final distance
        (``info["distance"]`` or the goals of a ``Dict`` observation); on this package's reach envs, the control
        period in s and the figures of :func:`sb3_hybrid_ddpg.evaluation.summarise` (error in mm, time to reach, hold
        rate, path, smoothness, limits)
    """
    if not (isinstance(n_episodes, int) and n_episodes >= 1):
        raise ValueError(f"n_episodes must be an integer >= 1, got {n_episodes!r}")
    for name, value in (("hold_time", hold_time), ("hold_radius", hold_radius)):
        if value is not None and not (is_number(value, 0, float("inf"), low_open=True) and math.isfinite(value)):
            raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    with quiet_output(stderr=False):
        envs = [gym.make(env_id, **(env_kwargs or {})) for _ in range(max(1, min(batch, n_episodes)))]
    arm = Arm.of(envs[0], hold_radius)
    traces: dict[int, tuple[Trace, np.ndarray]] = {}
    figures: list[dict[str, Any]] = []
    successes: list[bool] = []
    returns, lengths, distances = [], [], []
    # slot -> (episode index, observation, length so far, return so far); episodes go to slots as they free up.
    slots: dict[int, tuple[int, Any, int, float]] = {}
    next_episode = 0
    try:
        while slots or next_episode < n_episodes:
            for slot, env in enumerate(envs):
                if slot not in slots and next_episode < n_episodes:
                    first, start = env.reset(seed=seed + next_episode)
                    slots[slot] = (next_episode, first, 0, 0.0)
                    if arm is not None:
                        traces[slot] = (Trace(), np.asarray(start["ee_position"], dtype=float))
                    next_episode += 1
            order = sorted(slots)
            actions = act(model, _stack([slots[slot][1] for slot in order]))
            for slot, action in zip(order, actions, strict=True):
                episode, _, length, total = slots[slot]
                obs, reward, terminated, truncated, info = envs[slot].step(action)
                slots[slot] = (episode, obs, length + 1, total + float(reward))
                if arm is not None:
                    traces[slot][0].add(info, action)
                if terminated or truncated:
                    del slots[slot]
                    if arm is not None:
                        trace, start_ee = traces.pop(slot)
                        figures.append({"episode": episode, **episode_figures(trace, arm, start_ee, hold_time)})
                    returns.append(total + float(reward))
                    lengths.append(length + 1)
                    if "is_success" in info:
                        successes.append(bool(info["is_success"]))
                    distance = _final_distance(obs, info)
                    if distance is not None:
                        distances.append(distance)
    finally:  # an interrupt too: no env left for the interpreter's exit to tear down
        for env in envs:
            env.close()
    result: dict[str, Any] = {
        "episodes": n_episodes,
        "mean_return": float(np.mean(returns)),
        "std_return": float(np.std(returns)),
        "mean_episode_length": float(np.mean(lengths)),
    }
    if len(successes) == n_episodes:
        low, high = wilson_interval(int(np.sum(successes)), n_episodes)
        result.update(success_rate=float(np.mean(successes)), success_ci_low=low, success_ci_high=high)
    if len(distances) == n_episodes:
        result["mean_final_distance"] = float(np.mean(distances))
    if arm is not None:
        result.update(control_period_s=arm.control_period, **summarise(figures, hold_time, arm.radius))
        if keep_episodes:
            result["per_episode"] = sorted(figures, key=lambda e: e["episode"])
    elif hold_time is not None:
        raise ValueError(f"hold_time needs one of this package's reach envs (their true state), not {env_id}")
    return result


def _final_distance(obs: Any, info: dict[str, Any]) -> float | None:
    if "distance" in info:
        return float(info["distance"])
    if isinstance(obs, dict) and "achieved_goal" in obs and "desired_goal" in obs:
        return float(goal_distance(obs["achieved_goal"], obs["desired_goal"]))
    return None


def _stack(observations: list[Any]) -> Any:
    """A batch of observations, flat or ``Dict``, as ``model.predict`` takes it."""
    if isinstance(observations[0], dict):
        return {key: np.stack([o[key] for o in observations]) for key in observations[0]}
    return np.stack(observations)


def wilson_interval(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion."""
    if n == 0:
        return 0.0, 1.0
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)
