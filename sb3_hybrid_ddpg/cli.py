"""``python -m sb3_hybrid_ddpg train | evaluate``: the project's main job."""

from __future__ import annotations

import argparse
import json
import signal
import sys
from pathlib import Path
from typing import Any

import numpy as np
import torch
from stable_baselines3.common.callbacks import BaseCallback, CallbackList

from .training import (
    ALGOS,
    VARIANTS,
    build_model,
    default_callbacks,
    evaluate,
    load_hyperparams,
    make_env,
    reward_kwargs_of,
    save_json,
)

ENV_ID = "KukaReach-v0"
#: The variant the measurements support as default (docs/benchmarks.md): the ranked buffer on the native reward.
DEFAULT_VARIANT = "ranked"


class EpisodeLog(BaseCallback):
    """Keep (timesteps, success, return) of every finished training episode, for the learning curve."""

    def __init__(self) -> None:
        super().__init__()
        self.episodes: list[tuple[int, float, float]] = []

    def _on_step(self) -> bool:
        for info in self.locals["infos"]:
            if "episode" in info:
                self.episodes.append((self.num_timesteps, float(info.get("is_success", 0.0)), info["episode"]["r"]))
        return True


def plot_learning_curve(episodes: list[tuple[int, float, float]], path: Path, title: str) -> None:
    import matplotlib.pyplot as plt

    steps = np.array([e[0] for e in episodes])
    success = np.array([e[1] for e in episodes])
    window = max(1, min(20, len(success)))
    figure, axis = plt.subplots(figsize=(6, 3.5))
    if len(success):
        axis.plot(steps[window - 1 :], np.convolve(success, np.ones(window) / window, mode="valid"))
    axis.set_xlabel("env steps")
    axis.set_ylabel(f"training success rate ({window}-episode mean)")
    axis.set_ylim(-0.02, 1.02)
    axis.set_title(title)
    figure.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(figure)


def train(args: argparse.Namespace) -> dict[str, Any]:
    torch.set_num_threads(args.threads)
    out = Path(args.output_dir or f"runs/{args.algo}_{args.variant}_seed{args.seed}")
    out.mkdir(parents=True, exist_ok=True)
    hp = load_hyperparams(args.algo, ENV_ID)
    timesteps = args.timesteps if args.timesteps is not None else int(hp["n_timesteps"])
    env_kwargs = dict(hp.get("env_kwargs") or {})
    env = make_env(ENV_ID, args.variant, args.n_envs, args.seed, env_kwargs, reward_kwargs_of(hp))
    checkpoint, checkpoint_buffer = out / "checkpoint.zip", out / "checkpoint_replay_buffer.pkl"
    if args.resume:
        if not checkpoint.exists():
            raise SystemExit(f"--resume: no checkpoint at {checkpoint}")
        model = ALGOS[args.algo].load(checkpoint, env=env, tensorboard_log=str(out / "tb"))
        model.load_replay_buffer(checkpoint_buffer)
        remaining = max(0, timesteps - model.num_timesteps)
        print(f"resuming from {checkpoint} at {model.num_timesteps} steps, {remaining} to go")
    else:
        model = build_model(args.algo, env, args.variant, hp, seed=args.seed, tensorboard_log=str(out / "tb"))
        remaining = timesteps
    save_json(
        out / "run.json",
        {
            "algo": args.algo,
            "variant": args.variant,
            "seed": args.seed,
            "env_id": ENV_ID,
            "timesteps": timesteps,
            "n_envs": args.n_envs,
            "hyperparams": hp,
        },
    )
    episodes = EpisodeLog()
    episodes_file = out / "episodes.json"
    if args.resume and episodes_file.exists():
        episodes.episodes = [tuple(e) for e in json.loads(episodes_file.read_text())]
    try:
        model.learn(
            remaining,
            callback=CallbackList([*default_callbacks(), episodes]),
            progress_bar=args.progress_bar,
            reset_num_timesteps=not args.resume,
            tb_log_name="run",
        )
    except KeyboardInterrupt:
        model.save(checkpoint)
        model.save_replay_buffer(checkpoint_buffer)
        episodes_file.write_text(json.dumps(episodes.episodes))
        print(
            f"\ninterrupted at {model.num_timesteps} steps: checkpoint saved, continue with --resume "
            f"--output-dir {out}",
            file=sys.stderr,
        )
        raise SystemExit(130) from None
    finally:
        env.close()
    model.save(out / "model.zip")
    episodes_file.write_text(json.dumps(episodes.episodes))
    if args.save_replay_buffer:
        model.save_replay_buffer(out / "replay_buffer.pkl")
    plot_learning_curve(episodes.episodes, out / "learning_curve.png", f"{args.algo} {args.variant} seed {args.seed}")
    result = evaluate(model, ENV_ID, n_episodes=args.eval_episodes)
    save_json(out / "eval.json", result)
    print_result(result, out / "model.zip")
    return result


