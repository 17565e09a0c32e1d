# rl-zoo3 hyperparameters for sb3-hybrid-ddpg, also read by `python -m sb3_hybrid_ddpg train --algo td3`.
#   python -m rl_zoo3.train --algo td3 --env KukaReach-v0 --gym-packages sb3_hybrid_ddpg \
#     --conf-file "$(python -m sb3_hybrid_ddpg hyperparams --algo td3)"
# rl-zoo3 eval()s replay_buffer_class strings in its own module, which imports importlib but not
# this package: importlib.import_module(...) is the form that resolves there (docs/training.md).
default: &default
  n_timesteps: 30000
  policy: MlpPolicy
  gamma: 0.98
  learning_rate: 0.001
  buffer_size: 100000
  batch_size: 256
  learning_starts: 1000
  tau: 0.005
  train_freq: 1
  gradient_steps: 1
  noise_type: normal
  noise_std: 0.2
  policy_delay: 2
  policy_kwargs: {net_arch: [256, 256]}
  # Shorter training episodes than the registered 1,000 steps: more resets, more start states.
  env_kwargs: {max_episode_steps: 200}
  # A string, since Monitor needs a tuple: rl-zoo3 eval()s it.
  monitor_kwargs: dict(info_keywords=('is_success',))

KukaReach-v0:
  <<: *default
  # The native -d reward: the paper's hybrid reward learned slower in every measurement (docs/reward.md; with TD3:
  # docs/benchmarks.md, "Term by term (terms5_td3)"). To train
  # on it, add (the hover-trap-free shaping; zone_shaping: paper is eq. 10 as printed):
  #   env_wrapper: [{sb3_hybrid_ddpg.wrappers.HybridRewardWrapper: {zone_shaping: potential, gamma: 0.98}}]
  replay_buffer_class: importlib.import_module('sb3_hybrid_ddpg.buffers').RewardRankedReplayBuffer
  replay_buffer_kwargs: {priority_weight: 0.5, priority_fraction: 0.2, drop_fraction: 0.1}

KukaReachGoal-v0:
  <<: *default
  policy: MultiInputPolicy
  # DDPG + HER on the native -d reward, the peer measured in docs/benchmarks.md. With the hybrid reward
  # (env_wrapper as above), HER relabels with the wrapper's compute_reward: add copy_info_dict=True.
  replay_buffer_class: HerReplayBuffer
  replay_buffer_kwargs: "dict(goal_selection_strategy='future', n_sampled_goal=4)"
