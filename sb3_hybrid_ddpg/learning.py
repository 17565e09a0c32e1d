"""A run's last two phases (:func:`~sb3_hybrid_ddpg.runs.train_run`'s): learn on to the total, with a checkpoint at a
stop and at the end and a run whose weights went non-finite marked diverged; then the final files and the
evaluation."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import torch as th
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

from .callbacks import StopAtStep
from .checkpoints import run_logger, save_model, save_normalization, write_checkpoint
from .evaluation import evaluate
from .plots import plot_learning_curve
from .rundir import RunError, save_json


def learn(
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
            if not diverged(model):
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


def diverged(model: OffPolicyAlgorithm) -> bool:
    """Whether any weight of the policy (actor and critic) is NaN or infinite."""
    return not all(bool(th.isfinite(p).all()) for p in model.policy.parameters())


def finish(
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
