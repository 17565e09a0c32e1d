#!/usr/bin/env bash
# Issue #23, the paper's idea with HER: the exact commands behind docs/generalization.md's HER rows, in the order
# they ran (2 cores, one run per core, each command resumable: finished runs are skipped). Run from the repo root.
set -euo pipefail
# critic_probe.py and distance_probe.py, closed diagnostics, are frozen at the tag diagnostics-frozen (issue #42): their
# commands below run in a worktree of it (git worktree add ../frozen diagnostics-frozen).
HER_METHODS="ddpg_her_hybrid_safe ddpg_her_hybrid_potential_safe ddpg_her_ranked ddpg_her_safe td3_her_ranked"
PROBES="ddpg_her_r1_safe ddpg_her_r1_sparse_safe ddpg_her_r1_zone_safe ddpg_her_hybrid_tuned_safe"

# The pushing pilot: stock DDPG + HER, [256, 256], 200k steps, tested every 10k on 50 episodes, 3 seeds. It picks the
# pushing budget: the step count at which stock HER's median test success lies between 10 % and 70 %.
python benchmarks/run.py --study push_pilot --task PandaPush-v3 --methods ddpg_her --seeds 0 1 2 --workers 1

# Standard reach (5 seeds; ddpg_her, td3_her and the hybrid rows without HER-safe ran in earlier sessions).
python benchmarks/run.py --task PandaReach-v3 --methods $HER_METHODS --workers 1
# Why the hybrid reward fails with HER: its terms one at a time, and the kuka-tuned constants, with and without HER-safe.
python benchmarks/run.py --task PandaReach-v3 --methods $PROBES --seeds 0 1 2 --workers 1
python benchmarks/run.py --task PandaReach-v3 --methods $PROBES --seeds 3 4 --workers 1
python benchmarks/run.py --task PandaReach-v3 --methods ddpg_her_hybrid_tuned --workers 1
# FetchReach-v4 (the HER-safe runs were made again after terminate_on_success came to cover real transitions:
# results/archive/README.md).
python benchmarks/run.py --task FetchReach-v4 --methods ddpg_her_hybrid_tuned_safe ddpg_her_safe ddpg_her_ranked --workers 1
python benchmarks/run.py --task FetchReach-v4 --methods td3_her_ranked ddpg_her_hybrid_potential_safe ddpg_her_hybrid_safe --workers 1

# Pushing at the pilot's budget (100k steps): 10 seeds for the two DDPG arms (started; resumable), then 5 for the rest.
python benchmarks/run.py --task PandaPush-v3 --methods ddpg_her ddpg_her_ranked --seeds 10 11 12 13 14 15 16 17 18 19 --workers 1
# The precise-reach pilot (KukaReachPrecise: KukaReachGoal-v0 at 1.5 cm): stock DDPG + HER, 50k steps, tested every
# 2.5k on 50 episodes, 3 seeds; it picks the task's budget as the pushing pilot did.
python benchmarks/run.py --study precise_pilot --task KukaReachPrecise --methods ddpg_her --seeds 0 1 2 --workers 2
# Next: the other pushing arms (sixteenth session on), the hybrid reward in the form that met the HER-safe goal on
# PandaReach-v3.
python benchmarks/run.py --task PandaPush-v3 --methods td3_her td3_her_ranked ddpg_her_hybrid_tuned_safe \
  --seeds 10 11 12 13 14 --workers 2

# Why the kuka-tuned hybrid reward with HER-safe success reached 32 % on FetchReach-v4 (0/0/75/99/21) while HER-safe
# alone reached 100 %: the critic against Monte-Carlo returns and its action gap, on a failed seed (0) and a
# succeeding one (3) of the same runs (results/critic_probe_fetch.json); the other seeds: the same command with them.
python benchmarks/critic_probe.py --task FetchReach-v4 --methods ddpg_her_hybrid_tuned_safe ddpg_her_safe \
  --seeds 0 3 --timesteps 20000 --name critic_probe_fetch

