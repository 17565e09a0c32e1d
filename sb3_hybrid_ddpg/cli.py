"""``python -m sb3_hybrid_ddpg train | evaluate | tune | export | hyperparams``: the parser and the stop signals;
each command is a module of :mod:`sb3_hybrid_ddpg.commands`."""

from __future__ import annotations

import argparse
import functools
import math
import os
import signal
import sys
from collections.abc import Callable
from typing import Any, NoReturn

import gymnasium as gym

from . import __version__
from .callbacks import StopAtStep
from .commands.common import DEFAULT_ENV, Stopped, UsageError, exit_status, one_line, stopped_by
from .commands.evaluate import evaluate_command
from .commands.export import export_command
from .commands.train import hyperparams_command, train_command
from .commands.tune import DEFAULT_STORAGE, tune_command
from .config import ALGOS, BACKENDS, BUFFER_KINDS, DEFAULT_VARIANT, REWARDS, VARIANTS
from .rundir import RunError
from .runs import DEFAULT_CHECKPOINT_EVERY

DESCRIPTION = (
    "The improved DDPG of Dong et al. (2023) for Stable-Baselines3. 'train' trains DDPG (or TD3, SAC) with the "
    "paper's parts and evaluates it, 'evaluate' runs test episodes of a saved model, 'tune' runs an Optuna study "
    "of the reward and buffer constants. Run 'COMMAND --help' for each command's options."
)


class OneLineParser(argparse.ArgumentParser):
    """argparse, with a bad argument reported in one line (the usage block stays behind ``--help``)."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see --help)\n")


class DefaultsFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """argparse's defaults in the help, except where there is none to show: None, an on/off flag, or a help text
    that says its default itself."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        flag = isinstance(action, (argparse._StoreTrueAction, argparse._StoreFalseAction))
        if action.default is None or flag or "default:" in text:
            return text
        return super()._get_help_string(action) or text


def positive_int(text: str, low: int = 1, high: int | None = None) -> int:
    allowed = f">= {low}" if high is None else f"from {low} to {high}"
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer {allowed}, got {text!r}") from None
    if value < low or (high is not None and value > high):
        raise argparse.ArgumentTypeError(f"must be an integer {allowed}, got {value}")
    return value


def positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number > 0, got {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text}")
    return value


def bounded(high: int, low: int = 1) -> Callable[[str], int]:
    """An argparse type: an integer from ``low`` to ``high``."""
    return functools.partial(positive_int, low=low, high=high)


#: NumPy's seeds (and so SB3's ``set_random_seed``) are 32-bit: 2**32 and above fail deep inside.
seed_int = bounded(2**32 - 1, low=0)


#: Far beyond any run on one machine (years of env steps), far below where counters overflow.
MAX_TIMESTEPS = 10**10


#: SB3's DummyVecEnv steps its envs one after the other in one process: more envs add memory (a PyBullet client
#: each), not speed; past this a typo (1000) grows until the kernel kills it.
MAX_ENVS = 64


MAX_THREADS = os.cpu_count() or 1


def non_empty(text: str) -> str:
    """A path argument: an empty one would mean the default or nothing, never what was typed."""
    if not text.strip():
        raise argparse.ArgumentTypeError("must not be empty")
    return text


