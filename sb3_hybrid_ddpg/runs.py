"""Crash-safe training runs: one call trains, checkpoints, logs and evaluates into a run folder.

A run folder holds ``run.json`` (what is trained), SB3's ``<rank>.monitor.csv`` and ``progress.csv`` (read by
``results_plotter`` and rl-zoo3's plot scripts), TensorBoard logs in ``tb/``, the episode log ``episodes.json``,
and, once finished, ``model.zip``, ``learning_curve.png`` and ``eval.json``. While it trains, ``checkpoints/step_<n>/``
holds the newest checkpoint (model, replay buffer, episode log), written atomically every ``checkpoint_every``
steps, so that :func:`train_run` with ``resume=True`` continues after a crash (``kill -9``, OOM, a lost machine)
at any moment, to the same total, losing at most one checkpoint interval.
"""

from __future__ import annotations

import importlib
import importlib.util
import inspect
import json
import shutil
import sys
from pathlib import Path
from typing import Any

import torch as th
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.vec_env import VecEnv, VecNormalize

from .callbacks import RewardTermsCallback, StopAtStep
from .checkpoints import (
    Checkpoints,
    ContinuedClock,
    EpisodeLog,
    elapsed_before,
    latest_checkpoint,
    load_checkpoint,
    restore_logs,
    resumable_run,
    run_logger,
    save_model,
    save_normalization,
    steps_of,
    write_checkpoint,
)
from .config import ALGOS, NORMALIZATION, VARIANTS, load_hyperparams, normalize_kwargs, resolve_env_id, shaping_kwargs
from .evaluation import evaluate
from .factory import algo_class, build_model, make_env
from .plots import plot_learning_curve
from .rundir import (
    REPLACED,
    RunError,
    RunLock,
    abandoned_start,
    check_ours,
    entries,
    remove,
    restore,
    save_json,
    set_aside,
)
from .runinfo import describe

#: Env steps between two checkpoints: about a minute of DDPG training on one core here, and a few seconds to write.
DEFAULT_CHECKPOINT_EVERY = 5_000


class RunExistsError(FileExistsError):
    """The output folder already holds files: a run is never overwritten without being asked."""

    def __init__(self, path: Path) -> None:
        super().__init__(f"{path} is not empty: resume its run, overwrite it, or choose another output folder")
        self.path = path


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
        return _train_claimed(
            out, created, lock, algo, env_id, variant, timesteps, seed, n_envs, her, hyperparams, checkpoint_every,
            resume, overwrite, eval_episodes, save_replay_buffer, progress_bar, verbose, gym_packages, callbacks, entry,
            conf_file, backend,
        )  # fmt: skip
    finally:
        lock.release()
        if created is not None:  # a start refused before it wrote anything leaves no folder behind
            for folder in [out, *out.parents]:
                if not folder.is_dir() or any(folder.iterdir()):
                    break
                folder.rmdir()
                if folder == created:
                    break


