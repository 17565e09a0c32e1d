"""Run an rl-zoo3 script with this package's env ids registered.

    python -m sb3_hybrid_ddpg.zoo record_video --algo ddpg --env KukaReach-v0 -f logs -n 300

``rl_zoo3.train`` and ``rl_zoo3.enjoy`` take ``--gym-packages sb3_hybrid_ddpg``, but ``rl_zoo3.record_video``
and ``rl_zoo3.record_training`` have no such option and look the id up before importing anything of ours.
"""

from __future__ import annotations

import runpy
import sys

import sb3_hybrid_ddpg  # noqa: F401  (registers KukaReach-v0 and KukaReachGoal-v0)

SCRIPTS = ("train", "enjoy", "record_video", "record_training")


def main() -> None:
    if len(sys.argv) < 2 or sys.argv[1] not in SCRIPTS:
        raise SystemExit(f"usage: python -m sb3_hybrid_ddpg.zoo {{{','.join(SCRIPTS)}}} [rl-zoo3 arguments]")
    module = f"rl_zoo3.{sys.argv.pop(1)}"
    sys.argv[0] = module
    runpy.run_module(module, run_name="__main__", alter_sys=True)


if __name__ == "__main__":
    main()
