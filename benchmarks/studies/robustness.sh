#!/usr/bin/env bash
# Issue #44, the paper's robustness claim: the exact commands behind docs/robustness.md, in the order they ran
# (2 cores; each command resumable: finished runs are skipped). Run from the repo root.
# Training: the paper's four rows (-d with SB3's buffer, -d + ranked = the shipped entry, the hybrid reward with SB3's
# buffer, hybrid + ranked; the paper's constants) and DDPG + HER on the goal env, the shipped YAML entries, 25k env
# steps (make train's budget), on the nominal env, 10 held-out seeds; models kept in results/robustness/runs/.
set -euo pipefail
PROTOCOL="--timesteps 25000 --eval-every 5000 --eval-episodes 20 --checkpoint-episodes 100"
METHODS="original ranked hybrid paper her"

# Twentieth session: seeds 10-14 (a first invocation with all ten seeds was stopped after seed 11 to fit the session;
# its finished runs are kept, its unfinished ones resumed by this command).
python benchmarks/run.py --study robustness $PROTOCOL --seeds 10 11 12 13 14 --workers 2 --methods $METHODS
# Twenty-first session: the other five held-out seeds (a first invocation with one worker was stopped after 12 runs to
# add the reach-and-hold entry, hyperparams/ddpg_kuka_hold.yml as the method HOLD of robustness_page.HOLD_METHOD; its
# finished runs are kept), and that entry on all ten seeds.
HOLD="paper:use_sparse=false,use_direction=false,use_zone=false,action_cost=0.02,control_mode=ee,max_ee_step=0.005"
HOLD="$HOLD,end_on_success=false,normalize=obs"
python benchmarks/run.py --study robustness $PROTOCOL --seeds 15 16 17 18 19 --workers 1 --methods $METHODS
python benchmarks/run.py --study robustness $PROTOCOL --seeds 10 11 12 13 14 15 16 17 18 19 --workers 2 \
  --methods $HOLD $METHODS

# Trained under the sensor model: the shipped entry on the randomized preset (episodes end at success, as above: its
# robustness gain and its nominal cost), and the same as reach and hold (reaching does not end the episode).
python benchmarks/run.py --study robustness $PROTOCOL --seeds 10 11 12 13 14 --workers 2 \
  --methods ranked:arm_preset=randomized ranked:arm_preset=randomized,end_on_success=false
python benchmarks/run.py --study robustness $PROTOCOL --seeds 15 16 17 18 19 --workers 2 \
  --methods ranked:arm_preset=randomized ranked:arm_preset=randomized,end_on_success=false

# Every kept model on the perturbation grid (one record per model), then the page.
python benchmarks/robustness.py evaluate --workers 2
python -m benchmarks.pages
