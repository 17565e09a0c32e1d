#!/usr/bin/env bash
# Issue #43's learning check: SBX's TD3 with the package's parts beside SB3's TD3 (SBX's DDPG has no Dict policy),
# identical settings and seeds, each task's protocol (tasks.py). Run from the repo root; resumable (finished runs
# are skipped). Then: python -m benchmarks.pages.
set -euo pipefail
# 1. PandaReach-v3 (5k steps, about 2 minutes a run), 5 seeds.
python benchmarks/run.py --task PandaReach-v3 --study sbx --seeds 0 1 2 3 4 --workers 2 \
  --methods td3_her td3_her:backend=sbx td3_her_ranked td3_her_ranked:backend=sbx
# 1b. The lever of benchmarks/measure/step_profile.py: SBX with 16 env steps per call (train_freq = gradient_steps = 16: the
#     same updates per env step, in bursts), against SB3 as the studies run it.
python benchmarks/run.py --task PandaReach-v3 --study sbx --seeds 0 1 2 3 4 --workers 2 \
  --methods td3_her_ranked:backend=sbx,train_freq=16,gradient_steps=16
# 2. The precise reach (50k steps, about 10 minutes a run), 5 seeds.
python benchmarks/run.py --task KukaReachPrecise --study sbx --seeds 0 1 2 3 4 --workers 2 \
  --methods td3_her td3_her:backend=sbx td3_her_ranked td3_her_ranked:backend=sbx
# 3. The lever against today's TD3 + HER on PandaPush-v3 (100k steps; issue #43's no-loss check, 10 seeds): about 4 hours
#    on 2 cores.
python benchmarks/run.py --task PandaPush-v3 --study sbx --seeds 0 1 2 3 4 5 6 7 8 9 --workers 2 \
  --methods td3_her td3_her:backend=sbx,train_freq=16,gradient_steps=16
# 4. SBX without the lever on PandaPush-v3 (train_freq 1, as SB3 runs it), 10 seeds: whether the success the lever's
#    runs lost in 3 is the lever's or SBX's own. Stopped after seed 0 (issue #43's closing note): at train_freq 1 SBX's
#    step is no faster than SB3's (step_profile, and that seed's training seconds in the SBX table), so its success
#    decides nothing for #43; the two cores went to the replay study. Resumable as it stands.
python benchmarks/run.py --task PandaPush-v3 --study sbx --seeds 0 1 2 3 4 5 6 7 8 9 --workers 2 \
  --methods td3_her td3_her:backend=sbx td3_her:backend=sbx,train_freq=16,gradient_steps=16
