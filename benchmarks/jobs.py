"""The one job builder of the training studies (run.py runs them, grid.py trains them): a task, a method, a seed and
the study's protocol give the run's algorithm, its whole rl-zoo3 entry, its env and reward keywords and its tests.

KukaReach-v0 is the ablation's task (the paper's Table 1): its methods train on the package's shipped YAML entries
(its HER methods on the goal form KukaReachGoal-v0, its older method names as aliases) under one of :data:`PRESETS`;
every other task is ``tasks.TASKS``' (its entry, budget and tests). A method is ``tasks.split_method``'s: a registry
name with optional ``:key=value,...`` overrides, routed by key to the buffer, the env, the hybrid reward, the run's
budget, the backend or the algorithm.
"""

from __future__ import annotations

import copy
import importlib
from pathlib import Path
from typing import Any

import yaml
from tasks import (
    GOAL_HYPERPARAMS,
    METHODS,
    REWARD_KEYS,
    REWARD_PROBES,
    SAFE,
    SMOKE,
    TASKS,
    VARIANTS,
    buffer_overrides,
    file_stem,
    refuse_reward_keys,
    split_method,
)

from sb3_hybrid_ddpg.config import load_hyperparams, reward_kwargs_of, zoo_dict
from sb3_hybrid_ddpg.envs.realism import PRESETS as ARM_PRESETS
from sb3_hybrid_ddpg.envs.realism import ArmModel

KUKA = "KukaReach-v0"
#: The ablation's names for the registry's methods, kept since stored records and commands use them: the 2 x 2
#: ablation and the hover-trap-free reward, DDPG + HER and its episode-ranked buffer.
ALIASES = {
    "original": "ddpg",
    "hybrid": "ddpg_hybrid",
    "ranked": "ddpg_ranked",
    "paper": "ddpg_paper",
    "potential": "ddpg_potential",
    "hybrid_potential": "ddpg_hybrid_potential",
    "her": "ddpg_her",
    "her_ranked": "ddpg_her_ranked",
}
#: KukaReach-v0's methods: every registry method but the HER-safe and reward-probe ones, and the aliases.
KUKA_METHODS = {n: s for n, s in METHODS.items() if n not in SAFE | set(REWARD_PROBES)}
KUKA_METHODS |= {alias: METHODS[name] for alias, name in ALIASES.items()}
#: Overrides that go to the env (``original:reward_type=sparse``: the sparse baseline;
#: ``ranked:end_on_success=false,arm_preset=randomized``: reach and hold under the sensor model's preset;
#: ``ranked:control_mode=ee,max_ee_step=0.01``: Cartesian control; ``her:robot=xarm6``: another arm).
ENV_KEYS = {"reward_type", "end_on_success", "arm_preset", "control_mode", "max_ee_step", "max_joint_step", "robot"}
ENV_KEYS |= set(ArmModel.options())
#: The env keys that shape the policy's spaces and what its action means: kept in every test env of the method.
POLICY_ENV_KEYS = ("control_mode", "max_ee_step", "max_joint_step", "robot")
_TEST = {"test_max_steps": 200, "checkpoint_episodes": 1000}
#: KukaReach-v0's protocols: ``quick`` (a smoke run, minutes), ``default`` (~2.3 h for the ablation on 2 cores),
#: ``full`` (the paper's 5,000 training episodes).
PRESETS: dict[str, dict[str, Any]] = {
    "quick": {
        **_TEST,
        "timesteps": 1500,
        "eval_every": 500,
        "eval_episodes": 5,
        "checkpoints": [500, 1000, 1500],
        "checkpoint_episodes": 20,
        "seeds": [0, 1],
    },
    "default": {
        **_TEST,
        "timesteps": 15000,
        "eval_every": 2500,
        "eval_episodes": 50,
        "checkpoints": [5000, 10000, 15000],
        "seeds": [0, 1, 2, 3, 4],
    },
    "full": {
        **_TEST,
        "timesteps": 200000,
        "episodes": 5000,
        "eval_every": 5000,
        "eval_episodes": 100,
        "checkpoints": [25000, 50000, 100000],
        "seeds": [0, 1, 2, 3, 4],
    },
}
#: The protocol flags a study may change (``benchmarks/run.py``); the rest is the preset's or ``tasks.TASKS``'.
PROTOCOL = ("timesteps", "eval_every", "eval_episodes", "checkpoint_episodes")


def registry(task: str) -> dict[str, tuple[str, str, bool]]:
    """The methods a study of ``task`` may name: method -> (algo, variant, HER)."""
    return KUKA_METHODS if task == KUKA else METHODS


