"""``python -m sb3_hybrid_ddpg train | evaluate``: the project's main job."""

from __future__ import annotations

import argparse
import json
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
#: The variant the measurements support as default (docs/benchmarks.md).
DEFAULT_VARIANT = "potential"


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
    smoothed = np.convolve(success, np.ones(window) / window, mode="valid")
    figure, axis = plt.subplots(figsize=(6, 3.5))
    axis.plot(steps[window - 1 :], smoothed)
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
        print(
            f"\ninterrupted at {model.num_timesteps} steps: checkpoint saved, continue with --resume "
            f"--output-dir {out}",
            file=sys.stderr,
        )
        raise SystemExit(130) from None
    finally:
        env.close()
    model.save(out / "model.zip")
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
    return main


def main(argv: list[str] | None = None) -> None:
    args = parser().parse_args(argv)
    if args.command == "train":
        train(args)
    else:
        evaluate_command(args)
