"""Crash-safe training runs: one call trains, checkpoints, logs and evaluates into a run folder.

A run folder holds ``run.json`` (what is trained), SB3's ``<rank>.monitor.csv`` and ``progress.csv`` (read by
``results_plotter`` and rl-zoo3's plot scripts), TensorBoard logs in ``tb/``, the episode log ``episodes.json``,
and, once finished, ``model.zip``, ``learning_curve.png`` and ``eval.json``. While it trains, ``checkpoints/step_<n>/``
holds the newest checkpoint (model, replay buffer, episode log), written atomically every ``checkpoint_every``
steps, so that :func:`train_run` with ``resume=True`` continues after a crash (``kill -9``, OOM, a lost machine)
at any moment, to the same total, losing at most one checkpoint interval.
"""

from __future__ import annotations

import inspect
import json
import shutil
import sys
from pathlib import Path
from typing import Any

from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.vec_env import VecEnv

from .callbacks import RewardTermsCallback
from .checkpoints import (
    Checkpoints,
    ContinuedClock,
    EpisodeLog,
    elapsed_before,
    latest_checkpoint,
    load_checkpoint,
    normalized,
    restore_logs,
    steps_of,
)
from .config import VARIANTS, shaping_kwargs
from .factory import algo_class, build_model, make_env
from .learning import finish, learn
from .rundir import (
    RunError,
    RunLock,
    clear_abandoned_start,
    entries,
    remove,
    restore,
    save_json,
    set_aside,
)
from .runinfo import describe
from .settings import RunExistsError, RunSettings, check_buffer_overrides, new_run, resumed_run

# The errors a caller of train_run catches import from here too, as before they moved.
__all__ = ["DEFAULT_CHECKPOINT_EVERY", "RunError", "RunExistsError", "train_run"]

#: Env steps between two checkpoints: about a minute of DDPG training on one core here, and a few seconds to write.
DEFAULT_CHECKPOINT_EVERY = 5_000


