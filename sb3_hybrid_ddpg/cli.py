"""``python -m sb3_hybrid_ddpg train | evaluate | tune``: a thin shell over :mod:`sb3_hybrid_ddpg.runs`."""

from __future__ import annotations

import argparse
import functools
import importlib
import importlib.util
import json
import math
import os
import signal
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, NoReturn

import gymnasium as gym
import yaml

from . import __version__
from .callbacks import StopAtStep
from .config import (
    ALGOS,
    BACKENDS,
    BUFFER_KINDS,
    NORMALIZATION,
    REWARDS,
    VARIANTS,
    load_hyperparams,
    resolve_env_id,
    variant_of,
)
from .envs.quiet import quiet_output
from .evaluation import Arm, evaluate, load_model
from .factory import make_env
from .plots import plot_test_episodes, record_gif
from .rundir import save_json
from .runs import DEFAULT_CHECKPOINT_EVERY, RunError, RunExistsError, has_checkpoint, is_finished, train_run

DEFAULT_ENV = "KukaReach-v0"
DEFAULT_STORAGE = "sqlite:///runs/tune.db"
#: The variant the measurements support as default (docs/benchmarks.md): the ranked buffer on the native reward.
DEFAULT_VARIANT = "ranked"
DESCRIPTION = (
    "The improved DDPG of Dong et al. (2023) for Stable-Baselines3. 'train' trains DDPG (or TD3, SAC) with the "
    "paper's parts and evaluates it, 'evaluate' runs test episodes of a saved model, 'tune' runs an Optuna study "
    "of the reward and buffer constants. Run 'COMMAND --help' for each command's options."
)


class UsageError(ValueError):
    """A bad argument: one line on stderr and exit status 2."""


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


def default_output_dir(algo: str, env_id: str, variant: str, seed: int) -> Path:
    """rl-zoo3's layout (``<folder>/<algo>/<env id>_...``), so its plot scripts find the run: ``-f runs``."""
    return Path("runs") / algo / f"{env_id}_{variant}_seed{seed}"


def import_packages(names: list[str]) -> None:
    """``--gym-packages``: import the modules that register the env ids (rl-zoo3's option of the same name)."""
    for name in names:
        try:
            importlib.import_module(name)
        except ImportError as error:
            raise UsageError(f"--gym-packages: cannot import {name!r} ({error})") from error


#: The modules each extra brings (pyproject.toml), checked before a command that needs them starts.
EXTRAS = {
    "extra": ("tensorboard", "matplotlib", "tqdm", "rich"),
    "tune": ("optuna", "matplotlib"),
    "export": ("onnx", "onnxruntime"),
    "sbx": ("sbx", "jax"),
}


def require_extra(what: str, extra: str) -> None:
    """One line naming the extra to install when a module of ``extra`` is missing (exit status 2)."""
    missing = [name for name in EXTRAS[extra] if importlib.util.find_spec(name) is None]
    if missing:
        raise UsageError(f"{what} needs {', '.join(missing)}: pip install 'sb3-hybrid-ddpg[{extra}]'")


def use_backend(backend: str, threads: int | None) -> None:
    """``--backend``'s extra checked, and ``--threads`` applied to it: torch's threads, and JAX's where it is SBX (its
    CPU client reads ``XLA_FLAGS`` once, at the first computation; a user's own ``XLA_FLAGS`` is left as it is).
    ``threads`` None (``evaluate``, which has no ``--threads``): the libraries' own defaults."""
    if threads is not None:
        import torch

        torch.set_num_threads(threads)
    if backend == "sbx":
        require_extra("--backend sbx", "sbx")
        if threads == 1:
            os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1")


