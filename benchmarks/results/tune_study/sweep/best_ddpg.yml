# Best trial 1 of study 'sweep' (score 0.8497).
KukaReach-v0:
  n_timesteps: 25000
  policy: MlpPolicy
  gamma: 0.98
  learning_rate: 0.001
  buffer_size: 100000
  batch_size: 256
  learning_starts: 1000
  tau: 0.005
  train_freq: 2
  gradient_steps: 1
  noise_type: normal
  noise_std: 0.2
  policy_kwargs:
    net_arch:
    - 64
    - 64
  env_kwargs:
    max_episode_steps: 200
  monitor_kwargs: dict(info_keywords=('is_success',))
  replay_buffer_kwargs:
    priority_weight: 0.5
    priority_fraction: 0.2
    drop_fraction: 0.1
  env_wrapper:
  - sb3_hybrid_ddpg.wrappers.HybridRewardWrapper:
      sparse_reward: 20.0
      zone_shaping: paper
  replay_buffer_class: importlib.import_module('sb3_hybrid_ddpg.buffers').RewardRankedReplayBuffer
