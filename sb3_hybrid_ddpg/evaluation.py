"""What a roboticist reads of a test episode: error in millimetres, time to reach, holding, path, smoothness, limits.

:func:`~sb3_hybrid_ddpg.training.evaluate` keeps each test episode's true states (the env's ``info``: the
end-effector-to-target ``distance``, ``ee_position``, ``joint_position``, ``joint_velocity``) and the actions chosen,
and :func:`summarise` turns the episodes into the figures ``eval.json`` holds; :func:`plot` draws them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np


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
    from .training import wilson_interval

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


def plot(episodes: list[dict[str, Any]], result: dict[str, Any], path: Any, title: str) -> None:
    """The error over time of every test episode (median and 5-95 % band across them, the radius) and the
    final-error distribution in millimetres (median and 95th percentile marked): ``evaluate --plot``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    radius = result["radius_mm"]
    figure, (over_time, finals) = plt.subplots(1, 2, figsize=(10, 3.8))
    longest = max(len(e["distance"]) for e in episodes)
    # An episode that ended early (reached, with end_on_success) keeps its last error to the end of the plot.
    padded = np.array([np.pad(e["distance"], (0, longest - len(e["distance"])), mode="edge") for e in episodes])
    seconds = result["control_period_s"] * np.arange(1, longest + 1)
    low, median, high = 1000 * np.percentile(padded, [5, 50, 95], axis=0)
    over_time.fill_between(seconds, low, high, alpha=0.3, label="5-95 % of episodes")
    over_time.plot(seconds, median, label="median")
    over_time.axhline(radius, color="k", linestyle="--", linewidth=1, label=f"radius {radius:g} mm")
    over_time.set(xlabel="time (s)", ylabel="distance to target (mm)", yscale="log")
    over_time.legend(fontsize=8)
    errors = 1000 * np.array([e["final_error"] for e in episodes])
    finals.hist(errors, bins=min(30, max(5, len(errors) // 3)))
    for value, style, name in [
        (result["final_error_mm_median"], "-", "median"),
        (result["final_error_mm_p95"], ":", "95th percentile"),
        (radius, "--", "radius"),
    ]:
        finals.axvline(value, color="k", linestyle=style, linewidth=1, label=f"{name} {value:.0f} mm")
    finals.set(xlabel="final error (mm)", ylabel="test episodes")
    finals.legend(fontsize=8)
    held = f", held {result['hold_time_s']:g} s in {result['hold_rate']:.0%}" if "hold_rate" in result else ""
    figure.suptitle(f"{title}, {len(episodes)} test episodes: within {radius:g} mm in {result['reach_rate']:.0%}{held}")
    figure.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(figure)
