"""One trial of a tuning study (:mod:`sb3_hybrid_ddpg.tuning`): its settings, the constants it samples, the seeds it
trains through the package's run path and the score it reports."""

from __future__ import annotations

import json
import os
import socket
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import optuna
from stable_baselines3.common.callbacks import BaseCallback

from .buffers import RewardRankedReplayBuffer
from .callbacks import PeriodicEvaluation
from .config import VARIANTS, load_hyperparams, reward_kwargs_of, zoo_dict
from .evaluation import evaluate
from .factory import build_model, make_env
from .ranking import own_constants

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
    from .settings import check_overrides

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

    class LastTest(BaseCallback):
        def _on_step(self) -> bool:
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
            callbacks=[callback, LastTest()],
            backend=config.backend,
        )
        # The training episodes as the run logged them (its episodes.json), not a second log of our own.
        logged = json.loads((Path(folder) / "run" / "episodes.json").read_text())
    return callback.last, [(e["length"], float(e.get("is_success", 0.0))) for e in logged]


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


def prune_after(config: TuneConfig) -> int:
    """The step from which the median pruner may stop a trial: after its first seed's whole run, or half the budget
    with one seed. Early tests score about 0 for every trial, so pruning there prunes on noise: with pruning from the
    first test, most of the first finished trials of a 3-seed study were pruned, many at the first test
    (the study: benchmarks/results/tune_study_pruned_early/tune.db). A trial's best report so far counts,
    so a trial whose first seed scored well is not stopped by the next seed's early tests."""
    return config.timesteps if config.seeds_per_trial > 1 else config.timesteps // 2