def _train_claimed(
    out: Path,
    created: Path | None,
    lock: RunLock,
    algo: str,
    env_id: str,
    variant: str,
    timesteps: int | None,
    seed: int,
    n_envs: int,
    her: bool,
    hyperparams: dict[str, Any] | None,
    checkpoint_every: int,
    resume: bool,
    overwrite: bool,
    eval_episodes: int,
    save_replay_buffer: bool,
    progress_bar: bool,
    verbose: int,
    gym_packages: tuple[str, ...] | list[str],
    callbacks: list[BaseCallback] | None,
    entry: dict[str, Any] | None,
    conf_file: str | Path | None,
    backend: str,
) -> dict[str, Any]:
    """:func:`train_run`'s body, in a folder this process holds: the run's settings (its run.json's on resume), its
    env and model (built, or loaded from its checkpoint), then :func:`_learn` and :func:`_finish`."""
    if not resume:
        _clear_abandoned_start(out, lock, verbose)
    user_overrides: dict[str, Any] = {}
    extends = False  # resume a finished run: train it on to a larger timesteps
    if resume:
        if entry is not None:
            raise ValueError("entry (--conf-file) starts a run; resume continues with the hyperparameters in run.json")
        run = resumable_run(out, timesteps)
        extends = latest_checkpoint(out) is None
        given = {
            "algo": algo, "env_id": env_id, "variant": variant, "seed": seed, "n_envs": n_envs, "her": her,
            "checkpoint_every": checkpoint_every, "eval_episodes": eval_episodes, "gym_packages": list(gym_packages),
            "backend": backend,
        }  # fmt: skip
        _check_resume(run, given, hyperparams)
        algo, env_id, variant, seed, n_envs, her = (
            run[k] for k in ("algo", "env_id", "variant", "seed", "n_envs", "her")
        )
        # What the run was started with (runs of 0.1.0 did not record these: the arguments then).
        checkpoint_every = run.get("checkpoint_every", checkpoint_every)
        eval_episodes = run.get("eval_episodes", eval_episodes)
        save_replay_buffer = save_replay_buffer or run.get("save_replay_buffer", False)  # what to keep: may be added
        gym_packages = run.get("gym_packages", list(gym_packages))
        backend = run.get("backend", "sb3")
        for package in gym_packages:  # the modules that registered the run's env
            importlib.import_module(package)
        hyperparams, timesteps = run["hyperparams"], timesteps or run["timesteps"]
    else:
        if overwrite and entries(out):
            check_ours(out)  # before anything else: a folder that is not a run of ours is never touched
        elif entries(out):
            raise RunExistsError(out)
        if algo not in ALGOS:
            raise ValueError(f"algo must be one of {sorted(ALGOS)}, got {algo!r}")
        if entry is None and conf_file is not None:
            raise ValueError("conf_file names where entry was read from: pass entry too")
        env_id = resolve_env_id(env_id)  # "KukaReach" trains KukaReach-v0, with KukaReach-v0's YAML entry
        user_overrides = dict(hyperparams or {})
        # A caller's entry is checked as overrides are: its rl-zoo3 keys are honoured or refused, never dropped.
        check_overrides({**(entry or {}), **user_overrides}, variant, n_envs)
        hyperparams = {**(load_hyperparams(algo, env_id) if entry is None else entry), **user_overrides}
        timesteps = timesteps or int(hyperparams["n_timesteps"])
    if variant not in VARIANTS:
        raise ValueError(f"variant must be one of {sorted(VARIANTS)}, got {variant!r}")
    # A finished run's folder holds what a checkpoint does (model.zip, episodes.json, maybe replay_buffer.pkl).
    checkpoint = (out if extends else latest_checkpoint(out)) if resume else None
    # --overwrite: the old run is set aside, and deleted only once the new one is built; restored if it fails.
    replaced = set_aside(out) if not resume and entries(out) else None
    env = None
    try:
        if checkpoint is not None:
            episodes = json.loads((checkpoint / "episodes.json").read_text())
            restore_logs(out, episodes, run["trained_timesteps"] if extends else steps_of(checkpoint), n_envs)
        env = make_env(
            env_id,
            variant,
            n_envs,
            seed,
            hyperparams.get("env_kwargs"),
            shaping_kwargs(algo, hyperparams),
            monitor_dir=out,
            append_monitor=checkpoint is not None,
        )
        env = _normalized(env, hyperparams, checkpoint)
        if checkpoint is not None:
            model = load_checkpoint(algo_class(algo, variant, backend), checkpoint, env)
            if not extends and timesteps != run["timesteps"]:  # run.json says the total the run now trains to
                save_json(out / "run.json", {**run, "timesteps": timesteps})
            if extends:  # running again until _finish: an interrupt from here on leaves checkpoints to resume from
                history = sorted({*run.get("extended_from", []), run["trained_timesteps"]})
                save_json(
                    out / "run.json", {**run, "status": "running", "timesteps": timesteps, "extended_from": history}
                )
            if verbose:
                remaining = max(0, timesteps - model.num_timesteps)
                print(f"resuming from {checkpoint} at {model.num_timesteps} steps, {remaining} to go")
                if extends and not (checkpoint / "replay_buffer.pkl").is_file():
                    print("the run kept no replay buffer (--save-replay-buffer): training on with an empty one")
        else:
            episodes = []
            model = build_model(algo, env, variant, hyperparams, seed=seed, her=her, backend=backend)
            _check_buffer_overrides(user_overrides, model)
            save_json(
                out / "run.json",
                {
                    **describe(algo, env_id, variant, seed, n_envs, her, timesteps, hyperparams, model, env),
                    "checkpoint_every": checkpoint_every,
                    "eval_episodes": eval_episodes,
                    "save_replay_buffer": save_replay_buffer,
                    "gym_packages": list(gym_packages),
                    "conf_file": None if conf_file is None else str(Path(conf_file).resolve()),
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
    learning_starts = int(hyperparams.get("learning_starts", 100))
    if verbose and timesteps <= learning_starts:  # once the run is built: a refused run says only why
        print(f"warning: timesteps {timesteps} <= learning_starts {learning_starts}: no gradient step", file=sys.stderr)
    hooks: list[BaseCallback] = [
        EpisodeLog(episodes),
        # The caller's callbacks before the checkpoint: what they record at a step is in the checkpoint of that step.
        *(callbacks or []),
        Checkpoints(out, checkpoint_every, episodes),
        *([ContinuedClock(elapsed_before(out))] if checkpoint is not None else []),
        *([RewardTermsCallback()] if VARIANTS[variant]["zone_shaping"] is not None else []),
    ]
    try:
        rate = hyperparams.get("learning_rate", "the algorithm's default")  # named if it diverges
        _learn(out, model, timesteps, episodes, hooks, checkpoint is not None, progress_bar, rate)
    finally:
        env.close()
    return _finish(out, model, env_id, hyperparams, episodes, eval_episodes, save_replay_buffer)


def _clear_abandoned_start(out: Path, lock: RunLock, verbose: int) -> None:
    """What a start killed before its run.json (SIGKILL, OOM) wrote is ours to clear; an overwrite's old run comes
    back."""
    leftovers = abandoned_start(out, lock)
    if leftovers is None:
        return
    for path in leftovers:
        remove(path)
    if (out / REPLACED).is_dir():
        restore(out / REPLACED)
    if verbose and leftovers:
        names = ", ".join(p.name for p in leftovers)
        print(f"removed what a start killed before it began left in {out}: {names}", file=sys.stderr)


def _learn(
    out: Path,
    model: OffPolicyAlgorithm,
    timesteps: int,
    episodes: list[dict[str, Any]],
    hooks: list[BaseCallback],
    resumed: bool,
    progress_bar: bool,
    learning_rate: Any,
) -> None:
    """Train ``model`` on to ``timesteps``, logging to ``out``; a checkpoint at a stop and at the end, a run whose
    weights went non-finite marked diverged."""
    logger = run_logger(out, resumed=resumed)
    try:
        model.set_logger(logger)
        try:
            with StopAtStep() as stop:  # a stop signal lands at a step, not inside a TensorBoard or storage write
                model.learn(
                    max(0, timesteps - model.num_timesteps),
                    callback=CallbackList([stop, *hooks]),
                    progress_bar=progress_bar,
                    reset_num_timesteps=not resumed,
                )
                stop.check()  # one that came in the last step's callbacks
        except KeyboardInterrupt:
            write_checkpoint(out, model, episodes)
            raise
        except Exception as error:
            if not _diverged(model):
                raise
            run = json.loads((out / "run.json").read_text())
            save_json(out / "run.json", {**run, "status": "diverged", "diverged_at": model.num_timesteps})
            raise RunError(
                f"training diverged at step {model.num_timesteps}: the networks' weights are not finite (NaN or inf), "
                f"which ended in: {error}; lower learning_rate ({learning_rate})"
            ) from error
        # The trained model as a checkpoint too: an interrupt in the final evaluation or plot leaves a run that
        # --resume finishes, whatever checkpoint_every was.
        write_checkpoint(out, model, episodes)
    finally:
        logger.close()  # progress.csv and the TensorBoard writer: closed, not left to the garbage collector


def _normalized(env: VecEnv, hyperparams: dict[str, Any], checkpoint: Path | None) -> VecEnv:
    """``env`` in rl-zoo3's ``VecNormalize`` where the entry asks for it (``normalize``), with the statistics of the
    checkpoint a resumed run continues from."""
    kwargs = normalize_kwargs(hyperparams)
    if kwargs is None:
        return env
    saved = None if checkpoint is None else checkpoint / NORMALIZATION
    return VecNormalize.load(str(saved), env) if saved is not None and saved.is_file() else VecNormalize(env, **kwargs)


def _diverged(model: OffPolicyAlgorithm) -> bool:
    """Whether any weight of the policy (actor and critic) is NaN or infinite."""
    return not all(bool(th.isfinite(p).all()) for p in model.policy.parameters())


#: train_run's defaults: an argument left at its default with ``resume`` means "as the run was started".
_DEFAULTS = {
    name: parameter.default
    for name, parameter in inspect.signature(train_run).parameters.items()
    if parameter.default is not inspect.Parameter.empty
}


def _check_resume(run: dict[str, Any], given: dict[str, Any], hyperparams: dict[str, Any] | None) -> None:
    """Refuse, naming them, the arguments given with ``resume`` that differ from the run's own."""

    def same(a: Any, b: Any) -> bool:
        return (tuple(a) == tuple(b)) if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)) else a == b

    differ = [
        f"{name}={value!r} (the run's: {run[name]!r})"
        for name, value in given.items()
        if name in run and not same(value, _DEFAULTS[name]) and not same(value, run[name])
    ]
    recorded = run.get("hyperparams", {})
    changed = sorted(
        k for k, v in (hyperparams or {}).items() if json.loads(json.dumps(v, default=str)) != recorded.get(k)
    )
    if changed:
        differ.append(f"hyperparams {', '.join(changed)} (start a new run to change them)")
    if differ:
        raise ValueError(f"resume continues the run as it was started; these differ: {'; '.join(differ)}")