def parser() -> argparse.ArgumentParser:
    formatter = DefaultsFormatter
    main = OneLineParser(prog="sb3-hybrid-ddpg", description=DESCRIPTION, formatter_class=formatter)
    main.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    commands = main.add_subparsers(
        dest="command", required=True, metavar="{train,evaluate,tune,export,hyperparams}", parser_class=OneLineParser
    )
    train_p = commands.add_parser(
        "train",
        help="train and evaluate",
        description="Train a stock SB3 algorithm with the paper's parts, checkpointing as it goes, then evaluate it.",
        formatter_class=formatter,
    )
    train_p.add_argument("--algo", choices=sorted(ALGOS), default="ddpg", help="stock SB3 algorithm")
    train_p.add_argument("--backend", choices=BACKENDS, default="sb3", help="sbx: SBX's algorithm (JAX; the sbx extra)")
    train_p.add_argument("--env", default=DEFAULT_ENV, help="registered Gymnasium id")
    train_p.add_argument("--gym-packages", nargs="+", default=[], help="modules to import that register --env")
    train_p.add_argument(
        "--variant",
        choices=sorted(VARIANTS),
        help="a name for a reward and a buffer: original: native, sb3; hybrid: hybrid, sb3; ranked: native, ranked; "
        "paper: hybrid, ranked; potential: hybrid-potential, ranked; hybrid_potential: hybrid-potential, sb3 "
        f"(default: {DEFAULT_VARIANT}; or name the axes with --reward and --buffer)",
    )
    train_p.add_argument(
        "--reward",
        choices=list(REWARDS),
        help="native: the env's own; hybrid: the paper's eq. 6-11; hybrid-potential: its zone bonuses as "
        "potential-based shaping, free of the hover trap (default: the variant's)",
    )
    train_p.add_argument(
        "--buffer",
        choices=list(BUFFER_KINDS),
        help="sb3: SB3's buffer; ranked: the paper's two pools (with --her: SB3's HER buffer or the episode-ranked "
        "one); per: prioritized replay by TD error (with --her: prioritized HER), the algorithm made prioritized "
        "(default: the variant's)",
    )
    train_p.add_argument(
        "--her",
        action="store_true",
        help="HER (goal-conditioned envs): SB3's HerReplayBuffer, or EpisodeRankedHerReplayBuffer for a ranked variant",
    )
    train_p.add_argument(
        "--timesteps", type=bounded(MAX_TIMESTEPS), help="env steps (default: n_timesteps of the YAML entry)"
    )
    train_p.add_argument("--seed", type=seed_int, default=0, help="seed of the algorithm and the training envs")
    train_p.add_argument(
        "--n-envs", type=bounded(MAX_ENVS), default=1, help="training envs side by side (in one process)"
    )
    train_p.add_argument(
        "--conf-file",
        help="an rl-zoo3 YAML file whose --env entry to train (default: the shipped hyperparams/<algo>.yml)",
    )
    train_p.add_argument("--hyperparams", help="JSON overrides of the YAML entry, e.g. '{\"batch_size\": 64}'")
    train_p.add_argument(
        "--output-dir", type=non_empty, help="run folder (default: runs/<algo>/<env>_<variant>_seed<seed>)"
    )
    train_p.add_argument("--resume", action="store_true", help="continue the run in --output-dir from its checkpoint")
    train_p.add_argument(
        "--overwrite",
        action="store_true",
        help="replace the run in --output-dir (only a folder that holds a run of this package and nothing else)",
    )
    train_p.add_argument(
        "--checkpoint-every", type=positive_int, default=DEFAULT_CHECKPOINT_EVERY, help="env steps between checkpoints"
    )
    train_p.add_argument("--save-replay-buffer", action="store_true", help="keep replay_buffer.pkl beside model.zip")
    train_p.add_argument("--eval-episodes", type=positive_int, default=100, help="test episodes after training")
    train_p.add_argument("--threads", type=bounded(MAX_THREADS), default=1, help="torch threads (at most the cores)")
    train_p.add_argument("--no-progress-bar", dest="progress_bar", action="store_false", help="no progress bar")
    eval_p = commands.add_parser(
        "evaluate",
        help="test episodes of a saved model",
        description="Deterministic test episodes of a saved model.",
        formatter_class=formatter,
    )
    eval_p.add_argument("model", help="model.zip of a run, or its run folder")
    eval_p.add_argument("--episodes", type=positive_int, default=100, help="deterministic test episodes")
    eval_p.add_argument("--env", help="registered Gymnasium id (default: run.json's env beside the model)")
    eval_p.add_argument("--gym-packages", nargs="+", default=[], help="modules to import that register --env")
    eval_p.add_argument("--algo", choices=sorted(ALGOS), help="default: run.json's algo beside the model")
    eval_p.add_argument("--backend", choices=BACKENDS, help="default: run.json's backend beside the model, else sb3")
    eval_p.add_argument("--gif", type=non_empty, help="write a GIF of the first --record-episodes episodes here (.gif)")
    eval_p.add_argument(
        "--record-episodes", type=positive_int, help="whole episodes in the GIF (default: 4, at most --episodes)"
    )
    eval_p.add_argument("--gif-max-steps", type=positive_int, default=200, help="step limit of a GIF episode")
    eval_p.add_argument(
        "--env-kwargs",
        help="JSON keywords of the test env, over those the run trained with (run.json's env_kwargs but its episode "
        'limit), e.g. the sensor model: \'{"target_noise": 0.005, "action_latency": 1}\'',
    )
    eval_p.add_argument("--max-episode-steps", type=positive_int, help="test episode step limit (default: the env's)")
    eval_p.add_argument(
        "--hold",
        type=positive_float,
        metavar="SECONDS",
        help="reach and hold: test episodes run on after the target is reached (end_on_success=false), and each "
        "counts as held if it ends with SECONDS within --hold-radius",
    )
    eval_p.add_argument(
        "--hold-radius", type=positive_float, metavar="METRES", help="radius of --hold (default: the success radius)"
    )
    eval_p.add_argument(
        "--plot", type=non_empty, help="write the error over time and the final-error distribution here (.png)"
    )
    eval_p.add_argument(
        "--json", type=non_empty, help="write the figures and each test episode's here (.json, as eval.json)"
    )
    tune_p = commands.add_parser(
        "tune",
        help="Optuna study of the reward and buffer constants (paper 4.1)",
        formatter_class=formatter,
        description="An Optuna study of the reward and buffer constants; run the same command on more machines "
        "with one shared --storage to run it in parallel.",
    )
    tune_p.add_argument("--n-trials", type=positive_int, default=20, help="finished trials the study should hold")
    tune_p.add_argument(
        "--storage",
        default=DEFAULT_STORAGE,
        help="RDB URL (sqlite:///file.db, postgresql://user:password@host/db) or journal:<file>",
    )
    tune_p.add_argument("--study-name", default="kuka-reach", help="Optuna study name in --storage")
    tune_p.add_argument("--sweep", action="store_true", help="the paper's one-at-a-time sweeps (GridSampler)")
    tune_p.add_argument("--algo", choices=sorted(ALGOS), default="ddpg", help="stock SB3 algorithm")
    tune_p.add_argument("--backend", choices=BACKENDS, default="sb3", help="sbx: SBX's algorithm (JAX; the sbx extra)")
    tune_p.add_argument("--env", default=DEFAULT_ENV, help="registered Gymnasium id")
    tune_p.add_argument("--gym-packages", nargs="+", default=[], help="modules to import that register --env")
    tune_p.add_argument(
        "--variant",
        choices=[v for v, spec in VARIANTS.items() if spec["zone_shaping"]],
        # The study's variant (docs/tuning_study.md, held-out section).
        default="potential",
        help="the reward and buffer tuned (default: potential, the reward-constant study's)",
    )
    tune_p.add_argument("--timesteps", type=bounded(MAX_TIMESTEPS), default=10_000, help="env steps per trial")
    tune_p.add_argument("--eval-every", type=positive_int, default=2_500, help="env steps between evaluations")
    tune_p.add_argument("--eval-episodes", type=positive_int, default=20, help="test episodes per evaluation")
    tune_p.add_argument("--eval-max-episode-steps", type=positive_int, default=1000, help="test episode step limit")
    tune_p.add_argument("--tune-learning-rates", action="store_true", help="also sample the learning rate")
    tune_p.add_argument("--hyperparams", help="JSON overrides of the YAML entry, e.g. '{\"batch_size\": 64}'")
    tune_p.add_argument(
        "--seed", type=seed_int, default=0, help="trial n trains seeds from seed + n * --seeds-per-trial"
    )
    tune_p.add_argument(
        "--seeds-per-trial", type=positive_int, default=1, help="seeds a trial trains; it scores their mean"
    )
    tune_p.add_argument(
        "--sampler", choices=["tpe", "random"], help="Optuna sampler (default: tpe; a --sweep runs its own grid)"
    )
    tune_p.add_argument("--sampler-seed", type=seed_int, help="seed of the Optuna sampler")
    tune_p.add_argument("--output-dir", type=non_empty, default="runs/tune", help="where the best trial and plots go")
    tune_p.add_argument("--heartbeat-interval", type=positive_int, default=30, help="seconds (RDB storages)")
    tune_p.add_argument(
        "--grace-period",
        type=positive_int,
        default=120,
        help="seconds without heartbeat after which a worker's trial is failed and retried",
    )
    tune_p.add_argument("--threads", type=bounded(MAX_THREADS), default=1, help="torch threads (at most the cores)")
    export_p = commands.add_parser(
        "export",
        help="the trained actor as ONNX (pip install 'sb3-hybrid-ddpg[export]')",
        description="Write a model's deterministic actor as an ONNX graph (observation in, env action out, as "
        "predict(obs, deterministic=True) gives it) and check it against predict on 1000 observations.",
        formatter_class=formatter,
    )
    export_p.add_argument("model", help="model.zip of a run, or its run folder")
    export_p.add_argument("--format", choices=["onnx"], default="onnx", help="the file format")
    export_p.add_argument("--output", type=non_empty, help="the .onnx file (default: actor.onnx beside the model)")
    export_p.add_argument("--overwrite", action="store_true", help="replace --output if it exists")
    export_p.add_argument("--algo", choices=sorted(ALGOS), help="default: run.json's algo beside the model")
    export_p.add_argument("--env", help="registered Gymnasium id (default: run.json's env beside the model)")
    hyper_p = commands.add_parser(
        "hyperparams",
        help="print where the installed rl-zoo3 YAML files are (for rl_zoo3.train --conf-file)",
        description="Print the folder of the shipped rl-zoo3 hyperparameter files, or with --algo the file's path: "
        "python -m rl_zoo3.train --algo ddpg --env KukaReach-v0 --gym-packages sb3_hybrid_ddpg "
        "--conf-file $(python -m sb3_hybrid_ddpg hyperparams --algo ddpg)",
        formatter_class=formatter,
    )
    hyper_p.add_argument("--algo", help="the algorithm whose file to print (ddpg, td3, sac, tqc)")
    return main