def protocol(task: str, preset: str = "default", **changes: Any) -> dict[str, Any]:
    """A study's budget and tests on ``task``: KukaReach-v0's ``preset`` (its three checkpoints a quarter, half and
    all of a changed ``timesteps``), or the task's own (one final test; ``preset="smoke"``: a few hundred steps), with
    ``changes`` (:data:`PROTOCOL`, ``seeds``)."""
    if task == KUKA:
        config = copy.deepcopy(PRESETS[preset])
        if steps := changes.get("timesteps"):
            config["checkpoints"] = [steps // 4, steps // 2, steps]
    else:
        spec = TASKS[task]
        config = {k: spec[k] for k in ("timesteps", "eval_every", "eval_episodes")}
        config.update(checkpoint_episodes=spec["final_episodes"], test_max_steps=None)
        if preset == "smoke":
            config.update({k: v for k, v in SMOKE.items() if k in config}, checkpoint_episodes=SMOKE["final_episodes"])
    return {**config, **changes}


def entry(task: str, algo: str, env_id: str) -> dict[str, Any]:
    """The run's rl-zoo3 entry: the package's shipped one on KukaReach-v0, ours on the goal-conditioned tasks,
    rl-zoo3's installed one (read as it ships) elsewhere."""
    if task == KUKA:
        return load_hyperparams(algo, env_id)
    if TASKS[task]["goal"]:
        return copy.deepcopy({**GOAL_HYPERPARAMS, **TASKS[task].get("hyperparams", {})})
    zoo = Path(importlib.import_module("rl_zoo3").__file__).parent / "hyperparams" / f"{algo}.yml"  # type: ignore[arg-type]
    found = dict(yaml.safe_load(zoo.read_text())[task])
    found["policy_kwargs"] = zoo_dict(found.get("policy_kwargs"))
    return found


def job(task: str, method: str, seed: int, config: dict[str, Any] | None = None, smoke: bool = False) -> dict[str, Any]:
    """The grid job (``grid.train_curve``) of one method and seed on ``task`` under ``config`` (default: the task's
    :func:`protocol`); ``smoke``: the task's smoke protocol, learning starting and episodes ending early enough for
    its few hundred steps (KukaReach-v0's is its ``quick`` preset)."""
    if config is None:
        config = protocol(task, "smoke" if smoke and task != KUKA else "quick" if smoke else "default")
    name, overrides = split_method(method)
    if name not in registry(task):
        raise ValueError(
            f"method must be one of {sorted(registry(task))}, optionally with :key=value,...; got {method!r}"
        )
    algo, variant, her = registry(task)[name]
    spec = TASKS.get(task, {})
    env_id = ("KukaReachGoal-v0" if her else KUKA) if task == KUKA else spec.get("env_id", task)
    hp = entry(task, algo, env_id)
    buffer_kwargs = buffer_overrides(variant, her, overrides)
    # The package's envs' keys (end_on_success is then the env's, not the hybrid reward's key of that name).
    env_keys = ENV_KEYS if env_id.startswith("KukaReach") else set()
    env_overrides = {k: overrides.pop(k) for k in list(overrides) if k in env_keys}
    refuse_reward_keys(method, variant, overrides)
    # gamma is the algorithm's; the potential shaping discounts with it (sb3_hybrid_ddpg.runs).
    reward_overrides = {k: overrides.pop(k) for k in list(overrides) if k in REWARD_KEYS - {"gamma"}}
    if extra := {**({"terminate_on_success": True} if name in SAFE else {}), **buffer_kwargs}:
        hp["replay_buffer_kwargs"] = {**zoo_dict(hp.get("replay_buffer_kwargs")), **extra}
    run = {k: overrides.pop(k) for k in ("timesteps", "backend") if k in overrides}  # this method's own budget
    hp.update(overrides)
    env_kwargs = {**(hp.get("env_kwargs") or {}), **spec.get("env_kwargs", {}), **env_overrides}
    config = {**config, **({"timesteps": run["timesteps"]} if "timesteps" in run else {})}
    if smoke and task != KUKA:
        hp["learning_starts"] = SMOKE["learning_starts"]
        if "max_episode_steps" in env_kwargs:  # an episode ends before learning starts, as SB3's HER needs
            env_kwargs["max_episode_steps"] = min(env_kwargs["max_episode_steps"], SMOKE["learning_starts"] // 2)
    if task != KUKA:
        config["checkpoints"] = [config["timesteps"]]
    hybrid = VARIANTS[variant]["zone_shaping"] is not None
    reward_kwargs = {**REWARD_PROBES.get(name, {}), **reward_kwargs_of(hp), **reward_overrides} if hybrid else {}
    return {
        "name": f"{'' if task == KUKA else task + '/'}{file_stem(method)}_seed{seed}",
        # KukaReach-v0's records name no task (the study's folder is its task); its HER is its entry's buffer.
        **({} if task == KUKA else {"task": task}),
        "method": method,
        "algo": algo,
        "variant": variant,
        **({} if task == KUKA else {"her": her}),
        "env_id": env_id,
        **({} if task == KUKA else {"gym_packages": spec["packages"]}),
        "seed": seed,
        "hyperparams": hp,
        "env_kwargs": env_kwargs,
        # The task's test env (a success radius), observed as the policy trained (the pending actions of
        # observe_actions, the control mode and the arm: observation_kwargs).
        "test_env_kwargs": {
            **{k: v for k, v in spec.get("env_kwargs", {}).items() if k != "max_episode_steps"},
            **observation_kwargs(env_kwargs),
        },
        "reward_kwargs": reward_kwargs,
        "config": config,
        **({"backend": run["backend"]} if run.get("backend", "sb3") != "sb3" else {}),
    }


def observation_kwargs(env_kwargs: dict[str, Any]) -> dict[str, Any]:
    """The env keywords that shape what the policy observes and what its action means (``observe_actions``, itself or
    from ``arm_preset``; :data:`POLICY_ENV_KEYS`)."""
    preset = ARM_PRESETS.get(env_kwargs.get("arm_preset") or "", {})
    observe = env_kwargs.get("observe_actions", preset.get("observe_actions", 0))
    return {
        **({"observe_actions": observe} if observe else {}),
        **{k: env_kwargs[k] for k in POLICY_ENV_KEYS if k in env_kwargs},
    }
