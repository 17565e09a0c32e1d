"""The hybrid reward of Dong et al. (2023), §3.1, eq. 6-11, as a Gymnasium wrapper."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from .presets import PRESETS

ZONE_SHAPINGS = ("paper", "potential")
TERM_NAMES = ("distance", "sparse", "direction", "zone", "action")
_GOAL_KEYS = ("achieved_goal", "desired_goal")


def goal_distance(achieved_goal: np.ndarray, desired_goal: np.ndarray) -> np.ndarray:
    """Euclidean distance over the last axis (paper eq. 6), in float64."""
    difference = np.asarray(achieved_goal) - np.asarray(desired_goal)
    return np.sqrt(np.sum(np.square(difference), axis=-1)).astype(np.float64)


class HybridRewardWrapper(gym.Wrapper):
    """Replace the reward by the paper's hybrid reward r = r1 + r2 + r3 + r4 (eq. 11).

    - r1 = ``distance_scale`` (exp(-``distance_decay`` d) - 1), d the end-effector-to-target distance
      after the step (eq. 7, paper constants 2 and 0.99);
    - r2 = ``sparse_reward`` (R_sparse) on a step where the target is reached, else 0 (eq. 8);
    - r3 = +``direction_reward`` (R_direction) if d shrank this step by more than
      ``direction_tolerance``, -R_direction if it grew by more, else 0 (eq. 9);
    - r4 (eq. 10) = ``zone1_reward`` (R_zone1) for ``zone2_radius`` < d <= ``zone1_radius``,
      ``zone2_reward`` (R_zone2) for 0 < d <= ``zone2_radius``, else 0.

    With ``zone_shaping="paper"`` (the paper's eq. 10) r4 is paid on every step spent in a zone. When success ends the
    episode, that makes hovering in the outer zone worth about R_zone1 / (1 - gamma) against about
    R_sparse + R_zone2 for finishing: for gamma above about 0.975 the literal reward prefers not to
    finish (the hover trap, ``docs/reward.md``). ``zone_shaping="potential"`` pays instead
    F = gamma Phi(d') - Phi(d) with Phi = the zone bonus and Phi = 0 after termination
    (Ng, Harada & Russell 1999), which keeps the zones' pull but leaves the optimal policy unchanged;
    it is the default: the tuned constants (``preset="kuka-tuned"``) were tuned with it, and with the paper's
    constants neither shaping learned well on held-out seeds (``docs/tuning_study.md``).

    The distance comes from the wrapped env's ``info["distance"]`` when the env declares it in
    ``metadata["info_keys"]``, else from the ``achieved_goal`` / ``desired_goal`` entries of a ``Dict``
    observation. Success is ``info["is_success"]`` on a step and d < ``success_threshold`` in
    :meth:`compute_reward`, which HER calls with relabelled goals.

    Beyond the paper, ``action_cost`` > 0 adds r5 = -``action_cost`` mean(a²), the squared action averaged over its
    dimensions: a reward-side form of the action penalty OpenAI's HER implementation puts on its actor
    (``action_l2``), against actors that sit at the action bound under a dense reward (``docs/reward.md``). 0 (the
    default) leaves the paper's reward.

    ``info["reward_terms"]`` holds the terms of each step;
    :class:`~sb3_hybrid_ddpg.callbacks.RewardTermsCallback` logs their episode sums.

    :param env: the env to wrap
    :param sparse_reward: R_sparse, paid on success (paper: 30)
    :param direction_reward: R_direction, the size of the direction term (paper: 0.003)
    :param zone1_reward: R_zone1, paid in the outer zone (paper: 1)
    :param zone2_reward: R_zone2, paid in the inner zone (paper: 5)
    :param zone1_radius: outer radius of zone 1 in metres (paper: 0.1)
    :param zone2_radius: outer radius of zone 2 in metres (paper: 0.05)
    :param distance_scale: the 2 of eq. 7
    :param distance_decay: the 0.99 of eq. 7, per metre
    :param direction_tolerance: a change of d smaller than this (metres) counts as unchanged
    :param zone_shaping: ``"potential"`` (hover-trap free, default) or ``"paper"`` (eq. 10 on every step)
    :param gamma: discount of the potential-based shaping (default 0.98); use the algorithm's gamma
    :param use_distance: include r1
    :param use_sparse: include r2
    :param use_direction: include r3
    :param use_zone: include r4
    :param success_threshold: success radius for :meth:`compute_reward`; by default the wrapped
        env's ``distance_threshold`` (``unwrapped`` or ``unwrapped.task``, as in panda-gym)
    :param preset: the named constants (:data:`PRESETS`) that fill the keywords left at ``None``: ``"paper"``
        (default) or ``"kuka-tuned"``
    :param action_cost: the weight of r5, the squared-action cost (0: off, the paper's reward)
    :param end_on_success: end the episode (``terminated``) on a successful step, as ``KukaReach-v0``, panda-gym
        and the paper's env do, on an env that goes on after success (FetchReach): its success bonus is then paid
        once per episode, not on every step spent at the goal
    """

    def __init__(
        self,
        env: gym.Env,
        sparse_reward: float | None = None,
        direction_reward: float | None = None,
        zone1_reward: float | None = None,
        zone2_reward: float | None = None,
        zone1_radius: float | None = None,
        zone2_radius: float | None = None,
        distance_scale: float = 2.0,
        distance_decay: float = 0.99,
        direction_tolerance: float = 1e-6,
        zone_shaping: str = "potential",
        gamma: float | None = None,
        use_distance: bool = True,
        use_sparse: bool = True,
        use_direction: bool = True,
        use_zone: bool = True,
        success_threshold: float | None = None,
        preset: str = "paper",
        action_cost: float = 0.0,
        end_on_success: bool = False,
    ) -> None:
        super().__init__(env)
        if preset not in PRESETS:
            raise ValueError(f"preset must be one of {sorted(PRESETS)}, got {preset!r}")
        given = {
            "sparse_reward": sparse_reward,
            "direction_reward": direction_reward,
            "zone1_reward": zone1_reward,
            "zone2_reward": zone2_reward,
            "zone1_radius": zone1_radius,
            "zone2_radius": zone2_radius,
            "gamma": gamma,
        }
        constants = {**PRESETS[preset], **{k: v for k, v in given.items() if v is not None}}
        numbers = {
            **constants,
            "distance_scale": distance_scale,
            "distance_decay": distance_decay,
            "direction_tolerance": direction_tolerance,
            "action_cost": action_cost,
            **({} if success_threshold is None else {"success_threshold": success_threshold}),
        }
        for name, value in numbers.items():  # NaN passes every comparison below, and inf makes the reward inf
            if not (isinstance(value, (int, float, np.floating, np.integer)) and not isinstance(value, bool)):
                raise TypeError(f"{name} must be a number, got {value!r} ({type(value).__name__})")
            if not np.isfinite(value):
                raise ValueError(f"{name} must be a finite number, got {value!r}")
        gamma = constants["gamma"]
        zone1_radius, zone2_radius = constants["zone1_radius"], constants["zone2_radius"]
        if zone_shaping not in ZONE_SHAPINGS:
            raise ValueError(f"zone_shaping must be one of {ZONE_SHAPINGS}, got {zone_shaping!r}")
        if not 0 < zone2_radius < zone1_radius:
            raise ValueError(
                "need 0 < zone2_radius < zone1_radius, "
                f"got zone2_radius={zone2_radius!r}, zone1_radius={zone1_radius!r}"
            )
        if not 0 <= gamma <= 1:
            raise ValueError(f"gamma must be in [0, 1], got {gamma!r}")
        if not action_cost >= 0:
            raise ValueError(f"action_cost must be >= 0, got {action_cost!r}")
        if not direction_tolerance >= 0:
            raise ValueError(f"direction_tolerance must be >= 0, got {direction_tolerance!r}")
        obs_space = env.observation_space
        self._goal_conditioned = isinstance(obs_space, spaces.Dict) and all(k in obs_space.spaces for k in _GOAL_KEYS)
        self._distance_in_info = "distance" in env.metadata.get("info_keys", ())
        if not (self._goal_conditioned or self._distance_in_info):
            raise TypeError(
                "HybridRewardWrapper needs the end-effector-to-target distance: wrap an env whose "
                "metadata['info_keys'] "
                "lists 'distance' (reported in info['distance']), or one with a Dict observation holding "
                f"'achieved_goal' and 'desired_goal'; got observation space {obs_space}"
            )
        if success_threshold is None:
            unwrapped = env.unwrapped
            success_threshold = getattr(
                unwrapped, "distance_threshold", getattr(getattr(unwrapped, "task", None), "distance_threshold", None)
            )
        if success_threshold is None and self._goal_conditioned:
            raise TypeError("success_threshold is needed: the wrapped env has no distance_threshold attribute")
        self.sparse_reward = float(constants["sparse_reward"])
        self.direction_reward = float(constants["direction_reward"])
        self.zone1_reward = float(constants["zone1_reward"])
        self.zone2_reward = float(constants["zone2_reward"])
        self.zone1_radius = float(zone1_radius)
        self.zone2_radius = float(zone2_radius)
        self.preset = preset
        self.distance_scale = distance_scale
        self.distance_decay = distance_decay
        self.direction_tolerance = direction_tolerance
        self.zone_shaping = zone_shaping
        self.gamma = float(gamma)
        self.enabled = {"distance": use_distance, "sparse": use_sparse, "direction": use_direction, "zone": use_zone}
        self.success_threshold = success_threshold
        self.action_cost = float(action_cost)
        self.end_on_success = end_on_success
        self._previous_distance = 0.0
        self._previous_achieved_goal: np.ndarray | None = None

    def constants(self) -> dict[str, Any]:
        """The keyword arguments that rebuild this reward: ``HybridRewardWrapper(env, **wrapper.constants())``."""
        names = ["sparse_reward", "direction_reward", "zone1_reward", "zone2_reward", "zone1_radius", "zone2_radius"]
        names += ["distance_scale", "distance_decay", "direction_tolerance", "zone_shaping", "gamma"]
        names += ["success_threshold", "action_cost", "end_on_success"]
        return {
            **{name: getattr(self, name) for name in names},
            **{f"use_{term}": enabled for term, enabled in self.enabled.items()},
        }

    def reward_terms(
        self,
        distance: np.ndarray,
        previous_distance: np.ndarray,
        success: np.ndarray,
        terminated: np.ndarray,
        action: np.ndarray | None = None,
    ) -> dict[str, np.ndarray]:
        """The terms, vectorised (``action``: the step's action, last axis its dimensions, for r5); a switched-off
        term is 0."""
        r1 = self.distance_scale * (np.exp(-self.distance_decay * distance) - 1.0)
        r2 = np.where(success, self.sparse_reward, 0.0)
        change = distance - previous_distance
        r3 = self.direction_reward * (
            (change < -self.direction_tolerance).astype(np.float64) - (change > self.direction_tolerance)
        )
        if self.zone_shaping == "paper":
            r4 = self.zone_potential(distance)
        else:
            next_potential = np.where(terminated, 0.0, self.zone_potential(distance))
            r4 = self.gamma * next_potential - self.zone_potential(previous_distance)
        r5 = np.zeros_like(r1)
        if self.action_cost and action is not None:
            r5 = -self.action_cost * np.mean(np.square(np.asarray(action, dtype=np.float64)), axis=-1)
        terms = {"distance": r1, "sparse": r2, "direction": r3, "zone": r4, "action": r5}
        return {
            # r5 has no use_ switch: action_cost=0 is off.
            name: (term if self.enabled.get(name, True) else np.zeros_like(term))
            for name, term in terms.items()
        }

    def zone_potential(self, distance: np.ndarray) -> np.ndarray:
        """Eq. 10: R_zone2 for 0 < d <= zone2_radius, R_zone1 up to zone1_radius, else 0."""
        inner = (distance > 0) & (distance <= self.zone2_radius)
        outer = (distance > self.zone2_radius) & (distance <= self.zone1_radius)
        return np.where(inner, self.zone2_reward, np.where(outer, self.zone1_reward, 0.0))

    def _distance(self, obs: Any, info: dict[str, Any]) -> float:
        if self._distance_in_info and "distance" in info:
            return float(info["distance"])
        return float(goal_distance(obs["achieved_goal"], obs["desired_goal"]))

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict]:
        obs, info = self.env.reset(seed=seed, options=options)
        self._previous_distance = self._distance(obs, info)
        if self._goal_conditioned:
            self._previous_achieved_goal = np.array(obs["achieved_goal"])
        return obs, info

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        obs, _, terminated, truncated, info = self.env.step(action)
        distance = self._distance(obs, info)
        success = bool(info.get("is_success", distance < (self.success_threshold or 0.0)))
        terminated = bool(terminated or (self.end_on_success and success))
        terms = self.reward_terms(
            np.asarray(distance),
            np.asarray(self._previous_distance),
            np.asarray(success),
            np.asarray(terminated),
            np.asarray(action) if self.action_cost else None,
        )
        info["reward_terms"] = {name: float(term) for name, term in terms.items()}
        # What compute_reward needs to redo this step's reward for a relabelled goal.
        info["terminated"] = bool(terminated)
        if self.action_cost:  # only then: HER's copy_info_dict stores every info
            info["action"] = np.array(action, dtype=np.float64)
        if self._goal_conditioned:
            info["previous_achieved_goal"] = self._previous_achieved_goal
            self._previous_achieved_goal = np.array(obs["achieved_goal"])
        self._previous_distance = distance
        return obs, float(sum(terms.values())), terminated, truncated, info

    @property
    def compute_reward(self) -> Callable[[np.ndarray, np.ndarray, Any], np.ndarray]:
        """``compute_reward(achieved_goal, desired_goal, info)``, only on goal-conditioned envs.

        Equals the step reward; under goal relabelling every term refers to the given goal. It needs
        the step's ``info`` (with HER: ``HerReplayBuffer(copy_info_dict=True)``).
        """
        # A property, so that hasattr() is False on a flat env and SB3's check_env does not treat it as a goal env.
        if not self._goal_conditioned:
            raise AttributeError("compute_reward needs a goal-conditioned env (Dict observation with goals)")
        return self._compute_reward

    def _compute_reward(self, achieved_goal: np.ndarray, desired_goal: np.ndarray, info: Any) -> np.ndarray:
        infos: Sequence[dict[str, Any]] = [info] if isinstance(info, dict) else list(np.asarray(info).reshape(-1))
        if not all("previous_achieved_goal" in i for i in infos):
            raise ValueError(
                "compute_reward needs the info dicts of the steps (key 'previous_achieved_goal'); with HER, "
                "use replay_buffer_kwargs=dict(copy_info_dict=True)"
            )
        previous = np.stack([i["previous_achieved_goal"] for i in infos]).reshape(np.shape(achieved_goal))
        terminated = np.array([i["terminated"] for i in infos]).reshape(np.shape(achieved_goal)[:-1])
        distance = goal_distance(achieved_goal, desired_goal)
        # The action does not depend on the goal: r5 is the same for a relabelled step.
        action = None
        if self.action_cost:
            if not all("action" in i for i in infos):
                raise ValueError("compute_reward with action_cost needs the steps' info['action'], which step() writes")
            action = np.stack([i["action"] for i in infos]).reshape((*np.shape(achieved_goal)[:-1], -1))
        terms = self.reward_terms(
            distance, goal_distance(previous, desired_goal), distance < self.success_threshold, terminated, action
        )
        return np.asarray(sum(terms.values()))
