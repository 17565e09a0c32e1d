"""rl-zoo3 hyperparameter files, installed as ``sb3_hybrid_ddpg.hyperparams`` (data only)."""