# Twelfth session. On FetchReach-v4, which never ends an episode at success, the kuka-tuned hybrid reward on SB3's own
# HerReplayBuffer (relabelled successes not terminal, as the env's own are not).
python benchmarks/run.py --task FetchReach-v4 --methods ddpg_her_hybrid_tuned --workers 2
# Whether the failed FetchReach-v4 runs' actors sit at the action bound (their test episodes end at one distance from
# every goal, results/cross_task): the share of saturated action components, beside the critic's Q.
python benchmarks/critic_probe.py --task FetchReach-v4 --methods ddpg_her_hybrid_tuned_safe ddpg_her_safe \
  ddpg_her_hybrid_potential --seeds 0 1 --timesteps 20000 --episodes 5 --name critic_probe_fetch_saturation
# The precise reach at the pilot's budget (50k): 10 seeds for the two DDPG arms (resumable), then 5 for the rest.
python benchmarks/run.py --task KukaReachPrecise --methods ddpg_her ddpg_her_ranked \
  --seeds 10 11 12 13 14 15 16 17 18 19 --workers 2
# Thirteenth session. The probe found the failed runs' actors at the action bound: the distance term alone
# (HER-safe), which isolates the bonuses (as the PandaReach-v3 term probe did), and the kuka-tuned constants with TD3
# (twin critics, target smoothing), on two seeds first.
python benchmarks/run.py --task FetchReach-v4 --methods ddpg_her_r1_safe td3_her_hybrid_tuned_safe \
  --seeds 0 1 --workers 2
# Whether it is the episode that goes on after success (panda-gym's and the Kuka env's end there): the same reward
# with the training episodes ended at success (tests stay on the native env: success at its 50th step).
python benchmarks/run.py --task FetchReach-v4 --methods ddpg_her_hybrid_tuned_safe:end_on_success=true \
  --workers 2
python benchmarks/run.py --task FetchReach-v4 --methods ddpg_her_r1_safe --workers 2
# The distance term alone swings too: a dense reward's pull. A reward-side action cost (OpenAI HER's action_l2 on the
# actor) against the saturated actors, two weights on three seeds.
python benchmarks/run.py --task FetchReach-v4 --methods ddpg_her_hybrid_tuned_safe:action_cost=0.1 \
  ddpg_her_hybrid_tuned_safe:action_cost=1.0 --seeds 0 1 2 --workers 2
# The weight that kept the actors off the bound on the screen seeds, on the other two (five in all, as the goal asks).
python benchmarks/run.py --task FetchReach-v4 --methods ddpg_her_hybrid_tuned_safe:action_cost=1.0 --seeds 3 4 \
  --workers 2
# Next: five more seeds of the ended-at-success form, TD3's other seeds, and TD3 + ranked HER's.
python benchmarks/run.py --task FetchReach-v4 --methods ddpg_her_hybrid_tuned_safe:end_on_success=true \
  --seeds 5 6 7 8 9 --workers 2
python benchmarks/run.py --task FetchReach-v4 --methods td3_her_hybrid_tuned_safe td3_her_ranked --workers 2

# Why three of the eight ranked seeds on KukaReachPrecise collapsed (the priority-share lines of the page): counted in
# episodes, the priority set holds 2-3 % of the transitions there, replayed ~20x as often as the rest. The same buffer
# with its fractions counted in transitions (the paper's meaning: priority_weight / priority_fraction = 2.5x).
python benchmarks/run.py --task KukaReachPrecise --methods ddpg_her_ranked:fractions_of=transitions \
  --seeds 10 11 12 13 14 --workers 2
# On pushing the return ranks first the short successes of objects that started next to the goal: a pilot of the
# progress score (how far an episode moved the object towards the goal), two seeds.
python benchmarks/run.py --task PandaPush-v3 --methods ddpg_her_ranked:score=progress --seeds 10 11 --workers 2

