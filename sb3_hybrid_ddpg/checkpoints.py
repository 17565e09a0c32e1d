"""A run's checkpoints and logs across its parts: ``checkpoints/step_<n>/`` written atomically and read back, and
SB3's ``progress.csv``, ``<rank>.monitor.csv``, TensorBoard clock and the episode log continued after a resume
instead of restarted (:func:`sb3_hybrid_ddpg.runs.train_run`)."""

from __future__ import annotations

import csv
import importlib.util
import json
import os
import shutil
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import CSVOutputFormat, Logger, TensorBoardOutputFormat
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.vec_env import VecEnv, VecNormalize

from .config import NORMALIZATION, normalize_kwargs
from .rundir import RunError, save_json


def save_normalization(model: OffPolicyAlgorithm, folder: Path) -> None:
    normalizer = model.get_vec_normalize_env()
    if normalizer is not None:  # beside model.zip, where rl-zoo3 and this package's export read it
        normalizer.save(str(folder / NORMALIZATION))


def write_checkpoint(out: Path, model: OffPolicyAlgorithm, episodes: list[dict[str, Any]]) -> Path:
    """Write ``checkpoints/step_<n>/`` atomically (a hidden folder, synced, then renamed) and drop older ones."""
    folder = out / "checkpoints"
    final = folder / f"step_{model.num_timesteps}"
    partial = folder / f".step_{model.num_timesteps}.partial"
    shutil.rmtree(partial, ignore_errors=True)
    partial.mkdir(parents=True)
    try:
        model.save(partial / "model.zip")
        model.save_replay_buffer(partial / "replay_buffer.pkl")
        save_normalization(model, partial)
        save_json(partial / "episodes.json", episodes)
        for path in partial.iterdir():  # survive a lost machine, not only a killed process
            with open(path, "rb") as file:
                os.fsync(file.fileno())
    except BaseException:  # a full disk, an interrupt: the half-written copy does not hold on to the space
        shutil.rmtree(partial, ignore_errors=True)
        raise
    shutil.rmtree(final, ignore_errors=True)
    os.replace(partial, final)
    for old in folder.iterdir():
        if old != final:
            shutil.rmtree(old, ignore_errors=True)
    return final


def has_checkpoint(out: str | Path) -> bool:
    """Whether ``out`` holds a checkpoint that :func:`train_run` with ``resume=True`` continues from."""
    return latest_checkpoint(Path(out)) is not None


def latest_checkpoint(out: Path) -> Path | None:
    """The newest whole checkpoint: a folder named ``step_<n>`` (half-written ones are still hidden)."""
    complete = [p for p in (out / "checkpoints").glob("step_*") if (p / "replay_buffer.pkl").is_file()]
    return max(complete, key=steps_of, default=None)


def steps_of(checkpoint: Path) -> int:
    return int(checkpoint.name.removeprefix("step_"))


def load_checkpoint(cls: type[OffPolicyAlgorithm], checkpoint: Path, env: VecEnv) -> OffPolicyAlgorithm:
    try:
        model = cls.load(checkpoint / "model.zip", env=env)
        if (checkpoint / "replay_buffer.pkl").is_file():  # always in a checkpoint; in a finished run if it kept one
            model.load_replay_buffer(checkpoint / "replay_buffer.pkl")
    except Exception as error:
        raise RunError(f"damaged checkpoint {checkpoint}: {error}") from error
    model._last_obs = None  # start a fresh episode: the envs are new
    return model


def restore_logs(out: Path, episodes: list[dict[str, Any]], steps: int, n_envs: int) -> None:
    """Cut ``monitor.csv`` and ``progress.csv`` back to the checkpoint, so no row is counted twice after a resume."""
    for rank in range(n_envs):
        path = out / f"{rank}.monitor.csv"
        if path.is_file():
            lines = path.read_text().splitlines(keepends=True)
            kept = 2 + sum(1 for e in episodes if e["env"] == rank)  # the JSON header and the column names first
            path.write_text("".join(lines[:kept]))
    progress = out / "progress.csv"
    if progress.is_file():
        with open(progress, newline="") as file:
            rows = list(csv.reader(file))
        if rows:
            column = rows[0].index("time/total_timesteps") if "time/total_timesteps" in rows[0] else None
            kept_rows = [r for r in rows[1:] if column is None or (r[column] and float(r[column]) <= steps)]
            with open(progress, "w", newline="") as file:
                csv.writer(file).writerows([rows[0], *kept_rows])


class ContinuedCSV(CSVOutputFormat):
    """SB3's ``progress.csv`` writer, continuing the rows of an earlier part of the run instead of starting anew."""

    def __init__(self, filename: str) -> None:
        with open(filename, newline="") as file:
            rows = list(csv.reader(file))
        super().__init__(filename)  # truncates
        if rows:
            self.keys = list(rows[0])
            csv.writer(self.file, lineterminator="\n").writerows(rows)
            self.file.flush()