#: rl-zoo3's route to prioritized replay (its stock algorithm made prioritized), which a per variant's run is already.
PRIORITIZED_CALLBACK = "sb3_hybrid_ddpg.prioritized.PrioritizedReplay"


def check_overrides(overrides: dict[str, Any], variant: str, n_envs: int) -> None:
    """Refuse the rl-zoo3 keys a run would not honour, in one line naming them (never a silent drop)."""
    refused = []
    if overrides.get("n_envs", n_envs) != n_envs:
        refused.append(f"n_envs={overrides['n_envs']!r} (pass n_envs, --n-envs on the command line)")
    normalize_kwargs(overrides)  # its value: one line naming what is wrong
    # The one callback a run honours: the prioritized algorithm, which a per variant trains anyway (PrioritizedReplay).
    taken = overrides.get("callback") == PRIORITIZED_CALLBACK and VARIANTS.get(variant, {}).get("buffer") == "per"
    if overrides.get("callback") and not taken:
        refused.append(
            "callback (pass callbacks in Python, or train with rl-zoo3's train.py; "
            f"{PRIORITIZED_CALLBACK} is taken with --buffer per)"
        )
    wrappers = overrides.get("env_wrapper") or []
    others = [w for w in wrappers if not (isinstance(w, dict) and "sb3_hybrid_ddpg.wrappers.HybridRewardWrapper" in w)]
    if others:
        refused.append(f"env_wrapper {others!r} (only sb3_hybrid_ddpg.wrappers.HybridRewardWrapper's kwargs are read)")
    if len(wrappers) > len(others) and VARIANTS.get(variant, {}).get("zone_shaping") is None:
        refused.append(f"env_wrapper HybridRewardWrapper with variant {variant!r}, which trains on the native reward")
    if refused:
        raise ValueError(f"hyperparams not taken by this run: {'; '.join(refused)}")