def print_result(result: dict[str, Any], model_path: Path) -> None:
    print(
        f"{model_path}: success rate {result['success_rate']:.1%} "
        f"(95% CI {result['success_ci_low']:.1%}-{result['success_ci_high']:.1%}) over {result['episodes']} test "
        f"episodes, mean episode length {result['mean_episode_length']:.1f} steps, "
        f"mean final distance {result['mean_final_distance'] * 100:.1f} cm"
    )


def evaluate_command(args: argparse.Namespace) -> dict[str, Any]:
    model_path = Path(args.model)
    run_file = model_path.parent / "run.json"
    algo = args.algo or (json.loads(run_file.read_text())["algo"] if run_file.exists() else "ddpg")
    model = ALGOS[algo].load(model_path)
    frames: list[np.ndarray] = []
    result = evaluate(
        model, ENV_ID, n_episodes=args.episodes, frames=frames, n_recorded=args.record_episodes if args.gif else 0
    )
    print_result(result, model_path)
    if args.gif:
        from PIL import Image

        images = [Image.fromarray(frame) for frame in frames[::2]]
        images[0].save(args.gif, save_all=True, append_images=images[1:], duration=66, loop=0)
        print(f"wrote {args.gif} ({len(images)} frames)")
    return result


def tune_command(args: argparse.Namespace) -> None:
    from .tuning import TuneConfig, plot_sweep, run_study, write_best

    torch.set_num_threads(args.threads)
    out = Path(args.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    config = TuneConfig(
        algo=args.algo,
        variant=args.variant,
        timesteps=args.timesteps,
        eval_every=args.eval_every,
        eval_episodes=args.eval_episodes,
        eval_max_episode_steps=args.eval_max_episode_steps,
        tune_learning_rates=args.tune_learning_rates,
        seed=args.seed,
        hyperparams=json.loads(args.hyperparams) if args.hyperparams else {},
    )
    try:
        study = run_study(
            config,
            args.n_trials,
            args.storage,
            args.study_name,
            args.sweep,
            args.sampler_seed,
            args.heartbeat_interval,
            args.grace_period,
        )
    except KeyboardInterrupt:
        print(f"\ninterrupted: run the same command to resume study {args.study_name!r}", file=sys.stderr)
        raise SystemExit(130) from None
    if args.sweep:
        plot_sweep(study, out / "sweep.png")
        print(f"wrote {out / 'sweep.png'}")
    if any(t.value is not None for t in study.trials):
        json_path, yaml_path = write_best(study, config, out)
        print(f"best trial {study.best_trial.number}: score {study.best_value:.4f}; wrote {json_path} and {yaml_path}")


def parser() -> argparse.ArgumentParser:
    main = argparse.ArgumentParser(prog="sb3-hybrid-ddpg", description=__doc__)
    commands = main.add_subparsers(dest="command", required=True)
    train_p = commands.add_parser("train", help=f"train on {ENV_ID} and evaluate")
    train_p.add_argument("--algo", choices=sorted(ALGOS), default="ddpg")
    train_p.add_argument(
        "--variant",
        choices=sorted(VARIANTS),
        default=DEFAULT_VARIANT,
        help="original: native reward, stock buffer; hybrid: paper reward; ranked: ranked buffer; "
        "paper: both; potential: hover-trap-free reward + ranked buffer",
    )
    train_p.add_argument("--timesteps", type=int, help="default: n_timesteps of hyperparams/<algo>.yml")
    train_p.add_argument("--seed", type=int, default=0)
    train_p.add_argument("--n-envs", type=int, default=1)
    train_p.add_argument("--output-dir", help="default: runs/<algo>_<variant>_seed<seed>")
    train_p.add_argument("--resume", action="store_true", help="continue from the Ctrl-C checkpoint in --output-dir")
    train_p.add_argument("--save-replay-buffer", action="store_true")
    train_p.add_argument("--eval-episodes", type=int, default=100)
    train_p.add_argument("--threads", type=int, default=1, help="torch threads")
    train_p.add_argument("--no-progress-bar", dest="progress_bar", action="store_false")
    eval_p = commands.add_parser("evaluate", help="deterministic test episodes of a saved model")
    eval_p.add_argument("model")
    eval_p.add_argument("--episodes", type=int, default=100)
    eval_p.add_argument("--algo", choices=sorted(ALGOS), help="default: from run.json beside the model")
    eval_p.add_argument("--gif", help="write a GIF of the first --record-episodes episodes")
    eval_p.add_argument("--record-episodes", type=int, default=3)
    tune_p = commands.add_parser("tune", help="Optuna study of the reward and buffer constants (paper 4.1)")
    tune_p.add_argument("--n-trials", type=int, default=20, help="finished trials the study should hold")
    tune_p.add_argument(
        "--storage",
        default="sqlite:///runs/tune.db",
        help="RDB URL (sqlite:///file.db, postgresql://...) or journal:<file>",
    )
    tune_p.add_argument("--study-name", default="kuka-reach")
    tune_p.add_argument("--sweep", action="store_true", help="the paper's one-at-a-time sweeps (GridSampler)")
    tune_p.add_argument("--algo", choices=sorted(ALGOS), default="ddpg")
    tune_p.add_argument("--variant", choices=["hybrid", "paper", "potential"], default="paper")
    tune_p.add_argument("--timesteps", type=int, default=10_000, help="env steps per trial")
    tune_p.add_argument("--eval-every", type=int, default=2_500)
    tune_p.add_argument("--eval-episodes", type=int, default=20)
    tune_p.add_argument("--eval-max-episode-steps", type=int, default=1000)
    tune_p.add_argument("--tune-learning-rates", action="store_true")
    tune_p.add_argument("--hyperparams", help="JSON overrides of the rl-zoo3 entry, e.g. '{\"batch_size\": 64}'")
    tune_p.add_argument("--seed", type=int, default=0, help="trial n trains with seed + n")
    tune_p.add_argument("--sampler-seed", type=int)
    tune_p.add_argument("--output-dir", default="runs/tune")
    tune_p.add_argument("--heartbeat-interval", type=int, default=30, help="seconds (RDB storages)")
    tune_p.add_argument(
        "--grace-period",
        type=int,
        default=120,
        help="seconds without heartbeat after which a worker's trial is failed and retried",
    )
    tune_p.add_argument("--threads", type=int, default=1)
    return main


def main(argv: list[str] | None = None) -> None:
    args = parser().parse_args(argv)
    # A process started in the background of a non-interactive shell inherits SIGINT ignored;
    # Ctrl-C (and `kill -INT`) must still save the checkpoint or stop the study cleanly.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    commands = {"train": train, "evaluate": evaluate_command, "tune": tune_command}
    commands[args.command](args)
