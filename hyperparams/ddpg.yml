# rl-zoo3 hyperparameters for sb3-hybrid-ddpg, also read by `python -m sb3_hybrid_ddpg train --algo ddpg`.
#   python -m rl_zoo3.train --algo ddpg --env KukaReach-v0 --gym-packages sb3_hybrid_ddpg \
#     --conf-file "$(python -m sb3_hybrid_ddpg hyperparams --algo ddpg)"
# rl-zoo3 eval()s replay_buffer_class strings in its own module, which imports importlib but not
# this package: importlib.import_module(...) is the form that resolves there (docs/training.md).
default: &default
  # 15k steps and learning rate 3e-4 for the [256, 256] networks: docs/benchmarks.md, "Ablation (lr_sweep)".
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

KukaReach-v0: &kuka_reach
  <<: *default
  # [64, 64] at learning rate 1e-3 with a gradient step every 2nd env step, chosen by the screens of
  # docs/benchmarks.md, "Training speed (screens)"; against DDPG + HER, TD3 + HER and SAC + HER at matched and tuned
  # settings on held-out seeds: "Against the strongest peer (speed_matched)"; what a step costs: "step_cost_levers".
  # A gradient step every env step (train_freq 1) at 1e-3 collapsed in some seeds over 50k steps ("speed_final").
  # Status (speed_matched): fewer training seconds to 95 % test success than every DDPG + HER configuration there,
  # more env steps than DDPG + HER and TD3 + HER at their best settings.
  n_timesteps: 25000
  policy_kwargs: {net_arch: [64, 64]}
  learning_rate: 0.001
  train_freq: 2
  # gamma and the buffer constants of the reward-constant study's best trial (hyperparams/ddpg_kuka_tuned.yml, to the
  # digits measured): against gamma 0.98 with the buffer's default constants on 10 held-out seeds side by side, and
  # chosen by the rule fixed before those runs (issue #22): docs/benchmarks.md, "Against the strongest peer
  # (speed_matched)".
  gamma: 0.92
  # The native -d reward. The hybrid reward with the paper's constants learned far slower on held-out seeds; with the
  # tuned constants (preset kuka-tuned) it was as good as this entry, and -d at the tuned gamma as well
  # (docs/tuning_study.md, "Held-out seeds"). The tuned hybrid reward (with its gamma and buffer constants) is an
  # entry of its own: hyperparams/ddpg_kuka_tuned.yml.
  replay_buffer_class: importlib.import_module('sb3_hybrid_ddpg.buffers').RewardRankedReplayBuffer
  replay_buffer_kwargs: {priority_weight: 0.71298898, priority_fraction: 0.30187264, drop_fraction: 0.00627799}

KukaReachGoal-v0: &kuka_reach_goal
  <<: *default
  policy: MultiInputPolicy
  # DDPG + HER on the native -d reward, the peer measured in docs/benchmarks.md. With the hybrid reward
  # (env_wrapper as above), HER relabels with the wrapper's compute_reward: add copy_info_dict=True.
  replay_buffer_class: HerReplayBuffer
  replay_buffer_kwargs: "dict(goal_selection_strategy='future', n_sampled_goal=4)"

# The other arms of issue #39 take the Kuka's entries unchanged: untuned, the KukaReach-v0 entry reached 95 % test
# success on them in the study of docs/env.md, "Do the shipped entries transfer?" (benchmarks/studies/arms.sh).
FrankaReach-v0: *kuka_reach
XArm6Reach-v0: *kuka_reach
FrankaReachGoal-v0: *kuka_reach_goal
XArm6ReachGoal-v0: *kuka_reach_goal
