"""The paper's parts on public envs nobody here wrote, over seeds, through Ray (grid.py), resumable: the runner
(run.py) with the cross-task study's defaults.

    python benchmarks/cross_task.py                        # every task, method and seed below (~2.5 h on 2 cores)
    python benchmarks/cross_task.py --tasks PandaReach-v3 --seeds 0 1 2
    python benchmarks/cross_task.py --address auto         # the same grid over a running Ray cluster

Tasks: panda-gym's PandaReach-v3 (sparse, goal-conditioned) and PandaReachDense-v3, gymnasium-robotics'
FetchReach-v4 (MuJoCo) and Gymnasium's Pendulum-v1. Methods: DDPG and TD3, each with SB3's buffer and with
``RewardRankedReplayBuffer``; on the goal-conditioned tasks also HER, and the hybrid reward with the paper's and
the potential shaping, with and without HER (DDPG only: the paper's algorithm). Each run is tested every
``eval_every`` steps and, at the end, on ``final_episodes`` test episodes. Results land in
``results/cross_task/<task>/<method>_seed<seed>.json``; ``python -m benchmarks.pages`` writes
docs/generalization.md from them (IQM and bootstrap intervals).
"""

from __future__ import annotations

import argparse

import run
from tasks import TASKS


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--tasks", nargs="+", choices=list(TASKS), default=list(TASKS))
    parser.add_argument("--name", dest="study", default="cross_task", help="results folder under benchmarks/results/")
    run.add_arguments(parser)
    run.run(parser.parse_args())


if __name__ == "__main__":
    main()
