#!/usr/bin/env bash
# Issue #26, the speed claim against the strongest peer: the exact commands behind docs/benchmarks.md's
# speed_sample / speed_peers / speed_matched sections, in the order they ran (2 cores; each command resumable:
# finished runs are skipped). Run from the repo root. Protocol for all: 15k env steps, 50 deterministic test
# episodes every 500 steps, 200 at 3.75k / 7.5k / 15k. Screens on seeds 0-2; the comparison on held-out seeds 10-19.
set -euo pipefail
PROTOCOL="--timesteps 15000 --eval-every 500 --eval-episodes 50 --checkpoint-episodes 200"

# Sample-efficiency levers of the shipped entry (ranked, [64, 64], lr 1e-3, train_freq 2): gamma (0.92, alone and
# with the tuned buffer constants), gradient steps per env step, learning_starts.
python benchmarks/run.py --study speed_sample $PROTOCOL --seeds 0 1 2 --workers 1 --methods ranked \
  ranked:gamma=0.92 \
  ranked:gamma=0.92,priority_weight=0.71298898,priority_fraction=0.30187264,drop_fraction=0.00627799 \
  ranked:gradient_steps=2 ranked:train_freq=1,gradient_steps=2 ranked:learning_starts=500

# DDPG + HER's own sweep, the one the ranked entry got: width x learning rate x train_freq; and the episode-ranked
# HER buffer at the ranked entry's settings.
python benchmarks/run.py --study speed_peers $PROTOCOL --seeds 0 1 2 --workers 1 --methods her \
  her:learning_rate=0.001 her:train_freq=2 her:learning_rate=0.001,train_freq=2 \
  her:net_arch=64x64 her:net_arch=64x64,learning_rate=0.001 her:net_arch=64x64,train_freq=2 \
  her:net_arch=64x64,learning_rate=0.001,train_freq=2 her_ranked:net_arch=64x64,learning_rate=0.001,train_freq=2

# The comparison on 10 held-out seeds, side by side, one command so that the arms share the machine's load
# (docs/benchmarks.md, "Against the strongest peer"). The arms from the screens: the shipped entry; the ranked entry at
# gamma 0.92 with the tuned buffer constants (issue #22's gamma question); HER at the ranked entry's settings (the
# matched peer, fastest in seconds in speed_peers); HER at lr 1e-3 (fastest in env steps) and at lr 1e-3 with
# train_freq 2; TD3 + HER and SAC + HER at lr 1e-3.
python benchmarks/run.py --study speed_matched $PROTOCOL --seeds 10 11 12 13 14 15 16 17 18 19 --workers 2 \
  --methods ranked ranked:gamma=0.92,priority_weight=0.71298898,priority_fraction=0.30187264,drop_fraction=0.00627799 \
  her:net_arch=64x64,learning_rate=0.001,train_freq=2 her:learning_rate=0.001 her:learning_rate=0.001,train_freq=2 \
  td3_her:learning_rate=0.001 sac_her:learning_rate=0.001

# After the comparison, two more levers (screen seeds 0-2, added to speed_sample): HER's fastest settings in env steps
# ([256, 256] at lr 1e-3) given to the ranked entry, a gradient step every env step and every 2nd; and n-step returns
# (SB3's NStepReplayBuffer, which the ranked buffer does not combine with) against SB3's buffer at the entry's settings.
python benchmarks/run.py --study speed_sample $PROTOCOL --seeds 0 1 2 --workers 2 --methods \
  ranked:net_arch=256x256,train_freq=1 ranked:net_arch=256x256 original original:n_steps=3

# TD3 + HER's and SAC + HER's own small sweep (issue #26: "at their best"), on the screen seeds, in speed_peers beside
# DDPG + HER's: the shipped entry, lr 1e-3 with train_freq 2, and the small network at lr 1e-3 with train_freq 2.
python benchmarks/run.py --study speed_peers $PROTOCOL --seeds 0 1 2 --workers 2 --methods \
  td3_her td3_her:learning_rate=0.001,train_freq=2 td3_her:net_arch=64x64,learning_rate=0.001,train_freq=2 \
  sac_her sac_her:learning_rate=0.001,train_freq=2 sac_her:net_arch=64x64,learning_rate=0.001,train_freq=2

