site_name: sb3-hybrid-ddpg
docs_dir: docs
strict: true
nav:
  - Home: index.md
  - KukaReach env: env.md
  - Hybrid reward: reward.md
  - Ranked replay buffer: buffer.md
  - Training and rl-zoo3: training.md
  - Tuning with Optuna: tuning.md
  - The reward-constant study: tuning_study.md
  - Benchmarks: benchmarks.md
  - Beyond the paper's task: generalization.md
  - Packaging: packaging.md
validation:
  links:
    absolute_links: ignore
    unrecognized_links: warn
