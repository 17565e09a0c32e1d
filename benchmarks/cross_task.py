"""The paper's parts on public envs nobody here wrote, over seeds, through Ray (grid.py), resumable.

    python benchmarks/cross_task.py                        # every task, method and seed below (~2.5 h on 2 cores)
    python benchmarks/cross_task.py --tasks PandaReach-v3 --seeds 0 1 2
    python benchmarks/cross_task.py --address auto         # the same grid over a running Ray cluster
    python benchmarks/cross_task.py --report               # docs/generalization.md from the saved results

Tasks: panda-gym's PandaReach-v3 (sparse, goal-conditioned) and PandaReachDense-v3, gymnasium-robotics'
FetchReach-v4 (MuJoCo) and Gymnasium's Pendulum-v1. Methods: DDPG and TD3, each with SB3's buffer and with
``RewardRankedReplayBuffer``; on the goal-conditioned tasks also HER, and the hybrid reward with the paper's and
the potential shaping, with and without HER (DDPG only: the paper's algorithm). Each run is tested every
``eval_every`` steps and, at the end, on ``final_episodes`` test episodes. Results land in
``results/cross_task/<task>/<method>_seed<seed>.json``; the report computes IQM and bootstrap intervals.
"""

from __future__ import annotations

import argparse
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
    SEEDS,
    SMOKE,
    TASKS,
    VARIANTS,
    buffer_overrides,
    file_stem,
    methods_of,
    refuse_reward_keys,
    refuse_unknown,
    split_method,
)

import grid
from common import RESULTS

DOCS = Path(__file__).resolve().parents[1] / "docs"


def hyperparams(task: str, algo: str) -> dict[str, Any]:
    """rl-zoo3's entry for the task where it has one (its installed YAML, read as it ships), else ours."""
    from sb3_hybrid_ddpg.config import zoo_dict

    if TASKS[task]["goal"]:
        return copy.deepcopy({**GOAL_HYPERPARAMS, **TASKS[task].get("hyperparams", {})})
    zoo = Path(importlib.import_module("rl_zoo3").__file__).parent / "hyperparams" / f"{algo}.yml"  # type: ignore[arg-type]
    entry = dict(yaml.safe_load(zoo.read_text())[task])
    entry["policy_kwargs"] = zoo_dict(entry.get("policy_kwargs"))
    return entry


def job(
    task: str, method: str, seed: int, smoke: bool = False, protocol: dict[str, int] | None = None
) -> dict[str, Any]:
    """The grid job of one method (``tasks.split_method``: with ``:key=value`` overrides) and seed on ``task``, under
    the task's protocol with ``protocol``'s changes (``timesteps``, ``eval_every``, ``eval_episodes``,
    ``checkpoint_episodes``: the final test)."""
    name, overrides = split_method(method)
    algo, variant, her = METHODS[name]
    spec = TASKS[task]
    hp = hyperparams(task, algo)
    buffer_kwargs = buffer_overrides(variant, her, overrides)
    refuse_reward_keys(method, variant, overrides)
    reward_overrides = {k: overrides.pop(k) for k in list(overrides) if k in REWARD_KEYS - {"gamma"}}
    if extra := {**({"terminate_on_success": True} if name in SAFE else {}), **buffer_kwargs}:
        hp["replay_buffer_kwargs"] = {**hp.get("replay_buffer_kwargs", {}), **extra}
    config = {k: spec[k] for k in ("timesteps", "eval_every", "eval_episodes")}
    config.update(checkpoint_episodes=spec["final_episodes"], test_max_steps=None)
    config.update(protocol or {})
    if "timesteps" in overrides:  # this method's own budget
        config["timesteps"] = overrides.pop("timesteps")
    backend = overrides.pop("backend", "sb3")  # :backend=sbx trains SBX's class of the algorithm (issue #43)
    hp.update(overrides)
    env_kwargs = dict(spec.get("env_kwargs", {}))
    if smoke:
        hp["learning_starts"] = SMOKE["learning_starts"]
        config.update({k: v for k, v in SMOKE.items() if k in config}, checkpoint_episodes=SMOKE["final_episodes"])
        if "max_episode_steps" in env_kwargs:  # an episode ends before learning starts, as SB3's HER needs
            env_kwargs["max_episode_steps"] = min(env_kwargs["max_episode_steps"], SMOKE["learning_starts"] // 2)
    config["checkpoints"] = [config["timesteps"]]
    return {
        "name": f"{task}/{file_stem(method)}_seed{seed}",
        "task": task,
        "method": method,
        "algo": algo,
        "variant": variant,
        "her": her,
        "env_id": spec.get("env_id", task),
        "gym_packages": spec["packages"],
        "seed": seed,
        "hyperparams": hp,
        "env_kwargs": env_kwargs,
        "test_env_kwargs": {k: v for k, v in spec.get("env_kwargs", {}).items() if k != "max_episode_steps"},
        # The potential shaping's discount is the algorithm's.
        "reward_kwargs": {
            **REWARD_PROBES.get(name, {}),
            **reward_overrides,
            **({"gamma": hp["gamma"]} if VARIANTS[variant]["zone_shaping"] == "potential" else {}),
        },
        "config": config,
        **({"backend": backend} if backend != "sb3" else {}),
    }


#: The protocol flags a study may change (``benchmarks/run.py``); the rest of a task's protocol is tasks.TASKS'.
PROTOCOL = ("timesteps", "eval_every", "eval_episodes", "checkpoint_episodes")


def run(args: argparse.Namespace) -> None:
    """The runs of ``args.methods`` (default: each task's) x ``args.seeds`` on ``args.tasks``, in
    ``results/<args.study>/<task>/``."""
    refuse_unknown(args.methods or [], METHODS)
    protocol = {k: getattr(args, k) for k in PROTOCOL if getattr(args, k, None)}
    if args.smoke and protocol:  # a smoke run's budget and tests are fixed: the flags would be dropped
        raise SystemExit(
            f"--smoke sets the budget and the tests; drop {', '.join('--' + k.replace('_', '-') for k in protocol)}"
        )
    jobs = [
        job(task, method, seed, args.smoke, protocol)
        for seed in args.seeds
        for task in args.tasks
        for method in (args.methods or methods_of(task))
    ]
    # One folder, many invocations: the tasks' settings accumulate.
    tasks = {t: TASKS[t] for t in args.tasks}
    grid.launch(RESULTS / args.study, jobs, {}, {"tasks": tasks}, args.address, args.workers)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--tasks", nargs="+", choices=list(TASKS), default=list(TASKS))
    parser.add_argument("--methods", nargs="+", help="default: every method of each task; name[:key=value,...]")
    parser.add_argument("--seeds", nargs="+", type=int, default=SEEDS)
    parser.add_argument("--name", dest="study", default="cross_task", help="results folder under benchmarks/results/")
    parser.add_argument("--smoke", action="store_true", help="a few hundred steps per run: checks the set-up")
    parser.add_argument("--report", action="store_true", help="only write docs/generalization.md from the results")
    grid.add_arguments(parser)
    args = parser.parse_args()
    if not args.report:
        run(args)  # a run writes records, never a page: python benchmarks/report.py writes them all
        return
    import generalization

    print(f"wrote {generalization.write(RESULTS / args.study, DOCS / 'generalization.md')}")


if __name__ == "__main__":
    main()