def train(args: argparse.Namespace) -> dict[str, Any]:
    require_extra("train", "extra")  # TensorBoard logs, the learning-curve plot, the progress bar

    args.variant = variant_of(args.reward, args.buffer, args.variant)
    import_packages(args.gym_packages)
    args.env = resolve_env_id(args.env)  # "KukaReach": KukaReach-v0, its folder and its YAML entry
    out = Path(args.output_dir or default_output_dir(args.algo, args.env, args.variant, args.seed))
    use_backend(_run_backend(out) if args.resume else args.backend, args.threads)  # --resume: the run's backend
    hyperparams = _json_argument("--hyperparams", args.hyperparams)
    try:
        result = train_run(
            out,
            algo=args.algo,
            env_id=args.env,
            variant=args.variant,
            timesteps=args.timesteps,
            seed=args.seed,
            n_envs=args.n_envs,
            her=args.her,
            hyperparams=hyperparams,
            checkpoint_every=args.checkpoint_every,
            resume=args.resume,
            overwrite=args.overwrite,
            eval_episodes=args.eval_episodes,
            save_replay_buffer=args.save_replay_buffer,
            progress_bar=args.progress_bar,
            gym_packages=args.gym_packages,
            entry=_conf_entry(args.conf_file, args.env),
            conf_file=args.conf_file,
            backend=args.backend,
        )
    except RunExistsError as error:
        if is_finished(error.path):
            hint = "it holds a finished run: pass --resume with a larger --timesteps to train it further, --overwrite"
        elif has_checkpoint(error.path):
            hint = "pass --resume to continue its run, --overwrite"
        else:  # nothing to resume from: a run that never reached a checkpoint, or not a run of ours
            hint = "pass --overwrite (a run of this package only)"
        raise UsageError(f"{error.path} is not empty: {hint} to replace it, or another --output-dir") from None
    except KeyboardInterrupt as stop:
        if has_checkpoint(out) or is_finished(out):
            print(
                f"\n{_stopped_by(stop)}: checkpoint saved; continue with --resume --output-dir {out}", file=sys.stderr
            )
        else:
            print(f"\n{_stopped_by(stop)} before training started: nothing was saved", file=sys.stderr)
        raise SystemExit(_exit_status(stop)) from None
    print_result(result, out / "model.zip")
    return result


def _run_backend(out: Path) -> str:
    """The backend ``run.json`` in ``out`` records (``sb3`` where it records none or cannot be read: train_run says
    what is wrong with it)."""
    try:
        return str(json.loads((out / "run.json").read_text()).get("backend", "sb3"))
    except (OSError, ValueError, AttributeError):
        return "sb3"


def writable_folder(option: str, folder: Path) -> None:
    """Refuse up front a folder the command could write into only after its work is done."""
    existing = next(p for p in [folder, *folder.parents] if p.exists())
    if not existing.is_dir():
        raise UsageError(f"{option}: {existing} is a file, not a folder")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise UsageError(f"{option}: cannot write into {existing} (permission denied)")


def warn_learning_starts(timesteps: int, hyperparams: dict[str, Any]) -> None:
    learning_starts = int(hyperparams.get("learning_starts", 100))
    if timesteps <= learning_starts:
        print(f"warning: timesteps {timesteps} <= learning_starts {learning_starts}: no gradient step", file=sys.stderr)


def print_result(result: dict[str, Any], model_path: Path) -> None:
    parts = []
    if "success_rate" in result:
        low, high = result["success_ci_low"], result["success_ci_high"]
        parts.append(f"success rate {result['success_rate']:.1%} (95% CI {low:.1%}-{high:.1%})")
    parts.append(f"mean return {result['mean_return']:.2f} over {result['episodes']} test episodes")
    parts.append(f"mean episode length {result['mean_episode_length']:.1f} steps")
    if "mean_final_distance" in result:
        parts.append(f"mean final distance {result['mean_final_distance'] * 100:.1f} cm")
    if "final_error_mm_median" in result:
        parts.append(
            f"final error {result['final_error_mm_median']:.0f} mm (95th percentile {result['final_error_mm_p95']:.0f})"
        )
    if "hold_rate" in result:
        parts.append(
            f"held {result['hold_time_s']:g} s within {result['radius_mm']:.0f} mm in {result['hold_rate']:.1%}"
        )
    print(f"{model_path}: {', '.join(parts)}")


