site_name: sb3-hybrid-ddpg
docs_dir: docs
strict: true
# Fragments written by `python -m benchmarks.pages`, included into the pages (pymdownx.snippets), not pages themselves.
exclude_docs: |
  generated/
nav:
  - Home: index.md
  - Install: install.md
  - KukaReach env: env.md
  - Hybrid reward: reward.md
  - Ranked replay buffer: buffer.md
  - Prioritized replay: prioritized.md
  - SBX (JAX): sbx.md
  - Training and rl-zoo3: training.md
  - Tuning with Optuna: tuning.md
  - The reward-constant study: tuning_study.md
  - Benchmarks: benchmarks.md
  - Beyond the paper's task: generalization.md
  - Running a study: grid.md
  - Reading the tables: reading.md
  - Robustness: robustness.md
  - Export and control loop: export.md
  - Packaging: packaging.md
  - API reference: api.md
markdown_extensions:
  - pymdownx.snippets:
      base_path: [docs]
      check_paths: true
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: sphinx
            show_source: false
            show_root_heading: true
            heading_level: 3
            members_order: source
            filters: ["!^_"]
validation:
  links:
    absolute_links: ignore
    unrecognized_links: warn
