# The hybrid reward with the tuned constants (preset kuka-tuned), with its gamma and buffer constants: the best
# trial of the reward-constant study's random-search arm, as `tune` wrote it (docs/tuning_study.md; held out on 5 new
# seeds there). This file is that output, copied: tests/test_zoo.py checks it equals
# benchmarks/results/tune_study/random/best_ddpg.yml and trains it. Train it with the potential-shaping variant:
#   python -m sb3_hybrid_ddpg train --conf-file "$(python -m sb3_hybrid_ddpg hyperparams)/ddpg_kuka_tuned.yml" \
#     --variant potential
#   python -m rl_zoo3.train --algo ddpg --env KukaReach-v0 --gym-packages sb3_hybrid_ddpg \
#     --conf-file "$(python -m sb3_hybrid_ddpg hyperparams)/ddpg_kuka_tuned.yml"
# Best trial 14 of study 'random' (score 0.9799).
KukaReach-v0:
  n_timesteps: 25000
  policy: MlpPolicy
  gamma: 0.920313840474707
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
    priority_weight: 0.7129889803826767
    priority_fraction: 0.3018726419243641
    drop_fraction: 0.006277990079557927
  env_wrapper:
  - sb3_hybrid_ddpg.wrappers.HybridRewardWrapper:
      sparse_reward: 1.8746079363320118
      direction_reward: 0.00015127009113209103
      zone1_reward: 0.6067172787036867
      zone2_reward: 0.8910375708952345
      zone2_radius: 0.057812011699520945
      zone1_radius: 0.08286118977437396
      gamma: 0.920313840474707
      zone_shaping: potential
  replay_buffer_class: importlib.import_module('sb3_hybrid_ddpg.buffers').RewardRankedReplayBuffer
