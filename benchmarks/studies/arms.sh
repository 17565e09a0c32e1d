#!/usr/bin/env bash
# Issue #39, does the method transfer to other arms? The shipped KukaReach-v0 entry (-d + ranked) and DDPG + HER on the
# goal env with its shipped KukaReachGoal-v0 entry, no retuning, on the Franka Panda and the xArm6 (the env's robot=),
# 10 held-out seeds, 50k env steps (the budget), tested every 2,500. Run from the repo root; resumable.
set -euo pipefail
python benchmarks/run.py --study arms --timesteps 50000 --eval-every 2500 --eval-episodes 20 --checkpoint-episodes 100 \
  --seeds 10 11 12 13 14 15 16 17 18 19 --workers 2 \
  --methods ranked:robot=franka_panda her:robot=franka_panda ranked:robot=xarm6 her:robot=xarm6
