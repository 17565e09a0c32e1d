# rl-zoo3 hyperparameters for sb3-hybrid-ddpg, also read by `python -m sb3_hybrid_ddpg train --algo ddpg`.
#   python -m rl_zoo3.train --algo ddpg --env KukaReach-v0 --gym-packages sb3_hybrid_ddpg \
#     --conf-file "$(python -m sb3_hybrid_ddpg hyperparams --algo ddpg)"
# rl-zoo3 eval()s replay_buffer_class strings in its own module, which imports importlib but not
# this package: importlib.import_module(...) is the form that resolves there (docs/training.md).
default: &default
  # 15k steps and learning rate 3e-4: measured in docs/benchmarks.md (lr_sweep): with the ranked buffer,
  # 94 % +- 8 % test success at 15k steps over 3 seeds, no collapse; 1e-3 collapsed in 1 of 3 seeds.
  n_timesteps: 15000
  policy: MlpPolicy
  gamma: 0.98
  learning_rate: 0.0003
  buffer_size: 100000
  batch_size: 256
  learning_starts: 1000
  tau: 0.005
  train_freq: 1
  gradient_steps: 1
  noise_type: normal
  noise_std: 0.2
  policy_kwargs: {net_arch: [256, 256]}
  # Shorter training episodes than the registered 1,000 steps: more resets, more start states.
  env_kwargs: {max_episode_steps: 200}
  # A string, since Monitor needs a tuple: rl-zoo3 eval()s it.
  monitor_kwargs: dict(info_keywords=('is_success',))

KukaReach-v0:
  <<: *default
  # [64, 64] at learning rate 1e-3 with a gradient step every 2nd env step (docs/benchmarks.md, "Training speed"):
  # speed_final3, 5 seeds, side by side with DDPG + HER on KukaReachGoal-v0: 95 % test success after a median 10,000
  # env steps and 32 s of training against HER's 131 s (0.25x); 99.9-100 % at 25k and 100 % at 50k in 5 of 5 seeds
  # (1,000 test episodes), no collapse. That HER is the KukaReachGoal-v0 entry below, [256, 256] at lr 3e-4: the
  # ratio is the configuration's, not the buffer's alone (HER at this entry's settings: issue #26,
  # benchmarks/studies/speed.sh). What a step costs per configuration: docs/benchmarks.md, step_cost_levers. Every
  # env step (train_freq 1) at 1e-3 collapsed on one seed of five after ~33k steps (speed_final); at 5e-4 it did not,
  # but took 0.59x HER's time; 2e-3 collapsed within 15k.
  n_timesteps: 25000
  policy_kwargs: {net_arch: [64, 64]}
  learning_rate: 0.001
  train_freq: 2
  # The native -d reward. The hybrid reward with the paper's constants learned far slower (40.4 % on 5 held-out seeds
  # at 15k steps against 97.0 % for this entry); with the tuned constants (preset kuka-tuned) it reached 99.4 %
  # +- 0.5 %, as good as this entry, and -d at the tuned gamma as well (99.8 %): docs/tuning_study.md. The tuned
  # hybrid reward (with its gamma and buffer constants) is an entry of its own: hyperparams/ddpg_kuka_tuned.yml.
  replay_buffer_class: importlib.import_module('sb3_hybrid_ddpg.buffers').RewardRankedReplayBuffer
  replay_buffer_kwargs: {priority_weight: 0.5, priority_fraction: 0.2, drop_fraction: 0.1}

KukaReachGoal-v0:
  <<: *default
  policy: MultiInputPolicy
  # DDPG + HER on the native -d reward, the peer measured in docs/benchmarks.md. With the hybrid reward
  # (env_wrapper as above), HER relabels with the wrapper's compute_reward: add copy_info_dict=True.
  replay_buffer_class: HerReplayBuffer
  replay_buffer_kwargs: "dict(goal_selection_strategy='future', n_sampled_goal=4)"
