"""Optuna studies for the reward and buffer constants (paper §4.1), from one process to many machines."""

from __future__ import annotations

import importlib.util
import json
import logging
import os
import random
import socket
import tempfile
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import optuna
import sqlalchemy
import yaml
from optuna.storages import JournalStorage, RDBStorage, RetryHeartbeatStaleTrialCallback
from optuna.storages.journal import JournalFileBackend
from optuna.trial import TrialState
from stable_baselines3.common.callbacks import BaseCallback

from .buffers import RewardRankedReplayBuffer, own_constants
from .callbacks import PeriodicEvaluation, StopAtStep
from .config import VARIANTS, load_hyperparams, reward_kwargs_of, zoo_dict
from .evaluation import evaluate
from .factory import build_model, make_env
from .rundir import save_json
from .runs import RunError

#: Failed trials in a row after which a study stops: the same error each time is a set-up error, not bad luck.
MAX_FAILURES_IN_A_ROW = 3
SAMPLERS = ("tpe", "random")
#: TPE's first trials are random draws; the median pruner waits for 3 (its own start-up).
TPE_STARTUP_TRIALS = 5
#: The paper's one-at-a-time sweeps (Figs. 7-10): values around its choice (the middle one).
SWEEP_VALUES: dict[str, list[float]] = {
    "sparse_reward": [10.0, 20.0, 30.0, 40.0, 50.0],
    "direction_reward": [0.001, 0.002, 0.003, 0.004, 0.005],
    "zone1_reward": [0.0, 0.5, 1.0, 1.5, 2.0],
    "zone2_reward": [1.0, 3.0, 5.0, 7.0, 9.0],
}


@dataclass
class TuneConfig:
    """What one study trains and how it scores a trial.

    :param algo: ``ddpg``, ``td3`` or ``sac``
    :param env_id: the registered Gymnasium id trained and evaluated
    :param variant: the training variant whose reward and buffer constants are tuned
    :param timesteps: env steps per trial
    :param eval_every: env steps between two intermediate evaluations (reported to the pruner)
    :param eval_episodes: deterministic test episodes per evaluation
    :param eval_max_episode_steps: step limit of a test episode (the paper's 1,000 by default)
    :param tune_learning_rates: also sample the learning rate
    :param seed: trial ``n`` trains seeds ``seed + n * seeds_per_trial`` up to ``seed + (n + 1) * seeds_per_trial - 1``
    :param seeds_per_trial: seeds a trial trains one after the other; its score is their mean (seeds of one
        configuration spread widely in test success, docs/tuning.md: one seed's score is mostly noise)
    :param hyperparams: overrides of the rl-zoo3 entry (tests shrink the networks and buffers)
    :param backend: ``sb3``, or ``sbx`` (SBX's class of ``algo``, JAX)
    """

    algo: str = "ddpg"
    env_id: str = "KukaReach-v0"
    variant: str = "paper"
    timesteps: int = 10_000
    eval_every: int = 2_500
    eval_episodes: int = 20
    eval_max_episode_steps: int = 1000
    tune_learning_rates: bool = False
    seed: int = 0
    seeds_per_trial: int = 1
    hyperparams: dict[str, Any] = field(default_factory=dict)
    backend: str = "sb3"


def sample_reward_params(trial: optuna.trial.BaseTrial) -> dict[str, Any]:
    """The ``HybridRewardWrapper`` part of the search space: the four reward constants and the zone radii."""
    zone2_radius = trial.suggest_float("zone2_radius", 0.03, 0.08)
    return {
        "sparse_reward": trial.suggest_float("sparse_reward", 1.0, 100.0, log=True),
        "direction_reward": trial.suggest_float("direction_reward", 1e-4, 0.1, log=True),
        "zone1_reward": trial.suggest_float("zone1_reward", 0.0, 5.0),
        "zone2_reward": trial.suggest_float("zone2_reward", 0.0, 20.0),
        "zone2_radius": zone2_radius,
        "zone1_radius": zone2_radius + trial.suggest_float("zone1_width", 0.01, 0.15),
    }


def sample_params(trial: optuna.trial.BaseTrial, tune_learning_rates: bool = False) -> dict[str, Any]:
    """The search space: the four reward constants, the zone radii, the discount (the algorithm's and the potential
    shaping's: the paper shaping's hover trap depends on it) and the buffer's three constants."""
    params = {
        **sample_reward_params(trial),
        "gamma": trial.suggest_float("gamma", 0.9, 0.99),
        "priority_weight": trial.suggest_float("priority_weight", 0.0, 1.0),
        "priority_fraction": trial.suggest_float("priority_fraction", 0.05, 0.5),
        "drop_fraction": trial.suggest_float("drop_fraction", 0.0, 0.5),
    }
    if tune_learning_rates:
        params["learning_rate"] = trial.suggest_float("learning_rate", 1e-4, 3e-3, log=True)
    return params