def _outputs(args: argparse.Namespace) -> list[tuple[str, str | None, str]]:
    return [("--plot", args.plot, ".png"), ("--json", args.json, ".json")]


def _new_output(option: str, value: str | None, suffix: str) -> Path | None:
    """A file that evaluate writes: a new one (a file already there is the user's), in a folder that exists."""
    if value is None:
        return None
    path = Path(value)
    if path.suffix.lower() != suffix:
        raise UsageError(f"{option}: {value} must end in {suffix}")
    if path.exists():
        raise UsageError(f"{option}: {value} exists; name a new file (evaluate does not overwrite one)")
    if not path.parent.is_dir():
        raise UsageError(f"{option}: folder {path.parent} does not exist")
    writable_folder(option, path.parent)
    return path


def evaluate_command(args: argparse.Namespace) -> dict[str, Any]:
    import_packages(args.gym_packages)
    model_path = _model_path(args.model)
    gif = Path(args.gif) if args.gif else None
    if gif is not None:
        require_extra("evaluate --gif", "extra")
        if gif.suffix.lower() != ".gif":
            raise UsageError(f"--gif: {args.gif} must end in .gif (the file written is a GIF)")
        if not gif.parent.is_dir():
            raise UsageError(f"--gif: folder {gif.parent} does not exist")
        writable_folder("--gif", gif.parent)
    outputs = {name: path for name, value, suffix in _outputs(args) if (path := _new_output(name, value, suffix))}
    if "--plot" in outputs:
        require_extra("evaluate --plot", "extra")
    run_file = model_path.parent / "run.json"
    run = json.loads(run_file.read_text()) if run_file.is_file() else {}
    if not args.gym_packages:
        import_packages(run.get("gym_packages", []))  # the modules that registered the run's env
    algo = args.algo or run.get("algo", "ddpg")
    backend = args.backend or run.get("backend", "sb3")
    use_backend(backend, None)
    env_id = resolve_env_id(args.env or run.get("env_id", DEFAULT_ENV))  # unknown: a bad argument (exit 2)
    if gif is not None:  # before the test episodes: a display that cannot render fails now, not after them
        check_rendering(env_id)
    saved = _saved_algorithm(model_path)
    if args.algo and saved and args.algo not in saved:
        raise UsageError(f"--algo {args.algo}: {model_path} holds a {' or '.join(a.upper() for a in saved)} model")
    # The run's own env (control mode, sensors: what the policy acts in and observes) but its training episode
    # limit, as train's eval.json; --env-kwargs on top.
    test_kwargs = {**_trained(run), **(_json_argument("--env-kwargs", args.env_kwargs) or {})}
    env = make_env(env_id, "original", env_kwargs=test_kwargs)
    if outputs and Arm.of(env.envs[0]) is None:  # type: ignore[attr-defined]
        raise UsageError(f"{' / '.join(outputs)}: the arm figures need one of this package's reach envs, not {env_id}")
    if not (args.env or run):
        _check_spaces(model_path, env, env_id)
    model = load_model(model_path, algo, env, backend)
    if args.max_episode_steps is not None:
        test_kwargs["max_episode_steps"] = args.max_episode_steps
    if args.hold is not None:  # reach and hold: reaching the target does not end a test episode
        test_kwargs.setdefault("end_on_success", False)
    result = evaluate(
        model,
        env_id,
        n_episodes=args.episodes,
        env_kwargs=test_kwargs,
        hold_time=args.hold,
        hold_radius=args.hold_radius,
        keep_episodes=bool(outputs),
    )
    episodes = result.pop("per_episode", None)
    print_result(result, model_path)
    if "--plot" in outputs:
        plot_test_episodes(episodes, result, outputs["--plot"], f"{algo.upper()} on {env_id}")
        print(f"wrote {outputs['--plot']}")
    if "--json" in outputs:  # the figures, each test episode's without its step-by-step trace
        per_episode = [{k: v for k, v in e.items() if k != "distance"} for e in episodes]
        save_json(
            outputs["--json"],
            {
                **result,
                "model": str(model_path),
                "env_id": env_id,
                "env_kwargs": test_kwargs,
                "per_episode": per_episode,
            },
        )
        print(f"wrote {outputs['--json']}")
    if gif is not None:
        size = {"render_width": 480, "render_height": 360} if env_id.startswith("KukaReach") else {}
        episodes = args.record_episodes or min(4, args.episodes)
        frames = record_gif(model, env_id, gif, episodes, args.gif_max_steps, env_kwargs=size)
        print(f"wrote {gif}: the first {episodes} test episodes, {frames} frames")
    return result


