"""``tune``: an Optuna study of the reward and buffer constants (:mod:`sb3_hybrid_ddpg.tuning`)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..config import load_hyperparams, resolve_env_id
from .common import (
    UsageError,
    exit_status,
    import_packages,
    json_argument,
    require_extra,
    stopped_by,
    use_backend,
    warn_learning_starts,
    writable_folder,
)

DEFAULT_STORAGE = "sqlite:///runs/tune.db"


def tune_command(args: argparse.Namespace) -> None:
    require_extra("tune", "tune")
    from ..plots import plot_sweep
    from ..storage import make_storage
    from ..trials import TuneConfig, check_config
    from ..tuning import run_study, write_best

    use_backend(args.backend, args.threads)
    import_packages(args.gym_packages)
    hyperparams = json_argument("--hyperparams", args.hyperparams)
    config = TuneConfig(
        algo=args.algo,
        env_id=resolve_env_id(args.env),
        variant=args.variant,
        timesteps=args.timesteps,
        eval_every=args.eval_every,
        eval_episodes=args.eval_episodes,
        eval_max_episode_steps=args.eval_max_episode_steps,
        tune_learning_rates=args.tune_learning_rates,
        seed=args.seed,
        seeds_per_trial=args.seeds_per_trial,
        hyperparams=hyperparams or {},
        backend=args.backend,
    )
    if args.sweep and args.sampler is not None:
        raise UsageError(
            f"--sampler {args.sampler}: a --sweep runs every value of its grid (GridSampler); leave it out"
        )
    if args.grace_period <= args.heartbeat_interval:  # other workers would fail trials that are alive
        raise UsageError(
            f"--grace-period {args.grace_period} must be longer than --heartbeat-interval {args.heartbeat_interval}: "
            "a live trial beats once per interval"
        )
    writable_folder("--output-dir", Path(args.output_dir))
    check_config(config)  # before the storage: a refused study leaves no database behind
    warn_learning_starts(config.timesteps, {**load_hyperparams(config.algo, config.env_id), **config.hyperparams})
    if args.storage == DEFAULT_STORAGE:  # the default works from any folder: its runs/ is made here
        Path("runs").mkdir(exist_ok=True)
    storage = make_storage(args.storage, args.heartbeat_interval, args.grace_period)
    out = Path(args.output_dir)
    try:
        study = run_study(
            config,
            args.n_trials,
            storage,
            args.study_name,
            args.sweep,
            args.sampler_seed,
            sampler_name=args.sampler or "tpe",
        )
    except KeyboardInterrupt as stop:
        print(f"\n{stopped_by(stop)}: run the same command to resume study {args.study_name!r}", file=sys.stderr)
        raise SystemExit(exit_status(stop)) from None
    out.mkdir(parents=True, exist_ok=True)
    if args.sweep:
        plot_sweep(study, out / "sweep.png")
        print(f"wrote {out / 'sweep.png'}")
    if any(t.value is not None for t in study.trials):
        json_path, yaml_path = write_best(study, config, out)
        print(f"best trial {study.best_trial.number}: score {study.best_value:.4f}; wrote {json_path} and {yaml_path}")