def train_run(
    output_dir: str | Path,
    algo: str = "ddpg",
    env_id: str = "KukaReach-v0",
    variant: str = "ranked",
    timesteps: int | None = None,
    seed: int = 0,
    n_envs: int = 1,
    her: bool = False,
    hyperparams: dict[str, Any] | None = None,
    checkpoint_every: int = DEFAULT_CHECKPOINT_EVERY,
    resume: bool = False,
    overwrite: bool = False,
    eval_episodes: int = 100,
    save_replay_buffer: bool = False,
    progress_bar: bool = False,
    verbose: int = 1,
    gym_packages: tuple[str, ...] | list[str] = (),
    callbacks: list[BaseCallback] | None = None,
    entry: dict[str, Any] | None = None,
    conf_file: str | Path | None = None,
    backend: str = "sb3",
) -> dict[str, Any]:
    """Train stock SB3 ``algo`` with the variant's parts, checkpointing as it goes, then evaluate it.

    :param output_dir: the run folder; refused if it holds files, unless ``resume`` or ``overwrite``
    :param algo: ``ddpg``, ``td3`` or ``sac``
    :param env_id: any registered Gymnasium id (import the package that registers it first)
    :param variant: reward and buffer, one of :data:`~sb3_hybrid_ddpg.config.VARIANTS`
    :param timesteps: env steps in all; default: the rl-zoo3 entry's ``n_timesteps``
    :param seed: seed of the algorithm and of the training envs
    :param n_envs: training envs side by side
    :param her: SB3's ``HerReplayBuffer`` (goal-conditioned envs)
    :param hyperparams: overrides of the rl-zoo3 entry ``hyperparams/<algo>.yml`` for ``env_id``
    :param checkpoint_every: env steps between two checkpoints
    :param resume: continue the run in ``output_dir`` from its newest checkpoint, with the settings of its
        ``run.json`` (only ``timesteps`` may be raised); a finished run with a larger ``timesteps`` trains on
        from its ``model.zip`` (and ``replay_buffer.pkl`` where it kept one; else with an empty buffer, as
        rl-zoo3's ``--trained-agent``)
    :param overwrite: delete what ``output_dir`` holds and start anew
    :param eval_episodes: deterministic test episodes after training (0: none, no ``eval.json``)
    :param save_replay_buffer: also keep ``replay_buffer.pkl``
    :param progress_bar: SB3's progress bar
    :param verbose: 1: say where a resumed run continues from; 0: nothing
    :param gym_packages: the modules the caller imported to register ``env_id``, recorded in ``run.json`` so that
        ``evaluate`` and ``--resume`` import them again
    :param callbacks: SB3 callbacks to train with too (periodic tests, pruning), called before the checkpoint of
        the same step is written; on ``resume`` the caller restores their state to the checkpoint's step
    :param entry: the rl-zoo3 entry that ``hyperparams`` override (default: the shipped ``hyperparams/<algo>.yml``
        entry for ``env_id``), for configurations that live outside the shipped files
    :param conf_file: the file ``entry`` was read from, recorded in ``run.json`` (``--conf-file``)
    :param backend: ``sb3``, or ``sbx`` (SBX's class of ``algo``, JAX: the ``sbx`` extra), recorded in ``run.json``
    :return: the evaluation, as written to ``eval.json``
    """
    out = Path(output_dir)
    for name, value, minimum in [
        ("timesteps", timesteps, 1),
        ("n_envs", n_envs, 1),
        ("checkpoint_every", checkpoint_every, 1),
        ("eval_episodes", eval_episodes, 0),
    ]:
        if value is not None and not (isinstance(value, int) and value >= minimum):
            raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    if out.exists() and not out.is_dir():
        raise ValueError(f"output_dir {out} is a file, not a run folder")
    if resume and overwrite:
        raise ValueError("resume and overwrite exclude each other: resume continues the run, overwrite replaces it")
    # The outermost folder this call creates: removed again if the run cannot start.
    created = None if out.exists() else next(p for p in [*reversed(out.parents), out] if not p.exists())
    out.mkdir(parents=True, exist_ok=True)
    lock = RunLock(out)
    try:  # the claim comes first: two processes started into one folder at once cannot both pass the checks below
        lock.acquire()
        arguments = {
            "algo": algo, "env_id": env_id, "variant": variant, "timesteps": timesteps, "seed": seed,
            "n_envs": n_envs, "her": her, "hyperparams": hyperparams, "checkpoint_every": checkpoint_every,
            "eval_episodes": eval_episodes, "save_replay_buffer": save_replay_buffer, "gym_packages": gym_packages,
            "conf_file": conf_file, "backend": backend,
        }  # fmt: skip
        if resume:
            settings = resumed_run(out, entry, arguments, _DEFAULTS)
        else:
            clear_abandoned_start(out, lock, verbose)
            settings = new_run(out, overwrite, entry, arguments)
        return _train(out, settings, progress_bar, verbose, callbacks)
    finally:
        lock.release()
        if created is not None:  # a start refused before it wrote anything leaves no folder behind
            for folder in [out, *out.parents]:
                if not folder.is_dir() or any(folder.iterdir()):
                    break
                folder.rmdir()
                if folder == created:
                    break


def _train(
    out: Path, s: RunSettings, progress_bar: bool, verbose: int, callbacks: list[BaseCallback] | None
) -> dict[str, Any]:
    """:func:`train_run`'s body, in a folder this process holds, on checked settings: open the run (:func:`_open`),
    then :func:`learn` and :func:`finish`."""
    env, model, episodes, checkpoint = _open(out, s, verbose)
    learning_starts = int(s.hyperparams.get("learning_starts", 100))
    if verbose and s.timesteps <= learning_starts:  # once the run is built: a refused run says only why
        print(
            f"warning: timesteps {s.timesteps} <= learning_starts {learning_starts}: no gradient step", file=sys.stderr
        )
    hooks: list[BaseCallback] = [
        EpisodeLog(episodes),
        # The caller's callbacks before the checkpoint: what they record at a step is in the checkpoint of that step.
        *(callbacks or []),
        Checkpoints(out, s.checkpoint_every, episodes),
        *([ContinuedClock(elapsed_before(out))] if checkpoint is not None else []),
        *([RewardTermsCallback()] if VARIANTS[s.variant]["zone_shaping"] is not None else []),
    ]
    try:
        rate = s.hyperparams.get("learning_rate", "the algorithm's default")  # named if it diverges
        learn(out, model, s.timesteps, episodes, hooks, checkpoint is not None, progress_bar, rate)
    finally:
        env.close()
    return finish(out, model, s.env_id, s.hyperparams, episodes, s.eval_episodes, s.save_replay_buffer)


