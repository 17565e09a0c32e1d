"""Optuna studies for the reward and buffer constants (paper §4.1), from one process to many machines."""

from __future__ import annotations

import json
import logging
import time
import warnings
from pathlib import Path
from typing import Any

import optuna
import yaml
from optuna.trial import TrialState

from .callbacks import StopAtStep
from .config import VARIANTS, load_hyperparams
from .factory import build_model, make_env
from .plots import plot_sweep  # noqa: F401  (its import path before plots.py held it)
from .rundir import RunError, save_json
from .storage import make_storage
from .trials import (
    SWEEP_VALUES,
    TuneConfig,
    apply_params,
    check_config,
    objective,
    prune_after,
    sample_params,
)

#: Failed trials in a row after which a study stops: the same error each time is a set-up error, not bad luck.
MAX_FAILURES_IN_A_ROW = 3
SAMPLERS = ("tpe", "random")
#: TPE's first trials are random draws; the median pruner waits for 3 (its own start-up).
TPE_STARTUP_TRIALS = 5


def run_study(
    config: TuneConfig,
    n_trials: int,
    storage: str | optuna.storages.BaseStorage,
    study_name: str,
    sweep: bool = False,
    sampler_seed: int | None = None,
    heartbeat_interval: int = 30,
    grace_period: int = 120,
    sampler_name: str = "tpe",
) -> optuna.Study:
    """Join (or create) the study and run trials until it holds ``n_trials`` finished ones.

    :param sampler_name: ``"tpe"`` (Optuna's TPE after 5 random trials) or ``"random"`` (the baseline TPE must beat)

    A failing trial is recorded as failed and the study goes on. ``Ctrl-C`` marks the running trial
    failed and queues its parameters again, so that running the same command resumes the study.
    """
    check_config(config, sweep)
    if sampler_name not in SAMPLERS:
        raise ValueError(f"sampler_name must be one of {sorted(SAMPLERS)}, got {sampler_name!r}")
    if sweep:
        space: dict[str, list[Any]] = {"constant": list(SWEEP_VALUES), "value_index": list(range(5))}
        sampler: optuna.samplers.BaseSampler = optuna.samplers.GridSampler(space, seed=sampler_seed)
        n_trials = min(n_trials, len(SWEEP_VALUES) * 5)
    elif sampler_name == "random":
        sampler = optuna.samplers.RandomSampler(seed=sampler_seed)
    else:
        sampler = optuna.samplers.TPESampler(seed=sampler_seed, n_startup_trials=TPE_STARTUP_TRIALS)
    study = optuna.create_study(
        study_name=study_name,
        storage=make_storage(storage, heartbeat_interval, grace_period) if isinstance(storage, str) else storage,
        load_if_exists=True,
        direction="maximize",
        sampler=sampler,
        # A sweep measures every value it lists: nothing is pruned.
        pruner=optuna.pruners.NopPruner() if sweep else optuna.pruners.MedianPruner(3, prune_after(config)),
    )
    recorded = study.user_attrs.get("config")
    asked = json.loads(json.dumps(vars(config), default=str))
    if recorded is None:
        study.set_user_attr("config", asked)
    elif recorded != asked:  # trials of different budgets or settings must not mix in one study
        differ = sorted(k for k in {*recorded, *asked} if recorded.get(k) != asked.get(k))
        raise ValueError(
            f"study {study_name!r} was run with other settings ({', '.join(differ)} differ): use another --study-name"
        )
    finished = (TrialState.COMPLETE, TrialState.PRUNED)
    running: list[optuna.Trial] = []

    def run_trial(trial: optuna.Trial) -> float:
        running[:] = [trial]
        _wait_for_room(study, trial, n_trials, finished, heartbeat_interval)
        try:
            return objective(trial, config, sweep)
        except (optuna.TrialPruned, _StudyFull):
            raise
        except Exception as error:
            trial.set_user_attr("fail_reason", f"{type(error).__name__}: {error}")
            raise

    failures: list[optuna.trial.FrozenTrial] = []

    def stop_after_repeated_failures(study: optuna.Study, trial: optuna.trial.FrozenTrial) -> None:
        running.clear()  # it ended: nothing to queue again
        if SURPLUS in trial.user_attrs:  # not run: the study was full
            study.stop()
            return
        # A trial that fails is retried by the next one; the same failure three times in a row is a set-up error.
        failures[:] = [*failures, trial] if trial.state == TrialState.FAIL else []
        if len(failures) >= MAX_FAILURES_IN_A_ROW or StopAtStep.pending():  # a stop after the trial's training
            study.stop()

    if sum(t.state in finished for t in study.trials) >= n_trials:  # n_trials counts finished trials: none to add
        return study
    quiet = _NoInterruptTraceback()
    handlers = logging.getLogger("optuna").handlers
    for handler in handlers:
        handler.addFilter(quiet)
    try:
        # A stop signal lands at a training step (the trial fails and is queued again) or between two trials, never
        # inside Optuna's bookkeeping (a trial asked for and not yet run would be left running).
        with StopAtStep():
            study.optimize(
                run_trial,
                callbacks=[optuna.study.MaxTrialsCallback(n_trials, states=finished), stop_after_repeated_failures],
                catch=(Exception,),
                gc_after_trial=True,
            )
            StopAtStep.check()
    except KeyboardInterrupt:
        # Optuna has marked the running trial failed: queue its parameters so that a rerun trains them.
        if running and running[0].params:
            study.enqueue_trial(running[0].params, user_attrs={"retry_of": running[0].number})
        raise
    finally:
        for handler in handlers:
            handler.removeFilter(quiet)
    if len(failures) >= MAX_FAILURES_IN_A_ROW:
        reason = failures[-1].user_attrs.get("fail_reason", "see the log above")
        raise RunError(f"{MAX_FAILURES_IN_A_ROW} trials in a row failed, the last with: {reason}")
    return study