def _run_status(folder: Path) -> str:
    try:
        return str(json.loads((folder / "run.json").read_text()).get("status", "of unknown status"))
    except (OSError, ValueError, AttributeError):
        return "unreadable"


#: The SB3 policy module each algorithm saves (DDPG is TD3 with one critic and no target smoothing).
_POLICY_MODULES = {"stable_baselines3.td3.policies": ("ddpg", "td3"), "stable_baselines3.sac.policies": ("sac",)}


def _saved_algorithm(model_path: Path) -> tuple[str, ...]:
    """The algorithms whose policy ``model.zip`` holds, read from its ``data`` (empty if it cannot tell)."""
    import zipfile

    try:
        with zipfile.ZipFile(model_path) as archive:
            data = json.loads(archive.read("data"))
        return _POLICY_MODULES.get(data["policy_class"]["__module__"], ())
    except (OSError, KeyError, ValueError, TypeError, zipfile.BadZipFile):
        return ()


def _trained(run: dict[str, Any]) -> dict[str, Any]:
    """The env keywords a run trained with (``run.json``), less its training episode limit."""
    return {k: v for k, v in (run.get("hyperparams", {}).get("env_kwargs") or {}).items() if k != "max_episode_steps"}


def _check_spaces(model_path: Path, env: Any, env_id: str) -> None:
    """A model without its run.json, evaluated on the default env: say to pass --env when the spaces differ."""
    from stable_baselines3.common.save_util import load_from_zip_file

    try:
        data, _, _ = load_from_zip_file(model_path, load_data=True, device="cpu")
    except Exception:
        return  # loading says what is wrong with the file
    if data and data.get("observation_space") != env.observation_space:
        raise UsageError(
            f"{model_path} was not trained on {env_id} (its observations differ) and has no run.json beside it to "
            "say which env: pass --env"
        )


def check_rendering(env_id: str) -> None:
    """Render one frame of ``env_id`` or refuse: MuJoCo envs without a display need an off-screen GL backend."""
    try:
        with quiet_output(stderr=False):
            env = gym.make(env_id, render_mode="rgb_array")
        try:
            env.reset(seed=0)
            env.render()
        finally:
            env.close()
    except Exception as error:
        mujoco = "mujoco" in str(getattr(gym.spec(env_id), "entry_point", "")).lower() or "mujoco" in repr(error)
        hint = " (MuJoCo without a display: set MUJOCO_GL=egl or MUJOCO_GL=osmesa)" if mujoco else ""
        raise UsageError(f"--gif: {env_id} cannot render here{hint}: {_one_line(error)[:200]}") from None


def tune_command(args: argparse.Namespace) -> None:
    require_extra("tune", "tune")
    from .tuning import TuneConfig, check_config, make_storage, plot_sweep, run_study, write_best

    use_backend(args.backend, args.threads)
    import_packages(args.gym_packages)
    hyperparams = _json_argument("--hyperparams", args.hyperparams)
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
        print(f"\n{_stopped_by(stop)}: run the same command to resume study {args.study_name!r}", file=sys.stderr)
        raise SystemExit(_exit_status(stop)) from None
    out.mkdir(parents=True, exist_ok=True)
    if args.sweep:
        plot_sweep(study, out / "sweep.png")
        print(f"wrote {out / 'sweep.png'}")
    if any(t.value is not None for t in study.trials):
        json_path, yaml_path = write_best(study, config, out)
        print(f"best trial {study.best_trial.number}: score {study.best_value:.4f}; wrote {json_path} and {yaml_path}")


