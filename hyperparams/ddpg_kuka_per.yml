# Prioritized replay by TD error (PER, sb3_hybrid_ddpg.prioritized) with every other setting of the shipped
# KukaReach-v0 entry of ddpg.yml (tests/test_zoo.py checks that they are the same). Not a default: which replay to
# use where is issue #40's study (benchmarks/studies/replay.sh), its table in docs/buffer.md#which-replay. The callback
# makes rl-zoo3's stock DDPG prioritized (its critic loss weighted, its priorities written back):
#   python -m rl_zoo3.train --algo ddpg --env KukaReach-v0 --gym-packages sb3_hybrid_ddpg \
#     --conf-file "$(python -m sb3_hybrid_ddpg hyperparams)/ddpg_kuka_per.yml"
#   python -m sb3_hybrid_ddpg train --conf-file "$(python -m sb3_hybrid_ddpg hyperparams)/ddpg_kuka_per.yml" \
#     --buffer per
KukaReach-v0:
  n_timesteps: 25000
  policy: MlpPolicy
  gamma: 0.92
  learning_rate: 0.001
  buffer_size: 100000
  batch_size: 256
  learning_starts: 1000
  tau: 0.005
  train_freq: 2
  gradient_steps: 1
  noise_type: normal
  noise_std: 0.2
  policy_kwargs: {net_arch: [64, 64]}
  env_kwargs: {max_episode_steps: 200}
  monitor_kwargs: dict(info_keywords=('is_success',))
  replay_buffer_class: importlib.import_module('sb3_hybrid_ddpg.prioritized').PrioritizedReplayBuffer
  replay_buffer_kwargs: {alpha: 0.6, beta: 0.4, epsilon: 1.0e-6}
  callback: sb3_hybrid_ddpg.prioritized.PrioritizedReplay
