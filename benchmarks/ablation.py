"""The paper's ablation (Table 1, Figs. 11-14) on KukaReach-v0, over seeds, in parallel workers, resumable: the
runner (run.py) with the ablation's defaults.

    python benchmarks/ablation.py --quick          # smoke run, minutes
    python benchmarks/ablation.py                  # default: 9 methods x 5 seeds x 15k steps, ~2.3 h on 2 cores
    python benchmarks/ablation.py --full           # the paper's 5,000 training episodes, for more cores
    python benchmarks/ablation.py --methods original ranked --seeds 0 1 2 --timesteps 15000

Each run trains one method with one seed and, every ``eval_every`` steps, runs ``eval_episodes``
deterministic test episodes on the method's native env (test seeds 10,000 + i, at most ``test_max_steps``
steps, the training episodes' limit); at the ``checkpoints`` (the Table 1 analogue) it runs
``checkpoint_episodes`` instead. Training stops at ``timesteps`` or after ``episodes`` training episodes
(``jobs.PRESETS``). Its curve is written to ``results/<name>/<method>_seed<seed>.json`` after every evaluation; a
finished run is skipped when the command is run again. The runs go through Ray (``grid.py``: ``--workers`` at a
time here, or ``--address`` of a cluster). Jobs are ordered seed by seed, so that all methods share the machine's
load alike. ``python -m benchmarks.pages`` turns the results into docs/benchmarks.md.
``<method>:<key>=<value>,...`` runs a method with other buffer kwargs or hyperparameters (the sweeps).
"""

from __future__ import annotations

import argparse

import run
from jobs import KUKA


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="the quick preset: a smoke run, minutes")
    parser.add_argument("--full", action="store_true", help="the full preset: the paper's 5,000 training episodes")
    parser.add_argument("--name", dest="study", default="ablation", help="results folder under benchmarks/results/")
    run.add_arguments(parser)
    args = parser.parse_args()
    args.tasks, args.smoke = [KUKA], args.smoke or args.quick
    run.run(args, "full" if args.full else "default")


if __name__ == "__main__":
    main()