#: The user attribute of a trial that was not run because the study already held its finished trials.
SURPLUS = "surplus"


class _StudyFull(Exception):
    """Raised in a trial asked for by a worker while others finished the study's last trials."""


def _wait_for_room(
    study: optuna.Study, trial: optuna.Trial, n_trials: int, finished: tuple[TrialState, ...], poll: float
) -> None:
    """Run ``trial`` only if the trials before it, finished or still running, leave room for it.

    Workers each ask Optuna for a trial before the others' end: with ``n_trials`` 3, two workers would otherwise
    finish a fourth. Optuna cannot take a trial back, so the one not needed ends failed, marked :data:`SURPLUS`,
    and counts for nothing; while a trial before it still runs (and may yet fail), it waits.
    """
    while True:
        before = [t for t in study.get_trials(deepcopy=False) if t.number < trial.number]
        done = sum(t.state in finished for t in before)
        alive = sum(t.state == TrialState.RUNNING for t in before)
        if done + alive < n_trials:
            return
        if done >= n_trials:
            trial.set_user_attr(SURPLUS, f"not run: the study already held {n_trials} finished trials")
            study.stop()
            raise _StudyFull
        for _ in range(max(1, int(min(poll, 5.0) / 0.5))):
            StopAtStep.check()  # a stop while waiting: the trial fails before it samples anything
            time.sleep(0.5)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            optuna.storages.fail_stale_trials(study)  # a killed worker's trial frees its place (heartbeat storages)


class _NoInterruptTraceback(logging.Filter):
    """Optuna logs a Ctrl-C as a failed trial with its whole traceback; the command says it in one line instead."""

    def filter(self, record: logging.LogRecord) -> bool:
        return not (record.exc_info and record.exc_info[0] in (KeyboardInterrupt, _StudyFull))


def write_best(study: optuna.Study, config: TuneConfig, out: Path) -> tuple[Path, Path]:
    """The best trial as JSON and as a ready-to-use rl-zoo3 hyperparameters file."""
    best = study.best_trial
    if "constant" in best.params:  # a sweep: one constant away from the paper's value
        params = {best.params["constant"]: best.user_attrs["value"]}
    else:
        params = sample_params(optuna.trial.FixedTrial(best.params), config.tune_learning_rates)
    # As the trials trained: the shipped entry, the study's --hyperparams, the trial's parameters.
    hp, reward = apply_params({**load_hyperparams(config.algo, config.env_id), **config.hyperparams}, params)
    entry = {k: v for k, v in hp.items() if k not in ("env_wrapper", "replay_buffer_class", "replay_buffer_kwargs")}
    reward["zone_shaping"] = VARIANTS[config.variant]["zone_shaping"]
    entry["env_wrapper"] = [{"sb3_hybrid_ddpg.wrappers.HybridRewardWrapper": reward}]
    entry.update(_zoo_buffer(config, hp, reward))
    out.mkdir(parents=True, exist_ok=True)
    json_path, yaml_path = out / "best_trial.json", out / f"best_{config.algo}.yml"
    save_json(
        json_path,
        {
            "number": best.number,
            "value": best.value,
            "params": best.params,
            "user_attrs": best.user_attrs,
            "hyperparams": entry,
        },
    )
    yaml_path.write_text(
        f"# Best trial {best.number} of study {study.study_name!r} (score {best.value:.4f}).\n"
        + yaml.safe_dump({config.env_id: entry}, sort_keys=False)
    )
    return json_path, yaml_path


def _zoo_buffer(config: TuneConfig, hp: dict[str, Any], reward: dict[str, Any]) -> dict[str, Any]:
    """The replay buffer a trial built (class and kwargs, read back from a model built the same way), as rl-zoo3
    YAML: HER's kwargs go to a HER buffer, the ranked buffer's to a ranked one."""
    env = make_env(config.env_id, config.variant, env_kwargs=hp.get("env_kwargs"), reward_kwargs=reward)
    try:
        model = build_model(
            config.algo, env, config.variant, {**hp, "buffer_size": 100}, seed=0, backend=config.backend
        )
    finally:
        env.close()
    cls = type(model.replay_buffer)
    if cls.__module__.startswith("stable_baselines3.common.buffers"):
        return {}  # SB3's own flat or Dict buffer: the algorithm's default
    name = (
        cls.__name__
        if cls.__module__.startswith("stable_baselines3")
        else (f"importlib.import_module('{cls.__module__}').{cls.__name__}")
    )
    return {"replay_buffer_class": name, "replay_buffer_kwargs": dict(model.replay_buffer_kwargs)}