def _stop(signum: int, frame: Any) -> None:
    # One stop: a second signal while the checkpoint is written (docker stop's grace period) must not cut it short.
    for name in STOP_SIGNALS:
        signal.signal(name, signal.SIG_IGN)  # (restored when main returns)
    stop = Stopped(signum) if signum != signal.SIGINT else KeyboardInterrupt()
    if not StopAtStep.hand_over(stop):  # while a model trains or a study runs: raised at a safe point
        raise stop


#: The signals that stop a command cleanly: a run writes its checkpoint, a study queues its running trial again.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


def main(argv: list[str] | None = None) -> None:
    command_line = parser()
    args = command_line.parse_args(argv)
    # A process started in the background of a non-interactive shell inherits SIGINT ignored;
    # Ctrl-C (and `kill -INT`) must still save the checkpoint or stop the study cleanly, and so must SIGTERM.
    # SIGHUP ignored stays ignored: that is what nohup asked for.
    stops = [n for n in STOP_SIGNALS if n != signal.SIGHUP or signal.getsignal(n) is not signal.SIG_IGN]
    previous = {number: signal.signal(number, _stop) for number in stops}
    commands = {
        "train": train_command,
        "evaluate": evaluate_command,
        "tune": tune_command,
        "export": export_command,
        "hyperparams": hyperparams_command,
    }
    try:
        commands[args.command](args)
    except KeyboardInterrupt as stop:  # evaluate, hyperparams: nothing to save
        print(f"\n{stopped_by(stop)}", file=sys.stderr)
        raise SystemExit(exit_status(stop)) from None
    except (UsageError, ValueError, TypeError, LookupError, gym.error.Error) as error:
        # Bad arguments, combinations the library refuses, unknown env ids (gymnasium's errors): exit status 2.
        command_line.exit(2, f"{command_line.prog} {args.command}: error: {one_line(error)}\n")
    except (RunError, OSError) as error:
        command_line.exit(1, f"{command_line.prog} {args.command}: error: {one_line(error)}\n")
    finally:  # in-process callers (tests, notebooks) get their handlers back
        for number, handler in previous.items():
            signal.signal(number, handler)
