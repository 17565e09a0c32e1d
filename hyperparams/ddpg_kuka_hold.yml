# Reach and hold (issue #44): the shipped KukaReach-v0 entry (hyperparams/ddpg.yml) made to stop at the target and
# stay there, for an arm in the world. What it changes, each chosen by one-seed pilots (issue #44's closing note), the
# entry then measured on 10 held-out seeds on the robustness grid (docs/robustness.md, "The reach-and-hold goal"):
# - episodes that reaching the target does not end (end_on_success: false): holding is rewarded on every step;
# - Cartesian control in 5 mm steps (control_mode: ee, max_ee_step: 0.005) instead of joint steps of 0.05 rad;
# - observations normalised (normalize: VecNormalize's running mean and variance, frozen at test and folded into the
#   exported actor): the target-minus-end-effector entries are centimetres among joint angles of radians;
# - the reward -d with a squared-action cost (the hybrid reward's distance term and r5 only), for a policy that comes
#   to rest instead of dithering at the action bound.
# Tests/test_zoo.py checks that this entry is the robustness study's method HOLD_METHOD. Train it with the hybrid
# reward and the ranked buffer (variant paper: its zone, direction and sparse terms are off here):
#   python -m sb3_hybrid_ddpg train --conf-file "$(python -m sb3_hybrid_ddpg hyperparams)/ddpg_kuka_hold.yml" \
#     --variant paper
#   python -m rl_zoo3.train --algo ddpg --env KukaReach-v0 --gym-packages sb3_hybrid_ddpg \
#     --conf-file "$(python -m sb3_hybrid_ddpg hyperparams)/ddpg_kuka_hold.yml"
# Test it as the robustness grid does: python -m sb3_hybrid_ddpg evaluate RUN --hold 1 --hold-radius 0.02 \
#   --max-episode-steps 150 --env-kwargs '{"arm_preset": "realistic"}'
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
  env_kwargs: {max_episode_steps: 200, control_mode: ee, max_ee_step: 0.005, end_on_success: false}
  normalize: "{'norm_obs': True, 'norm_reward': False}"
  monitor_kwargs: dict(info_keywords=('is_success',))
  env_wrapper:
    - sb3_hybrid_ddpg.wrappers.HybridRewardWrapper:
        use_sparse: false
        use_direction: false
        use_zone: false
        action_cost: 0.02
  replay_buffer_class: importlib.import_module('sb3_hybrid_ddpg.buffers').RewardRankedReplayBuffer
  replay_buffer_kwargs: {priority_weight: 0.71298898, priority_fraction: 0.30187264, drop_fraction: 0.00627799}
