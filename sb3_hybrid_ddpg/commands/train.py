"""``train`` and ``hyperparams``: a run folder trained from an rl-zoo3 entry (:func:`..runs.train_run`)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import yaml

from ..checkpoints import has_checkpoint, is_finished
from ..config import resolve_env_id, variant_of
from ..runs import train_run
from ..settings import RunExistsError
from .common import (
    UsageError,
    exit_status,
    import_packages,
    json_argument,
    print_result,
    require_extra,
    stopped_by,
    use_backend,
)


def default_output_dir(algo: str, env_id: str, variant: str, seed: int) -> Path:
    """rl-zoo3's layout (``<folder>/<algo>/<env id>_...``), so its plot scripts find the run: ``-f runs``."""
    return Path("runs") / algo / f"{env_id}_{variant}_seed{seed}"


def train_command(args: argparse.Namespace) -> dict[str, Any]:
    require_extra("train", "extra")  # TensorBoard logs, the learning-curve plot, the progress bar

    args.variant = variant_of(args.reward, args.buffer, args.variant)
    import_packages(args.gym_packages)
    args.env = resolve_env_id(args.env)  # "KukaReach": KukaReach-v0, its folder and its YAML entry
    out = Path(args.output_dir or default_output_dir(args.algo, args.env, args.variant, args.seed))
    use_backend(run_backend(out) if args.resume else args.backend, args.threads)  # --resume: the run's backend
    hyperparams = json_argument("--hyperparams", args.hyperparams)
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
            entry=conf_entry(args.conf_file, args.env),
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
            print(f"\n{stopped_by(stop)}: checkpoint saved; continue with --resume --output-dir {out}", file=sys.stderr)
        else:
            print(f"\n{stopped_by(stop)} before training started: nothing was saved", file=sys.stderr)
        raise SystemExit(exit_status(stop)) from None
    print_result(result, out / "model.zip")
    return result


def run_backend(out: Path) -> str:
    """The backend ``run.json`` in ``out`` records (``sb3`` where it records none or cannot be read: train_run says
    what is wrong with it)."""
    try:
        return str(json.loads((out / "run.json").read_text()).get("backend", "sb3"))
    except (OSError, ValueError, AttributeError):
        return "sb3"


def conf_entry(conf_file: str | None, env_id: str) -> dict[str, Any] | None:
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