def run_logger(out: Path, resumed: bool) -> Logger:
    progress = str(out / "progress.csv")
    table = ContinuedCSV(progress) if resumed and os.path.isfile(progress) else CSVOutputFormat(progress)
    # TensorBoard where it is installed (the [extra] that `train` needs; a tune trial or an API call may lack it).
    has_tensorboard = importlib.util.find_spec("tensorboard") is not None
    return Logger(str(out), [table, *([TensorBoardOutputFormat(str(out / "tb"))] if has_tensorboard else [])])


def elapsed_before(out: Path) -> float:
    """The last ``time/time_elapsed`` of ``progress.csv``: the seconds the run had trained before a resume."""
    try:
        with open(out / "progress.csv", newline="") as file:
            rows = list(csv.DictReader(file))
        return max((float(r["time/time_elapsed"]) for r in rows if r.get("time/time_elapsed")), default=0.0)
    except (OSError, ValueError, KeyError):
        return 0.0


class ContinuedClock(BaseCallback):
    """SB3's ``time/time_elapsed`` continuing across a resume instead of restarting at 0."""

    def __init__(self, elapsed_s: float) -> None:
        super().__init__()
        self.elapsed_ns = int(elapsed_s * 1e9)

    def _on_training_start(self) -> None:
        self.model.start_time -= self.elapsed_ns

    def _on_step(self) -> bool:
        return True


class EpisodeLog(BaseCallback):
    """Append one dict per finished training episode: env steps so far, env index, length, return, success."""

    def __init__(self, episodes: list[dict[str, Any]]) -> None:
        super().__init__()
        self.episodes = episodes

    def _on_step(self) -> bool:
        if not np.isfinite(self.locals["actions"]).all():  # an env that takes NaN actions: stop at the first one
            raise FloatingPointError(f"the policy's actions are not finite: {self.locals['actions']}")
        for rank, info in enumerate(self.locals["infos"]):
            if "episode" in info:
                episode = {
                    "timesteps": self.num_timesteps,
                    "env": rank,
                    "length": int(info["episode"]["l"]),
                    "return": float(info["episode"]["r"]),
                }
                if "is_success" in info:
                    episode["is_success"] = float(info["is_success"])
                self.episodes.append(episode)
        return True


class Checkpoints(BaseCallback):
    def __init__(self, out: Path, every: int, episodes: list[dict[str, Any]]) -> None:
        super().__init__()
        self.out, self.every, self.episodes = out, every, episodes
        self.last = 0

    def _on_training_start(self) -> None:
        self.last = self.num_timesteps

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        # Here, not in _on_step: SB3 stores a step's transition after the step's callbacks, before the rollout ends.
        if self.num_timesteps - self.last >= self.every:
            write_checkpoint(self.out, self.model, self.episodes)  # type: ignore[arg-type]
            self.last = self.num_timesteps


def save_model(model: OffPolicyAlgorithm, path: Path) -> None:
    partial = path.with_name(f".{path.stem}.partial.zip")
    model.save(partial)
    os.replace(partial, path)


def is_finished(out: str | Path) -> bool:
    """Whether ``out`` holds a finished run."""
    run_file = Path(out) / "run.json"
    return run_file.is_file() and json.loads(run_file.read_text()).get("status") == "finished"


def resumable_run(out: Path, timesteps: int | None) -> dict[str, Any]:
    """The run.json of a run that ``resume`` continues: one with a checkpoint, or a finished one to extend."""
    if is_finished(out):
        run = json.loads((out / "run.json").read_text())
        trained = run["trained_timesteps"]
        if timesteps is None or timesteps <= trained:
            raise RunError(
                f"{out} holds a finished run of {trained} steps: to train it further, resume it with timesteps above "
                f"{trained} (--resume --timesteps), or train into another folder"
            )
        return run
    if not (out / "run.json").is_file():
        raise RunError(f"no checkpoint to resume from in {out}")
    run = json.loads((out / "run.json").read_text())
    # An extension stopped before its first checkpoint: the finished run's files are still there to start from.
    checkpoint = latest_checkpoint(out)
    if checkpoint is None and not ("extended_from" in run and (out / "model.zip").is_file()):
        raise RunError(f"no checkpoint to resume from in {out}")
    at = steps_of(checkpoint) if checkpoint is not None else run["trained_timesteps"]
    if timesteps is not None and timesteps < at:  # it would end short, marked finished, its buffer deleted
        raise RunError(f"{out}: the run is at {at} steps, above --timesteps {timesteps}: resume with at least {at}")
    return run


def normalized(env: VecEnv, hyperparams: dict[str, Any], checkpoint: Path | None) -> VecEnv:
    """``env`` in rl-zoo3's ``VecNormalize`` where the entry asks for it (``normalize``), with the statistics of the
    checkpoint a resumed run continues from."""
    kwargs = normalize_kwargs(hyperparams)
    if kwargs is None:
        return env
    saved = None if checkpoint is None else checkpoint / NORMALIZATION
    return VecNormalize.load(str(saved), env) if saved is not None and saved.is_file() else VecNormalize(env, **kwargs)