def export_command(args: argparse.Namespace) -> None:
    """``export RUN_OR_MODEL --format onnx``: the deterministic actor as ONNX, checked against ``predict``."""
    require_extra("export", "export")
    from .export import check_parity, export_onnx, normalization_of

    model_path = _model_path(args.model)
    run_file = model_path.parent / "run.json"
    run = json.loads(run_file.read_text()) if run_file.is_file() else {}
    import_packages(run.get("gym_packages", []))
    algo = args.algo or run.get("algo", "ddpg")
    if run.get("backend", "sb3") != "sb3":
        raise UsageError(f"export takes SB3 (PyTorch) models; {model_path} was trained with {run['backend']}")
    out = Path(args.output) if args.output else model_path.with_name("actor.onnx")
    if out.suffix != ".onnx":
        raise UsageError(f"--output: {args.output} must end in .onnx")
    writable_folder("--output", out.parent)
    if out.exists() and not args.overwrite:
        raise UsageError(f"--output: {out} exists: pass --overwrite to replace it, or another --output")
    env = make_env(resolve_env_id(args.env or run.get("env_id", DEFAULT_ENV)), "original", env_kwargs=_trained(run))
    try:
        model = load_model(model_path, algo, env)
    finally:
        env.close()
    vecnormalize = model_path.with_name(NORMALIZATION)  # rl-zoo3's layout: the statistics beside the model
    export_onnx(model, out, normalization_of(vecnormalize) if vecnormalize.is_file() else None)
    difference = check_parity(model, out)
    print(f"wrote {out}: {algo.upper()} actor, largest difference from predict on 1000 observations {difference:.1e}")


def _model_path(given: str) -> Path:
    """The model.zip of a run folder, or a model file (with or without .zip, as SB3's load takes it)."""
    path = Path(given)
    if path.is_dir():  # a run folder
        if not (path / "model.zip").is_file():
            state = f"its run is {_run_status(path)}" if (path / "run.json").is_file() else "no run of train"
            raise UsageError(f"model: {given} holds no model.zip ({state}); give a run folder or a model.zip")
        path = path / "model.zip"
    if not path.is_file() and path.suffix != ".zip" and path.with_suffix(".zip").is_file():
        path = path.with_suffix(".zip")
    if not path.is_file():
        raise UsageError(f"model: no such file: {given}")
    return path


def hyperparams_command(args: argparse.Namespace) -> None:
    """Print the folder of the installed rl-zoo3 YAML files (or one file's path), for ``--conf-file``."""
    from importlib import resources

    folder = Path(str(resources.files("sb3_hybrid_ddpg.hyperparams")))
    if args.algo is None:
        print(folder)
        return
    path = folder / f"{args.algo}.yml"
    if not path.is_file():
        known = sorted(p.stem for p in folder.glob("*.yml"))
        raise UsageError(f"hyperparams: no entries for algo {args.algo!r}; shipped: {', '.join(known)}")
    print(path)


def _conf_entry(conf_file: str | None, env_id: str) -> dict[str, Any] | None:
    """``--conf-file``'s entry for ``env_id`` (rl-zoo3's option of the same name), or None for the shipped one."""
    if conf_file is None:
        return None
    path = Path(conf_file)
    if not path.is_file():
        raise UsageError(f"--conf-file: no such file: {conf_file}")
    try:
        entries = yaml.safe_load(path.read_text())
    except yaml.YAMLError as error:
        raise UsageError(f"--conf-file {conf_file}: not valid YAML ({str(error).splitlines()[0]})") from None
    if not isinstance(entries, dict) or not entries:
        kind = "is empty" if not entries else f"holds a {type(entries).__name__}, not entries keyed by env id"
        raise UsageError(f"--conf-file {conf_file} {kind} (rl-zoo3's form: '{env_id}: {{n_timesteps: ...}}')")
    if env_id not in entries:
        raise UsageError(f"--conf-file {conf_file} has no entry for {env_id}; it has: {', '.join(map(str, entries))}")
    if not isinstance(entries[env_id], dict):
        raise UsageError(
            f"--conf-file {conf_file}: the entry for {env_id} is {entries[env_id]!r}, not a mapping of keys"
        )
    return dict(entries[env_id])


