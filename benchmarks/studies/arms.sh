#!/usr/bin/env bash
# Issue #39, does the method transfer to other arms? The shipped KukaReach-v0 entry (-d + ranked) and DDPG + HER on the
# goal env with its shipped KukaReachGoal-v0 entry, no retuning, on the Franka Panda and the xArm6 (the env's robot=),
# 10 held-out seeds, 50k env steps (the budget), tested every 2,500. Run from the repo root; resumable.
# The shipped entry's runs first (the goal is stated for it), then HER's (about 3x as long a run).
set -euo pipefail
common=(--study arms --timesteps 50000 --eval-every 2500 --eval-episodes 20 --checkpoint-episodes 100
  --seeds 10 11 12 13 14 15 16 17 18 19 --workers 2)
python benchmarks/run.py "${common[@]}" --methods ranked:robot=franka_panda ranked:robot=xarm6
python benchmarks/run.py "${common[@]}" --methods her:robot=franka_panda her:robot=xarm6