def _check_buffer_overrides(overrides: dict[str, Any], model: OffPolicyAlgorithm) -> None:
    """Refuse ``replay_buffer_kwargs`` a user passed that the buffer the run built does not take."""
    from .config import zoo_dict

    asked = zoo_dict(overrides.get("replay_buffer_kwargs"))
    dropped = sorted(set(asked) - set(model.replay_buffer_kwargs or {}))
    if dropped:
        name = type(model.replay_buffer).__name__
        raise ValueError(f"replay_buffer_kwargs: {', '.join(dropped)} not taken by {name}, the buffer of this variant")


def _finish(
    out: Path,
    model: OffPolicyAlgorithm,
    env_id: str,
    hyperparams: dict[str, Any],
    episodes: list[dict[str, Any]],
    eval_episodes: int,
    save_replay_buffer: bool,
) -> dict[str, Any]:
    """The final files, each written whole; the checkpoints go last, so a crash in here can still be resumed."""
    save_model(model, out / "model.zip")
    save_normalization(model, out)
    save_json(out / "episodes.json", episodes)
    if save_replay_buffer:
        model.save_replay_buffer(out / "replay_buffer.pkl")
    run = json.loads((out / "run.json").read_text())
    plot_learning_curve(episodes, out / "learning_curve.png", f"{run['algo']} {run['variant']} on {env_id}")
    eval_kwargs = {k: v for k, v in (hyperparams.get("env_kwargs") or {}).items() if k != "max_episode_steps"}
    result = evaluate(model, env_id, n_episodes=eval_episodes, env_kwargs=eval_kwargs) if eval_episodes else {}
    if eval_episodes:
        save_json(out / "eval.json", result)
    save_json(out / "run.json", {**run, "status": "finished", "trained_timesteps": model.num_timesteps})
    shutil.rmtree(out / "checkpoints", ignore_errors=True)
    return result