# Costs: one add + sample(256) at 1e6 stored transitions against SB3's HerReplayBuffer, interleaved.
python -m benchmarks.measure her_throughput
python -m benchmarks.pages

# Energy-based prioritization's quantity (Zhao & Tresp 2018) as the score: episodes ranked by how far the object moved,
# towards any goal (HER relabels with where it went); a two-seed pilot as the progress score had.
python benchmarks/run.py --task PandaPush-v3 --methods ddpg_her_ranked:score=movement --seeds 10 11 --workers 2

# The standard-radius Kuka goal reach, issue #23's third non-regression row (PandaReach-v3 and FetchReach-v4 above):
# stock and episode-ranked HER, DDPG and TD3, 5 seeds (~40 min on 2 cores).
python benchmarks/run.py --task KukaReachGoal-v0 --workers 2

# Which starts each pushing policy solves (the mechanism behind the pushing goal): every finished PandaPush-v3 run of
# the two DDPG arms and the two score pilots that kept its model, on the same 200 test starts, success by start distance.
python benchmarks/distance_probe.py --task PandaPush-v3 --episodes 200 \
  --methods ddpg_her ddpg_her_ranked ddpg_her_ranked:score=progress ddpg_her_ranked:score=movement
python -m benchmarks.pages

# Sixteenth session: the last ranked pushing seeds, the distance probe over them (the commands above), the Kuka goal
# reach's non-regression row (above). DDPG + ranked HER collapsed there on some seeds (docs/generalization.md), as on
# the precise reach: the same buffer with its fractions counted in transitions, which removed the precise collapses.
python benchmarks/run.py --task KukaReachGoal-v0 --methods ddpg_her_ranked:fractions_of=transitions --workers 2
# Next: the precise reach's 5-seed arms (resumable; seed by seed).
python benchmarks/run.py --task KukaReachPrecise --methods td3_her td3_her_ranked ddpg_her_safe \
  --seeds 10 11 12 13 14 --workers 2
python -m benchmarks.pages

# Seventeenth session: EpisodeRankedHerReplayBuffer counts its fractions in transitions by default now (the studies'
# *_her_ranked methods stay pinned to episodes, benchmarks/tasks.py). The new default on the two public reach tasks'
# non-regression rows, 5 seeds each, and its cost against SB3's buffer.
python benchmarks/run.py --task PandaReach-v3 FetchReach-v4 --methods ddpg_her_ranked:fractions_of=transitions \
  --workers 2
python -m benchmarks.measure her_throughput
# TD3 + ranked HER (counted in episodes) helped on the precise reach (docs/generalization.md): the new default with TD3.
python benchmarks/run.py --task KukaReachPrecise --methods td3_her_ranked:fractions_of=transitions \
  --seeds 10 11 12 13 14 --workers 2
# Pushing's 5-seed arms (resumable; seed by seed). The eighteenth session ran the TD3 pairs of seeds 10-12, then the
# hybrid's seeds 10-11 (the same command with the arms and seeds narrowed, each stored with its runs); the nineteenth
# the rest, with this command as it stands.
python benchmarks/run.py --task PandaPush-v3 --methods td3_her td3_her_ranked ddpg_her_hybrid_tuned_safe \
  --seeds 10 11 12 13 14 --workers 2
# Which starts the TD3 and hybrid pushing policies solve, beside the DDPG arms' (resumable: the runs played before are
# kept; it replaces the probe command above in the page).
python benchmarks/distance_probe.py --task PandaPush-v3 --episodes 200 --methods ddpg_her ddpg_her_ranked \
  ddpg_her_ranked:score=progress ddpg_her_ranked:score=movement td3_her td3_her_ranked ddpg_her_hybrid_tuned_safe
# The dense reach's HER rows never run there (episode-ranked HER, DDPG and TD3, and the HER-safe success), 5 seeds.
python benchmarks/run.py --task PandaReachDense-v3 --workers 2
python -m benchmarks.pages