def _open(
    out: Path, s: RunSettings, verbose: int
) -> tuple[VecEnv, OffPolicyAlgorithm, list[dict[str, Any]], Path | None]:
    """The run's env and model, built (and its run.json written) or loaded from the checkpoint a resume continues,
    with its episode log and that checkpoint. A start that fails leaves the folder as it found it."""
    run = s.run or {}
    # A finished run's folder holds what a checkpoint does (model.zip, episodes.json, maybe replay_buffer.pkl).
    checkpoint = (out if s.extends else latest_checkpoint(out)) if s.run is not None else None
    # --overwrite: the old run is set aside, and deleted only once the new one is built; restored if it fails.
    replaced = set_aside(out) if s.run is None and entries(out) else None
    env = None
    try:
        if checkpoint is not None:
            episodes = json.loads((checkpoint / "episodes.json").read_text())
            restore_logs(out, episodes, run["trained_timesteps"] if s.extends else steps_of(checkpoint), s.n_envs)
        env = make_env(
            s.env_id,
            s.variant,
            s.n_envs,
            s.seed,
            s.hyperparams.get("env_kwargs"),
            shaping_kwargs(s.algo, s.hyperparams),
            monitor_dir=out,
            append_monitor=checkpoint is not None,
        )
        env = normalized(env, s.hyperparams, checkpoint)
        if checkpoint is not None:
            model = load_checkpoint(algo_class(s.algo, s.variant, s.backend), checkpoint, env)
            if not s.extends and s.timesteps != run["timesteps"]:  # run.json says the total the run now trains to
                save_json(out / "run.json", {**run, "timesteps": s.timesteps})
            if s.extends:  # running again until finish: an interrupt from here on leaves checkpoints to resume from
                history = sorted({*run.get("extended_from", []), run["trained_timesteps"]})
                save_json(
                    out / "run.json", {**run, "status": "running", "timesteps": s.timesteps, "extended_from": history}
                )
            if verbose:
                remaining = max(0, s.timesteps - model.num_timesteps)
                print(f"resuming from {checkpoint} at {model.num_timesteps} steps, {remaining} to go")
                if s.extends and not (checkpoint / "replay_buffer.pkl").is_file():
                    print("the run kept no replay buffer (--save-replay-buffer): training on with an empty one")
        else:
            episodes = []
            model = build_model(s.algo, env, s.variant, s.hyperparams, seed=s.seed, her=s.her, backend=s.backend)
            check_buffer_overrides(s.user_overrides, model)
            described = describe(
                s.algo, s.env_id, s.variant, s.seed, s.n_envs, s.her, s.timesteps, s.hyperparams, model, env
            )
            save_json(
                out / "run.json",
                {
                    **described,
                    "checkpoint_every": s.checkpoint_every,
                    "eval_episodes": s.eval_episodes,
                    "save_replay_buffer": s.save_replay_buffer,
                    "gym_packages": s.gym_packages,
                    "conf_file": None if s.conf_file is None else str(Path(s.conf_file).resolve()),
                },
            )
    except BaseException:
        if env is not None:
            env.close()
        if checkpoint is None:  # a run that never started leaves nothing behind, and the replaced run comes back
            for path in entries(out):
                if path != replaced:
                    remove(path)
            if replaced is not None:
                restore(replaced)
        raise
    if replaced is not None:
        shutil.rmtree(replaced)
    return env, model, episodes, checkpoint


#: train_run's defaults: an argument left at its default with ``resume`` means "as the run was started".
_DEFAULTS = {
    name: parameter.default
    for name, parameter in inspect.signature(train_run).parameters.items()
    if parameter.default is not inspect.Parameter.empty
}
