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
import json
from pathlib import Path
from typing import Any

import yaml
from tasks import GOAL_HYPERPARAMS, METHODS, REWARD_PROBES, SAFE, SEEDS, SMOKE, TASKS, methods_of

from sb3_hybrid_ddpg.training import save_json

import grid
from common import RESULTS, run_metadata

DOCS = Path(__file__).resolve().parents[1] / "docs"


def hyperparams(task: str, algo: str) -> dict[str, Any]:
    """rl-zoo3's entry for the task where it has one (its installed YAML, read as it ships), else ours."""
    from sb3_hybrid_ddpg.training import zoo_dict

    if TASKS[task]["goal"]:
        return copy.deepcopy({**GOAL_HYPERPARAMS, **TASKS[task].get("hyperparams", {})})
    zoo = Path(importlib.import_module("rl_zoo3").__file__).parent / "hyperparams" / f"{algo}.yml"  # type: ignore[arg-type]
    entry = dict(yaml.safe_load(zoo.read_text())[task])
    entry["policy_kwargs"] = zoo_dict(entry.get("policy_kwargs"))
    return entry


def job(task: str, method: str, seed: int, smoke: bool = False) -> dict[str, Any]:
    algo, variant, her = METHODS[method]
    spec = TASKS[task]
    hp = hyperparams(task, algo)
    if method in SAFE:
        hp["replay_buffer_kwargs"] = {**hp["replay_buffer_kwargs"], "terminate_on_success": True}
    config = {k: spec[k] for k in ("timesteps", "eval_every", "eval_episodes")}
    config.update(checkpoint_episodes=spec["final_episodes"], test_max_steps=None)
    env_kwargs = dict(spec.get("env_kwargs", {}))
    if smoke:
        hp["learning_starts"] = SMOKE["learning_starts"]
        config.update({k: v for k, v in SMOKE.items() if k in config}, checkpoint_episodes=SMOKE["final_episodes"])
        if "max_episode_steps" in env_kwargs:  # an episode ends before learning starts, as SB3's HER needs
            env_kwargs["max_episode_steps"] = min(env_kwargs["max_episode_steps"], SMOKE["learning_starts"] // 2)
    config["checkpoints"] = [config["timesteps"]]
    return {
        "name": f"{task}/{method}_seed{seed}",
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
            **REWARD_PROBES.get(method, {}),
            **({"gamma": hp["gamma"]} if variant == "hybrid_potential" else {}),
        },
        "config": config,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--tasks", nargs="+", choices=list(TASKS), default=list(TASKS))
    parser.add_argument("--methods", nargs="+", choices=list(METHODS), help="default: every method of each task")
    parser.add_argument("--seeds", nargs="+", type=int, default=SEEDS)
    parser.add_argument("--name", default="cross_task", help="results folder under benchmarks/results/, or a path")
    parser.add_argument("--smoke", action="store_true", help="a few hundred steps per run: checks the set-up")
    parser.add_argument("--report", action="store_true", help="only write docs/generalization.md from the results")
    grid.add_arguments(parser)
    args = parser.parse_args()
    folder = RESULTS / args.name
    if not args.report:
        jobs = [
            job(task, method, seed, args.smoke)
            for seed in args.seeds
            for task in args.tasks
            for method in (args.methods or methods_of(task))
        ]
        for task in args.tasks:
            (folder / task).mkdir(parents=True, exist_ok=True)
        # One folder, many invocations: the tasks' settings accumulate, the machine and versions are the latest.
        known = (
            json.loads((folder / "meta.json").read_text()).get("tasks", {}) if (folder / "meta.json").exists() else {}
        )
        save_json(folder / "meta.json", {**run_metadata(), "tasks": {**known, **{t: TASKS[t] for t in args.tasks}}})
        failed = grid.run_grid(grid.train_curve, jobs, folder, address=args.address, workers=args.workers)
        if failed:
            raise SystemExit(f"{failed} runs failed; run the command again to retry them")
    if args.name == "cross_task":
        import generalization

        print(f"wrote {generalization.write(folder, DOCS / 'generalization.md')}")


if __name__ == "__main__":
    main()