def sweep_params(trial: optuna.Trial) -> dict[str, Any]:
    """One constant away from the paper's value, the others at it (for ``GridSampler``)."""
    name = trial.suggest_categorical("constant", list(SWEEP_VALUES))
    index = trial.suggest_int("value_index", 0, len(SWEEP_VALUES[name]) - 1)
    trial.set_user_attr("value", SWEEP_VALUES[name][index])
    return {name: SWEEP_VALUES[name][index]}


def apply_params(hyperparams: dict[str, Any], params: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """Split sampled params into (hyperparams with buffer kwargs and learning rate, reward kwargs)."""
    hp = dict(hyperparams)
    buffer_keys = set(own_constants(RewardRankedReplayBuffer))
    hp["replay_buffer_kwargs"] = {
        **zoo_dict(hp.get("replay_buffer_kwargs")),
        **{k: v for k, v in params.items() if k in buffer_keys},
    }
    for key in ("learning_rate", "gamma"):
        if key in params:
            hp[key] = params[key]
    # gamma goes to both: the potential shaping must discount as the algorithm does.
    reward = {**reward_kwargs_of(hp), **{k: v for k, v in params.items() if k not in buffer_keys | {"learning_rate"}}}
    return hp, reward


class _ReportEvaluations(PeriodicEvaluation):
    """Evaluate every ``eval_every`` steps, report to the trial and stop it when the pruner says so."""

    def __init__(self, trial: optuna.Trial, config: TuneConfig, offset: int = 0) -> None:
        super().__init__(
            config.env_id, config.eval_every, config.eval_episodes, {"max_episode_steps": config.eval_max_episode_steps}
        )
        self.trial, self.config, self.offset = trial, config, offset

    def on_result(self, steps: int, result: dict[str, float]) -> None:
        # The n-th seed of a trial reports at steps n * timesteps + t: the same seed index of every trial is compared.
        self.trial.report(score(result, self.config), self.offset + steps)
        if self.trial.should_prune():
            raise optuna.TrialPruned()


def score(result: dict[str, float], config: TuneConfig) -> float:
    """Test success rate, with a shorter mean episode length (time to reach) as the tie-breaker."""
    return result["success_rate"] - 1e-3 * result["mean_episode_length"] / config.eval_max_episode_steps


def searched_names(config: TuneConfig, sweep: bool = False) -> set[str]:
    """The names a trial sets: the sampled search space's (or the sweep's constants)."""
    if sweep:
        return set(SWEEP_VALUES)
    verbosity = optuna.logging.get_verbosity()
    optuna.logging.set_verbosity(optuna.logging.WARNING)  # an in-memory study, only to read the sampled names
    try:
        trial = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0)).ask()
    finally:
        optuna.logging.set_verbosity(verbosity)
    return set(sample_params(trial, config.tune_learning_rates))


def check_config(config: TuneConfig, sweep: bool = False) -> None:
    """Refuse, before any trial or storage, what ``train`` refuses and any override of a searched value."""
    given = {
        *config.hyperparams,
        *zoo_dict(config.hyperparams.get("replay_buffer_kwargs")),
        *reward_kwargs_of(config.hyperparams),
    }
    overridden = sorted(given & searched_names(config, sweep))
    if overridden:
        raise ValueError(
            f"hyperparams {', '.join(overridden)}: the study samples {'it' if len(overridden) == 1 else 'them'}, and "
            "each trial's value would replace yours; leave them out (or tune them in a study of your own)"
        )
    if VARIANTS.get(config.variant, {}).get("zone_shaping") is None:
        tunable = sorted(v for v, spec in VARIANTS.items() if spec["zone_shaping"])
        raise ValueError(f"variant must use the hybrid reward to tune it, one of {tunable}; got {config.variant!r}")
    if not (isinstance(config.seeds_per_trial, int) and config.seeds_per_trial >= 1):
        raise ValueError(f"seeds_per_trial must be an integer >= 1, got {config.seeds_per_trial!r}")
    # The env and the reward on it, built once before any trial: a bad id or a flat env without a distance is one
    # error here, not a traceback per trial written into the study.
    from .runs import check_overrides

    entry = {**load_hyperparams(config.algo, config.env_id), **config.hyperparams}
    check_overrides(entry, config.variant, 1)
    env = make_env(config.env_id, config.variant, env_kwargs=entry.get("env_kwargs"))
    try:  # every value train refuses up front, refused here before three failed trials say it
        build_model(config.algo, env, config.variant, entry, backend=config.backend)
    finally:
        env.close()