def _json_argument(name: str, text: str | None) -> dict[str, Any] | None:
    if text is None:
        return None
    try:
        value = json.loads(text)
    except json.JSONDecodeError as error:
        raise UsageError(f"{name}: not valid JSON ({error})") from None
    if not isinstance(value, dict):
        raise UsageError(f"{name}: expected a JSON object such as '{{\"batch_size\": 64}}', got {text}")
    return value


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


class Stopped(KeyboardInterrupt):
    """A stop signal other than Ctrl-C (SIGTERM from ``timeout``, ``docker stop``, Slurm, systemd; SIGHUP), raised
    where SIGINT raises :class:`KeyboardInterrupt`, so that a run saves its checkpoint whichever signal stops it."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def _stop(signum: int, frame: Any) -> None:
    # One stop: a second signal while the checkpoint is written (docker stop's grace period) must not cut it short.
    for name in STOP_SIGNALS:
        signal.signal(name, signal.SIG_IGN)  # (restored when main returns)
    stop = Stopped(signum) if signum != signal.SIGINT else KeyboardInterrupt()
    if not StopAtStep.hand_over(stop):  # while a model trains or a study runs: raised at a safe point
        raise stop


#: The signals that stop a command cleanly: a run writes its checkpoint, a study queues its running trial again.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


def _stopped_by(stop: KeyboardInterrupt) -> str:
    return f"stopped by {stop.args[0]}" if isinstance(stop, Stopped) else "interrupted"


def _exit_status(stop: KeyboardInterrupt) -> int:
    """The shell's convention: 128 + the signal's number (130 for Ctrl-C, 143 for SIGTERM)."""
    return 128 + (stop.signum if isinstance(stop, Stopped) else signal.SIGINT)


def main(argv: list[str] | None = None) -> None:
    command_line = parser()
    args = command_line.parse_args(argv)
    # A process started in the background of a non-interactive shell inherits SIGINT ignored;
    # Ctrl-C (and `kill -INT`) must still save the checkpoint or stop the study cleanly, and so must SIGTERM.
    # SIGHUP ignored stays ignored: that is what nohup asked for.
    stops = [n for n in STOP_SIGNALS if n != signal.SIGHUP or signal.getsignal(n) is not signal.SIG_IGN]
    previous = {number: signal.signal(number, _stop) for number in stops}
    commands = {
        "train": train,
        "evaluate": evaluate_command,
        "tune": tune_command,
        "export": export_command,
        "hyperparams": hyperparams_command,
    }
    try:
        commands[args.command](args)
    except KeyboardInterrupt as stop:  # evaluate, hyperparams: nothing to save
        print(f"\n{_stopped_by(stop)}", file=sys.stderr)
        raise SystemExit(_exit_status(stop)) from None
    except (UsageError, ValueError, TypeError, LookupError, gym.error.Error) as error:
        # Bad arguments, combinations the library refuses, unknown env ids (gymnasium's errors): exit status 2.
        command_line.exit(2, f"{command_line.prog} {args.command}: error: {_one_line(error)}\n")
    except (RunError, OSError) as error:
        command_line.exit(1, f"{command_line.prog} {args.command}: error: {_one_line(error)}\n")
    finally:  # in-process callers (tests, notebooks) get their handlers back
        for number, handler in previous.items():
            signal.signal(number, handler)


def _one_line(error: BaseException) -> str:
    return " ".join(str(error).split())
