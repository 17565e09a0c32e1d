"""The one runner of the training studies: each run through Ray (grid.py) and the package's run path, resumable.

    python benchmarks/run.py --study speed_matched --methods ranked her:learning_rate=0.001 --seeds 10 11 12
    python benchmarks/run.py --task PandaPush-v3 --methods ddpg_her ddpg_her_ranked:priority_weight=0.25 --seeds 10
    python -m benchmarks.run --task FetchReach-v4 --methods ddpg_her --smoke      # the same, as a module

A method is the registry's (``tasks.METHODS``: algorithm x reward x buffer x HER, on KukaReach-v0 also the
ablation's names) with optional ``:key=value,...`` overrides (buffer kwargs, hyperparameters, ``timesteps``,
``net_arch=64x64``). The task picks the protocol (``jobs.protocol``): KukaReach-v0 is the ablation's (its HER methods
train on the goal form KukaReachGoal-v0; records in ``results/<study>/``), every other task has its own in
``tasks.TASKS`` (budget, tests, threshold; records in ``results/<study>/<task>/``). ``--timesteps`` and the test
flags change either. ``ablation.py`` and ``cross_task.py`` are this runner with their studies' defaults: their
stored commands still run. Every record stores the command as typed, the commit, the versions and the resolved
hyperparameters (grid.py); a command run again at a later commit names each hyperparameter its methods now resolve
otherwise.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))  # as a module too: the benchmarks import each other by name

from jobs import KUKA, PROTOCOL, job, protocol, registry
from tasks import SEEDS, TASKS, methods_of, refuse_unknown

import grid
from common import RESULTS

#: KukaReach-v0's default methods: the paper's 2 x 2 ablation and the hover-trap-free reward, its peers, TD3 ranked.
ABLATION = ["original", "hybrid", "ranked", "paper", "potential"]
PEERS = ["her", "td3", "sac"]
EXTENSIONS = ["td3_ranked"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--methods", nargs="+", help="default: the ablation's methods, or each task's")
    parser.add_argument("--seeds", nargs="+", type=int, help="default: the protocol's")
    parser.add_argument("--timesteps", type=int, help="env steps per run (default: the protocol's)")
    parser.add_argument("--eval-every", type=int, help="env steps between tests")
    parser.add_argument("--eval-episodes", type=int, help="test episodes per test")
    parser.add_argument("--checkpoint-episodes", type=int, help="test episodes at the checkpoints and the end")
    parser.add_argument("--smoke", action="store_true", help="a few hundred steps per run: checks the set-up")
    grid.add_arguments(parser)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", nargs="+", dest="tasks", default=[KUKA], choices=[KUKA, *TASKS])
    parser.add_argument("--study", help="results folder under benchmarks/results/ (default: ablation or cross_task)")
    add_arguments(parser)
    run(parser.parse_args(argv))


def run(args: argparse.Namespace, preset: str = "default") -> None:
    """The runs of ``args.methods`` x seeds on ``args.tasks`` under their protocols (KukaReach-v0's ``preset``), with
    the flags' changes, seed by seed (all methods share the machine's load alike), in ``results/<args.study>/``."""
    changes = {k: getattr(args, k) for k in PROTOCOL if getattr(args, k, None)}
    if args.smoke and changes:  # a smoke run's budget and tests are fixed: the flags would be dropped
        raise SystemExit(
            f"--smoke sets the budget and the tests; drop {', '.join('--' + k.replace('_', '-') for k in changes)}"
        )
    if KUKA in args.tasks:
        if len(args.tasks) > 1:
            raise SystemExit(f"--task {KUKA} runs alone: its records lie in the study's folder itself")
        methods = args.methods or ABLATION + PEERS + EXTENSIONS
        refuse_unknown(methods, registry(KUKA))
        config = protocol(KUKA, "quick" if args.smoke else preset, **changes)
        if args.seeds:
            config["seeds"] = args.seeds
        jobs = [job(KUKA, method, seed, config) for seed in config["seeds"] for method in methods]
        # One folder, many invocations: the methods accumulate; the config is the latest's (each record keeps its
        # own command, commit and config).
        latest: dict[str, Any] = {"config": config}
        accumulated: dict[str, Any] = {"methods": list(methods)}
        folder = RESULTS / (args.study or "ablation")
    else:
        refuse_unknown(args.methods or [], registry(args.tasks[0]))
        configs = {task: protocol(task, "smoke" if args.smoke else "default", **changes) for task in args.tasks}
        jobs = [
            job(task, method, seed, configs[task], args.smoke)
            for seed in args.seeds or SEEDS
            for task in args.tasks
            for method in (args.methods or methods_of(task))
        ]
        # One folder, many invocations: the tasks' settings accumulate.
        latest, accumulated = {}, {"tasks": {t: TASKS[t] for t in args.tasks}}
        folder = RESULTS / (args.study or "cross_task")
    grid.launch(folder, jobs, latest, accumulated, args.address, args.workers)


if __name__ == "__main__":
    main()
