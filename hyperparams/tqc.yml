# rl-zoo3 hyperparameters for sb3-hybrid-ddpg and sb3-contrib's TQC, the rl-zoo3 standard for goal-conditioned arm
# tasks (its PandaReach-v1 / FetchReach-v1 entries: gamma 0.95, learning rate 1e-3, batch 256, HER's "future" with
# 4 goals). Not measured on the Kuka tasks yet: these entries are tested to train, not tuned.
#   python -m rl_zoo3.train --algo tqc --env KukaReachGoal-v0 --gym-packages sb3_hybrid_ddpg \
#     --conf-file $(python -m sb3_hybrid_ddpg hyperparams --algo tqc)
default: &default
  n_timesteps: 20000
  policy: MlpPolicy
  gamma: 0.95
  learning_rate: 0.001
  buffer_size: 100000
  batch_size: 256
  learning_starts: 1000
  ent_coef: auto
  policy_kwargs: {net_arch: [64, 64]}
  # Shorter training episodes than the registered 1,000 steps: more resets, more start states.
  env_kwargs: {max_episode_steps: 200}
  # A string, since Monitor needs a tuple: rl-zoo3 eval()s it.
  monitor_kwargs: dict(info_keywords=('is_success',))

KukaReach-v0:
  <<: *default
  replay_buffer_class: importlib.import_module('sb3_hybrid_ddpg.buffers').RewardRankedReplayBuffer
  replay_buffer_kwargs: {priority_weight: 0.5, priority_fraction: 0.2, drop_fraction: 0.1}

KukaReachGoal-v0:
  <<: *default
  policy: MultiInputPolicy
  # The ecosystem's TQC + HER; EpisodeRankedHerReplayBuffer takes the same HER kwargs plus the ranked buffer's three.
  replay_buffer_class: HerReplayBuffer
  replay_buffer_kwargs: "dict(goal_selection_strategy='future', n_sampled_goal=4)"