def objective(trial: optuna.Trial, config: TuneConfig, sweep: bool = False) -> float:
    """Train the trial's seeds through the same code path as ``train``; return the mean of their final scores."""
    params = sweep_params(trial) if sweep else sample_params(trial, config.tune_learning_rates)
    seeds = [config.seed + trial.number * config.seeds_per_trial + i for i in range(config.seeds_per_trial)]
    trial.set_user_attr("seed", seeds[0])
    trial.set_user_attr("seeds", seeds)
    trial.set_user_attr("worker", f"{socket.gethostname()}:{os.getpid()}")  # who ran it, in multi-machine studies
    hp, reward = apply_params({**load_hyperparams(config.algo, config.env_id), **config.hyperparams}, params)
    results, scores = [], []
    successes, convergence = 0.0, []
    for index, seed in enumerate(seeds):
        result, episodes = _train_seed(trial, config, hp, reward, seed, index * config.timesteps)
        results.append(result)
        scores.append(score(result, config))
        successes += sum(s for _, s in episodes)
        convergence.append(convergence_episode([length for length, _ in episodes]))
    for key in results[
        0
    ]:  # the mean over the seeds that have it (a time to reach needs a reach); per seed: seed_scores
        values = [r[key] for r in results if isinstance(r.get(key), int | float) and not isinstance(r[key], bool)]
        trial.set_user_attr(key, float(np.mean(values)) if values else None)
    trial.set_user_attr("seed_scores", scores)
    trial.set_user_attr("training_successes", successes / len(seeds))
    known = [c for c in convergence if c is not None]
    trial.set_user_attr("convergence_episode", float(np.median(known)) if known else None)
    return float(np.mean(scores))


def _train_seed(
    trial: optuna.Trial, config: TuneConfig, hp: dict[str, Any], reward: dict[str, Any], seed: int, offset: int
) -> tuple[dict[str, float], list[tuple[float, float]]]:
    """One seed of a trial, trained by :func:`~sb3_hybrid_ddpg.runs.train_run` (the one run path) in a folder of
    its own that goes once the seed is done: its final test result and its training episodes (length, success)."""
    from .runs import train_run

    callback = _ReportEvaluations(trial, config, offset)
    episodes: list[tuple[float, float]] = []

    class Episodes(BaseCallback):
        def _on_step(self) -> bool:
            episodes.extend(
                (i["episode"]["l"], float(i.get("is_success", 0.0))) for i in self.locals["infos"] if "episode" in i
            )
            return True

        def _on_training_end(self) -> None:
            if not callback.last:  # no periodic test fell on a step: the trained model's
                callback.last = evaluate(
                    self.model,
                    config.env_id,
                    n_episodes=config.eval_episodes,
                    env_kwargs={"max_episode_steps": config.eval_max_episode_steps},
                )
            if not _finite(self.model):
                raise FloatingPointError("the policy's parameters are not finite (diverged training)")

    # The trial's reward constants as an rl-zoo3 entry gives them: the shaping discounts with the entry's gamma.
    entry = {**hp, "env_wrapper": [{"sb3_hybrid_ddpg.wrappers.HybridRewardWrapper": reward}]}
    with tempfile.TemporaryDirectory(prefix=f"trial{trial.number}_seed{seed}_") as folder:
        train_run(
            Path(folder) / "run",
            algo=config.algo,
            env_id=config.env_id,
            variant=config.variant,
            timesteps=config.timesteps,
            seed=seed,
            entry=entry,
            checkpoint_every=config.timesteps,  # a trial is short: the final checkpoint only
            eval_episodes=0,  # the trial's own tests, above
            verbose=0,
            callbacks=[callback, Episodes()],
            backend=config.backend,
        )
    return callback.last, episodes


def _finite(model: Any) -> bool:
    """Whether every weight of ``model``'s networks is finite: its torch parameters, or SBX's flax train states."""
    leaves = [p.detach().numpy() for p in model.policy.parameters()]
    if not leaves:  # SBX: the policy is a torch module without torch parameters
        import jax

        states = [getattr(model.policy, name) for name in ("actor_state", "qf_state") if hasattr(model.policy, name)]
        leaves = jax.tree_util.tree_leaves([state.params for state in states])
    return bool(leaves) and all(np.isfinite(np.asarray(leaf)).all() for leaf in leaves)


def convergence_episode(lengths: list[float], window: int = 100, tolerance: float = 0.1) -> int | None:
    """The paper's "convergence round": the first episode after which the ``window``-episode mean length
    stays within ``tolerance`` of its final value (None with fewer than ``window`` episodes)."""
    if len(lengths) < window:
        return None
    means = np.convolve(lengths, np.ones(window) / window, mode="valid")
    outside = np.flatnonzero(np.abs(means - means[-1]) > tolerance * means[-1])
    return int(window + (outside[-1] + 1 if len(outside) else 0))


