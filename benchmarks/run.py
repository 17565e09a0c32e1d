"""The one runner of the training studies: each run through Ray (grid.py) and the package's run path, resumable.

    python benchmarks/run.py --study speed_matched --methods ranked her:learning_rate=0.001 --seeds 10 11 12
    python benchmarks/run.py --task PandaPush-v3 --methods ddpg_her ddpg_her_ranked:priority_weight=0.25 --seeds 10
    python -m benchmarks.run --task FetchReach-v4 --methods ddpg_her --smoke      # the same, as a module

A method is the registry's (``tasks.METHODS``: algorithm x reward x buffer x HER, on KukaReach-v0 also the
ablation's names) with optional ``:key=value,...`` overrides (buffer kwargs, hyperparameters, ``timesteps``,
``net_arch=64x64``). The task picks the protocol: KukaReach-v0 is the ablation's (its HER methods train on the goal
form KukaReachGoal-v0; records in ``results/<study>/``), every other task has its own in ``tasks.TASKS`` (budget,
tests, threshold; records in ``results/<study>/<task>/``). ``--timesteps`` and the test flags change either.
``ablation.py`` and ``cross_task.py`` are this runner with their studies' defaults: their stored commands still
run. Every record stores the command as typed, the commit, the versions and the resolved hyperparameters (grid.py);
a command run again at a later commit names each hyperparameter its methods now resolve otherwise.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))  # as a module too: the benchmarks import each other by name

from tasks import TASKS

import ablation
import cross_task
import grid

KUKA = "KukaReach-v0"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", default=KUKA, choices=[KUKA, *TASKS])
    parser.add_argument("--study", help="results folder under benchmarks/results/ (default: ablation or cross_task)")
    parser.add_argument("--methods", nargs="+", help="default: the ablation's methods, or the task's")
    parser.add_argument("--seeds", nargs="+", type=int, help="default: the protocol's")
    parser.add_argument("--timesteps", type=int, help="env steps per run (default: the protocol's)")
    parser.add_argument("--eval-every", type=int, help="env steps between tests")
    parser.add_argument("--eval-episodes", type=int, help="test episodes per test")
    parser.add_argument("--checkpoint-episodes", type=int, help="test episodes at the checkpoints and the end")
    parser.add_argument("--smoke", action="store_true", help="a few hundred steps per run: checks the set-up")
    grid.add_arguments(parser)
    args = parser.parse_args(argv)
    if args.task == KUKA:
        args.study = args.study or "ablation"
        args.methods = args.methods or ablation.ABLATION + ablation.PEERS + ablation.EXTENSIONS
        args.quick, args.full = args.smoke, False
        ablation.run(args)
    else:
        args.study, args.tasks = args.study or "cross_task", [args.task]
        args.seeds = args.seeds or cross_task.SEEDS
        cross_task.run(args)


if __name__ == "__main__":
    main()
