# Best trial 15 of study 'tpe' (score 0.9999).
KukaReach-v0:
  n_timesteps: 25000
  policy: MlpPolicy
  gamma: 0.9229935428657378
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
    priority_weight: 0.23796236554330075
    priority_fraction: 0.18956361325886237
    drop_fraction: 0.19227028294211532
  env_wrapper:
  - sb3_hybrid_ddpg.wrappers.HybridRewardWrapper:
      sparse_reward: 3.790219648213873
      direction_reward: 0.07282304439583409
      zone1_reward: 0.6171142162542178
      zone2_reward: 11.288214841028871
      zone2_radius: 0.04447644717113132
      zone1_radius: 0.13630940235034367
      gamma: 0.9229935428657378
      zone_shaping: potential
  replay_buffer_class: importlib.import_module('sb3_hybrid_ddpg.buffers').RewardRankedReplayBuffer