def make_storage(url: str, heartbeat_interval: int = 30, grace_period: int = 120) -> optuna.storages.BaseStorage:
    """Any Optuna storage: an RDB URL (``sqlite:///``, ``postgresql://``) with heartbeats and retries of
    the trials of killed workers, or ``journal:<path>`` for Optuna's journal file storage.

    ``postgresql://`` goes to whichever PostgreSQL driver is installed (SQLAlchemy 2.1 maps it to psycopg 3 only).

    :raises ValueError: a URL that names no storage, or a file in a folder that does not exist
    """
    if url.startswith("journal:"):
        path = Path(url[len("journal:") :])
        if not path.name:
            raise ValueError("storage journal: needs a file, e.g. journal:runs/tune.log")
        if not path.parent.is_dir():
            raise ValueError(f"storage {url}: folder {path.parent} does not exist")
        return JournalStorage(JournalFileBackend(str(path)))
    try:
        parsed = sqlalchemy.engine.make_url(url)
    except sqlalchemy.exc.ArgumentError:
        raise ValueError(
            f"storage {url!r} is not a database URL (sqlite:///file.db, postgresql://user:password@host/db) "
            "nor journal:<file>"
        ) from None
    if parsed.drivername.startswith("sqlite") and parsed.database in (None, "", ":memory:"):
        # Its heartbeat thread opens a connection of its own, to another, empty database; and the study is gone
        # at exit, shared with no other worker.
        raise ValueError(
            f"storage {url}: an in-memory database is lost when the command ends; name a file, "
            "e.g. sqlite:///runs/tune.db"
        )
    if parsed.drivername == "sqlite" and parsed.database:
        folder = Path(parsed.database).parent
        if not folder.is_dir():
            raise ValueError(f"storage {url}: folder {folder} does not exist")
    if parsed.drivername == "postgresql" and importlib.util.find_spec("psycopg") is None:
        url = parsed.set(drivername="postgresql+psycopg2").render_as_string(hide_password=False)
    for attempt in range(5):
        try:
            with warnings.catch_warnings():
                # Heartbeats are marked experimental in Optuna 5; they are what requeues a killed worker's trial.
                warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
                return RDBStorage(
                    url,
                    heartbeat_interval=heartbeat_interval,
                    grace_period=grace_period,
                    heartbeat_stale_trial_callback=RetryHeartbeatStaleTrialCallback(max_retry=2),
                )
        except ImportError as error:  # no driver for the URL's database
            raise RunError(f"storage {parsed.render_as_string()}: {error}") from None
        except sqlalchemy.exc.SQLAlchemyError as error:
            # Workers started together on a new database race to create its schema: the loser retries.
            if attempt == 4:
                raise RunError(f"storage {parsed.render_as_string()}: {getattr(error, 'orig', error)}") from None
            time.sleep(0.5 + random.random())
    raise AssertionError("unreachable")


def prune_after(config: TuneConfig) -> int:
    """The step from which the median pruner may stop a trial: after its first seed's whole run, or half the budget
    with one seed. Early tests score about 0 for every trial, so pruning there prunes on noise: with pruning from the
    first test, most of the first finished trials of a 3-seed study were pruned, many at the first test
    (the study: benchmarks/results/tune_study_pruned_early/tune.db). A trial's best report so far counts,
    so a trial whose first seed scored well is not stopped by the next seed's early tests."""
    return config.timesteps if config.seeds_per_trial > 1 else config.timesteps // 2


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


def plot_sweep(study: optuna.Study, path: Path) -> None:
    """Figs. 7-10: convergence episode and number of training successes per value of each constant; the paper's
    value (the wrapper's default) in orange."""
    import matplotlib.pyplot as plt

    from .wrappers import PRESETS

    paper = PRESETS["paper"]
    trials = [t for t in study.trials if t.state == TrialState.COMPLETE and "constant" in t.params]
    figure, axes = plt.subplots(1, len(SWEEP_VALUES), figsize=(4 * len(SWEEP_VALUES), 3.2))
    for axis, name in zip(axes, SWEEP_VALUES, strict=True):
        rows = sorted((t.user_attrs["value"], t) for t in trials if t.params["constant"] == name)
        labels = [f"{v:g}" for v, _ in rows]
        colors = ["tab:orange" if v == paper[name] else "tab:blue" for v, _ in rows]
        axis.bar(labels, [t.user_attrs.get("training_successes", 0) for _, t in rows], color=colors)
        axis.set_title(f"{name} (paper: {paper[name]:g})")
        axis.set_ylabel("training successes")
        twin = axis.twinx()
        twin.plot(labels, [t.user_attrs.get("convergence_episode") or np.nan for _, t in rows], "o-", color="tab:red")
        twin.set_ylabel("convergence episode", color="tab:red")
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)
