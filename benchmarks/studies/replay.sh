#!/usr/bin/env bash
# Issue #40, "which replay, when": SB3's uniform replay, the paper's reward-ranked replay, PER and LAP side by side with
# identical settings (each task's shipped entry or protocol; only the buffer differs). Run from the repo root; each
# command is resumable (finished runs are skipped), in parts sized for sessions on 2 cores; what a run takes is the
# training time column of docs/generated/replay.md.
set -euo pipefail
REPLAYS_HER="ddpg_her ddpg_her_ranked ddpg_her_per ddpg_her_per:loss_adjusted=true"

# 1. KukaReach-v0, DDPG with the shipped entry's settings, 10 held-out seeds.
python benchmarks/run.py --study replay --timesteps 25000 --eval-every 1000 --eval-episodes 20 --checkpoint-episodes 100 \
  --seeds 10 11 12 13 14 15 16 17 18 19 --workers 2 --methods original ranked ddpg_per ddpg_per:loss_adjusted=true
# 2. KukaReachGoal-v0 with HER (the KukaReachGoal-v0 entry), 5 seeds; PER's epsilon at 0.1 too, beside its default:
#    with the default, PER does not pass SB3's one-seed bit-flipping HER test (tests/test_sb3_suites.py).
python benchmarks/run.py --study replay --timesteps 25000 --eval-every 1000 --eval-episodes 20 --checkpoint-episodes 100 \
  --seeds 10 11 12 13 14 --workers 2 --methods her her_ranked ddpg_her_per ddpg_her_per:loss_adjusted=true \
  ddpg_her_per:epsilon=0.1
#    ... and PER's per-episode priorities (PrioritizedHerReplayBuffer's priority_scope), beside the runs above.
python benchmarks/run.py --study replay --timesteps 25000 --eval-every 1000 --eval-episodes 20 --checkpoint-episodes 100 \
  --seeds 10 11 12 13 14 --workers 2 --methods ddpg_her_per:priority_scope=episode
# 3. The precise reach (its protocol in tasks.py), 5 seeds.
python benchmarks/run.py --task KukaReachPrecise --study replay --seeds 0 1 2 3 4 --workers 2 --methods $REPLAYS_HER
# 4. PandaPush-v3 (its protocol: 100k steps), 10 seeds: DDPG's four replays first (the
#    moonshot's question), then TD3's three (seeds 0-1 ran with DDPG's; the rest after).
python benchmarks/run.py --task PandaPush-v3 --study replay --seeds 0 1 2 3 4 5 6 7 8 9 --workers 2 --methods $REPLAYS_HER
#    From seed 8 on (session 31), the same runs with PER listed second: the two workers take a seed's runs in this
#    order, two at a time, so each prioritized run trains beside a uniform one, as the page's paired training time
#    needs (above, uniform HER ran beside ranked HER and PER beside LAP, at different times and loads).
python benchmarks/run.py --task PandaPush-v3 --study replay --seeds 0 1 2 3 4 5 6 7 8 9 --workers 2 \
  --methods ddpg_her ddpg_her_per ddpg_her_ranked ddpg_her_per:loss_adjusted=true
python benchmarks/run.py --task PandaPush-v3 --study replay --seeds 0 1 2 3 4 5 6 7 8 9 --workers 2 \
  --methods $REPLAYS_HER td3_her td3_her_per td3_her_per:loss_adjusted=true
# 5. What prioritized HER's priorities carry on pushing (the moonshot's measured reason where it is missed): every
#    finished PandaPush-v3 run of DDPG's PER, uniform HER and LAP, its final model replayed.
python -m benchmarks.measure her_priorities --study replay --task PandaPush-v3 \
  --methods ddpg_her_per ddpg_her ddpg_her_per:loss_adjusted=true
python -m benchmarks.pages
