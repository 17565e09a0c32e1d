#!/usr/bin/env bash
# Issue #44, the paper's robustness claim: the exact commands behind docs/robustness.md, in the order they ran
# (2 cores; each command resumable: finished runs are skipped). Run from the repo root.
# Training: the paper's four rows (-d with SB3's buffer, -d + ranked = the shipped entry, the hybrid reward with SB3's
# buffer, hybrid + ranked; the paper's constants) and DDPG + HER on the goal env, the shipped YAML entries, 25k env
# steps (make train's budget), on the nominal env, 10 held-out seeds; models kept in results/robustness/runs/.
set -euo pipefail
PROTOCOL="--timesteps 25000 --eval-every 5000 --eval-episodes 20 --checkpoint-episodes 100"
SEEDS="10 11 12 13 14 15 16 17 18 19"

python benchmarks/run.py --study robustness $PROTOCOL --seeds $SEEDS --workers 2 \
  --methods original ranked hybrid paper her
