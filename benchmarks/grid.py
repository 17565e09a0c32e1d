"""Many training runs on Ray: this laptop with nothing to start, or a cluster with ``--address`` (docs/grid.md: how to
run it, why Ray, where the records land, how a killed run resumes).

Each job is one training run, a dict with a ``name``; the driver writes its record (``records.py``: the schema) to
``<folder>/<name>.json`` atomically when the run finishes, and skips finished records when run again. A worker that
shares the folder trains in ``<folder>/runs/<name>/`` through the package's run path, checkpointing and writing the
record (``finished: false``) at each test, so a run whose worker died resumes from its last test. ``sb3_hybrid_ddpg``
(and the envs' packages) must be installed on every machine; this folder travels to the workers as Ray's
``working_dir``.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import shutil
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import records

from sb3_hybrid_ddpg.rundir import save_json

from common import STARTED, run_metadata

BENCHMARKS = Path(__file__).resolve().parent
#: Retries of a run whose worker died (killed, out of memory, machine lost); an exception raised by the run
#: itself is not retried: it would fail again.
MAX_RETRIES = 3


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--address",
        help="a running Ray cluster to fan out over ('auto' on one of its machines, or <head>:6379); "
        "default: start one on this machine",
    )
    parser.add_argument(
        "--workers", type=int, default=os.cpu_count() or 1, help="runs at a time on this machine (no --address)"
    )


def is_finished(path: Path) -> bool:
    try:
        return bool(json.loads(path.read_text()).get("finished"))
    except (OSError, ValueError):
        return False


def command_line() -> str:
    """This process's command, as typed from the repository root."""
    script = Path(sys.argv[0]).resolve()
    if script.is_relative_to(BENCHMARKS.parent):
        script = script.relative_to(BENCHMARKS.parent)
    return shlex.join(["python", str(script), *sys.argv[1:]])


def stored_hyperparams(hyperparams: dict[str, Any]) -> dict[str, Any]:
    """The JSON part of a run's hyperparameters, as its record stores them."""
    kept = {k: v for k, v in hyperparams.items() if isinstance(v, (int, float, str, list, dict))}
    return json.loads(json.dumps(kept))


def changed_hyperparams(job: dict[str, Any], path: Path) -> str:
    """``key: stored -> now`` for each hyperparameter of a finished record that its job now resolves otherwise."""
    stored = json.loads(path.read_text()).get("hyperparams")
    if stored is None:
        return ""
    now = stored_hyperparams(job["hyperparams"])
    return ", ".join(
        f"{key}: {stored.get(key)!r} -> {now.get(key)!r}"
        for key in sorted(set(stored) | set(now))
        if stored.get(key) != now.get(key)
    )


def run_grid(
    run: Callable[[dict[str, Any]], dict[str, Any]],
    jobs: list[dict[str, Any]],
    folder: Path,
    address: str | None = None,
    workers: int | None = None,
    save: Callable[[Path, dict[str, Any]], None] = records.save,
) -> int:
    """Run every job whose record is not finished in ``folder``; return how many failed.

    :param run: takes a job, returns its record (``finished`` is set here); importable by name from this folder
    :param save: writes a record (a training run's, by default: ``records.save``)
    :param address: a Ray cluster's address; ``None`` starts a local one with ``workers`` CPUs
    """
    import ray

    folder.mkdir(parents=True, exist_ok=True)
    names = [job["name"] for job in jobs]
    if len(set(names)) != len(names):
        raise ValueError(f"job names must be unique, got {sorted(n for n in names if names.count(n) > 1)}")
    todo = [job for job in jobs if not is_finished(folder / f"{job['name']}.json")]
    print(f"{len(jobs) - len(todo)} of {len(jobs)} runs already done; results in {folder}", flush=True)
    for job in jobs:
        if job not in todo and (changed := changed_hyperparams(job, folder / f"{job['name']}.json")):
            print(f"kept {job['name']}: trained with other hyperparameters than its method gives now ({changed})")
    if not todo:
        return 0
    # Every record carries the command that made it and the commit it ran at (read once: commits made while the
    # grid runs are not its code).
    provenance = {"command": command_line(), **STARTED}
    # Ray runs its workers at niceness 15: beside anything else on the machine (a test, another study) they starve
    # (a 10 s run took 4 min here). A local cluster gets the niceness of the runs measured before it; a cluster's
    # machines set it when started (RAY_worker_niceness=0 ray start ...).
    local: dict[str, Any] = {"num_cpus": workers, "_system_config": {"worker_niceness": 0}} if address is None else {}
    ray.init(
        address=address,
        include_dashboard=False,
        runtime_env={"working_dir": str(BENCHMARKS), "excludes": ["results/", "__pycache__/"]},
        **local,
    )
    try:
        remote = ray.remote(num_cpus=1, max_retries=MAX_RETRIES, retry_exceptions=False)(run)
        pending = {remote.remote({**job, "folder": str(folder)}): job for job in todo}
        slots = max(1, int(ray.cluster_resources().get("CPU", 1)))
        start, done, failed = time.monotonic(), 0, 0
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            job = pending.pop(ready[0])
            try:
                record = ray.get(ready[0])
            except (ray.exceptions.RayTaskError, ray.exceptions.WorkerCrashedError) as error:
                failed += 1
                print(f"failed: {job['name']}: {str(error).strip().splitlines()[-1]}", flush=True)
                continue
            save(folder / f"{job['name']}.json", {**record, **provenance, "finished": True})
            done += 1
            left = len(pending)
            eta = (time.monotonic() - start) / done * left  # runs finish at the rate seen so far
            print(
                f"done: {job['name']} | {done + failed} of {len(todo)} ({failed} failed), "
                f"{min(slots, left)} running, {max(0, left - slots)} waiting, ETA {eta / 60:.0f} min",
                flush=True,
            )
        return failed
    finally:
        ray.shutdown()


def launch(
    folder: Path,
    jobs: list[dict[str, Any]],
    latest: dict[str, Any],
    accumulated: dict[str, Any],
    address: str | None,
    workers: int | None,
) -> None:
    """Record this invocation in ``<folder>/meta.json`` and run ``jobs`` through :func:`train_curve`; exit non-zero
    when a run failed. One folder, many invocations: the lists and dicts of ``accumulated`` (methods, tasks) add to
    what earlier ones recorded; the machine, the versions and ``latest`` are this one's; what only earlier ones
    recorded (a task study's ``tasks`` in a folder that a KukaReach-v0 study shares) stays."""
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "meta.json"
    known = json.loads(path.read_text()) if path.exists() else {}
    merged = {
        key: {**known.get(key, {}), **value}
        if isinstance(value, dict)
        else [*known.get(key, []), *(v for v in value if v not in known.get(key, []))]
        for key, value in accumulated.items()
    }
    save_json(path, {**known, **run_metadata(), **latest, **merged})
    if failed := run_grid(train_curve, jobs, folder, address=address, workers=workers):
        raise SystemExit(f"{failed} runs failed; run the command again to retry them")


def train_curve(job: dict[str, Any]) -> dict[str, Any]:
    """Train one run through the package's run path (``sb3_hybrid_ddpg.runs.train_run``: checkpoints, resume) and
    test it every ``eval_every`` steps; return its record (the curve and the episodes).

    A job holds ``name``, ``method``, ``algo``, ``variant``, ``env_id``, ``seed``, ``hyperparams`` (the whole
    entry), ``env_kwargs``, ``reward_kwargs``, ``her``, ``gym_packages``, optionally ``test_env_kwargs``, and
    ``config``: ``timesteps``, ``eval_every``, ``eval_episodes``, ``checkpoints`` (steps tested on
    ``checkpoint_episodes`` instead), ``test_max_steps`` (the test episodes' limit; ``None``: the env's own) and
    optionally ``episodes`` (stop after that many training episodes). Test episodes are deterministic, on the env's
    native reward, seeds 10,000 + i; their time is left out of ``train_s``.

    With ``folder`` (a driver that shares the folder), the run lives in ``<folder>/runs/<name>/`` and checkpoints at
    every test: a run whose worker died resumes from its last test instead of starting again.
    """
    import importlib
    import tempfile

    import torch
    from tasks import BUFFER_KEYS, split_method

    from sb3_hybrid_ddpg.callbacks import PeriodicEvaluation
    from sb3_hybrid_ddpg.checkpoints import latest_checkpoint, steps_of
    from sb3_hybrid_ddpg.ranking import own_constants
    from sb3_hybrid_ddpg.runs import train_run

    torch.set_num_threads(1)  # two threads per process collapse as soon as anything else runs
    os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1")  # SBX's
    for package in job.get("gym_packages", ()):
        importlib.import_module(package)
    config, env_id = job["config"], job["env_id"]
    hyperparams = {k: v for k, v in job["hyperparams"].items() if k != "n_envs"}  # rl-zoo3's key: an argument here
    hyperparams["env_kwargs"] = dict(job["env_kwargs"])
    if job["reward_kwargs"]:  # the hybrid reward's constants, as an rl-zoo3 entry gives them
        hyperparams["env_wrapper"] = [{"sb3_hybrid_ddpg.wrappers.HybridRewardWrapper": dict(job["reward_kwargs"])}]
    shared = bool(job.get("folder")) and Path(job["folder"]).is_dir()
    partial = Path(job["folder"]) / f"{job['name']}.json" if shared else None
    run_dir = Path(job["folder"]) / "runs" / job["name"] if shared else Path(tempfile.mkdtemp()) / job["name"]
    checkpoint = latest_checkpoint(run_dir)
    resume = checkpoint is not None
    if not resume and run_dir.is_dir() and not (run_dir / "run.json").is_file():
        # This grid's own folder, left by a worker killed before the run was built: nothing in it to keep (and
        # train_run's overwrite refuses a folder without a run.json of ours).
        shutil.rmtree(run_dir)
    record: dict[str, Any] = {
        "schema": records.SCHEMA,
        **{k: job[k] for k in ("method", "algo", "variant", "env_id", "seed", "config")},
        "task": job.get("task"),
        "her": job.get("her", False),
        **({"backend": job["backend"]} if "backend" in job else {}),
        "hyperparams": stored_hyperparams(job["hyperparams"]),
        "curve": [],
    }
    if checkpoint is not None and partial is not None and partial.is_file():  # the curve up to the checkpoint
        steps = steps_of(checkpoint)  # later points are redone
        before = records.load(partial)
        record["curve"] = [c for c in before["curve"] if c["timesteps"] <= steps]
        record["resumed_from"] = [*before.get("resumed_from", []), steps]
    last = record["curve"][-1] if record["curve"] else {"wall_s": 0.0, "train_s": 0.0}
    test_env_kwargs = dict(job.get("test_env_kwargs", {}))  # the task's own settings (a success radius, say)
    if config.get("test_max_steps"):
        test_env_kwargs["max_episode_steps"] = config["test_max_steps"]
    start = time.perf_counter() - last["wall_s"]

    class Curve(PeriodicEvaluation):
        def _on_training_start(self) -> None:
            # The training episodes so far, as the run's own log (the checkpoint's) has them.
            self.trained_episodes = len(json.loads((checkpoint / "episodes.json").read_text())) if checkpoint else 0
            tested = record["curve"][-1]["timesteps"] if record["curve"] else 0
            if self.num_timesteps > tested and self.is_test_step(self.num_timesteps):  # a checkpoint not yet tested
                self.test()
            # Read back from what was built, not copied from the job: what the buffer actually took.
            model: Any = self.model
            record["buffer_class"] = type(model.replay_buffer).__name__
            record["buffer_kwargs"] = {
                k: v for k, v in (model.replay_buffer_kwargs or {}).items() if isinstance(v, (bool, int, float, str))
            }
            if hasattr(model.replay_buffer, "fractions_of"):  # EpisodeRankedHerReplayBuffer: its own constants too
                own = own_constants(type(model.replay_buffer))
                record["buffer_kwargs"].update({name: getattr(model.replay_buffer, name) for name in own})
            # A method's buffer key that the buffer built did not take (PER's alpha on uniform HER): never a record
            # named for a constant it did not train with.
            given = set(split_method(job["method"])[1]) & BUFFER_KEYS
            if dropped := sorted(given - set(model.replay_buffer_kwargs or {})):
                raise ValueError(f"{job['method']}: {record['buffer_class']} takes no {', '.join(dropped)}")

        def on_result(self, steps: int, result: dict[str, float]) -> None:
            wall = time.perf_counter() - start
            point = {**result, "timesteps": steps, "wall_s": wall, "train_s": wall - self.evaluating_s}
            buffer: Any = self.model.replay_buffer  # type: ignore[attr-defined]
            if hasattr(buffer, "priority_share"):  # EpisodeRankedHerReplayBuffer: the priority set's transitions
                point["priority_share"] = buffer.priority_share
            record["curve"].append(point)
            if partial is not None:  # the driver shares the folder: the run can be watched, and resumed from here
                records.save(partial, {**record, "finished": False})
            score = result.get("success_rate", result["mean_return"])
            print(f"{job['name']}: {steps} steps, {score:.2f}", flush=True)

        def _on_step(self) -> bool:
            self.trained_episodes += sum("episode" in info for info in self.locals["infos"])
            stop = self.trained_episodes >= config.get("episodes", float("inf"))
            if stop or self.num_timesteps >= config["timesteps"]:  # stopped by the episodes, or the end: tested
                if stop and self.num_timesteps not in self.checkpoints:
                    self.checkpoints.append(self.num_timesteps)
                    config["checkpoints"] = list(self.checkpoints)  # the record says where the run was tested
                self.test()
            elif self.is_test_step(self.num_timesteps):
                self.test()
            return not stop

        def _on_training_end(self) -> None:
            buffer: Any = self.model.replay_buffer  # type: ignore[attr-defined]
            if hasattr(buffer, "trivial_episodes"):  # EpisodeRankedHerReplayBuffer: how often one succeeds at once
                record["episodes_trivial"] = [buffer.trivial_episodes, buffer.finished_episodes]

    curve = Curve(env_id, config["eval_every"], config["eval_episodes"], test_env_kwargs, config["checkpoints"],
                  config["checkpoint_episodes"])  # fmt: skip
    curve.evaluating_s = last["wall_s"] - last["train_s"]  # a resumed run's tests so far
    try:
        train_run(
            run_dir,
            algo=job["algo"],
            env_id=env_id,
            variant=job["variant"],
            timesteps=config["timesteps"],
            seed=job["seed"],
            n_envs=int(job["hyperparams"].get("n_envs", 1)),
            her=job.get("her", False),
            entry=None if resume else hyperparams,  # a resumed run continues with its run.json
            # A checkpoint at each test: a resumed run redoes at most one interval.
            checkpoint_every=config["eval_every"],
            resume=resume,
            overwrite=not resume and run_dir.exists(),  # a run that died before its first checkpoint starts again
            eval_episodes=0,  # the tests above are the run's evaluation
            verbose=0,
            gym_packages=list(job.get("gym_packages", ())),
            callbacks=[curve],
            backend=job.get("backend", "sb3"),
        )
        # The training episodes as the run logged them (its episodes.json), not a second log of our own.
        logged = json.loads((run_dir / "episodes.json").read_text())
        record["episodes"] = [
            records.episode(e["timesteps"], e["length"], e.get("is_success"), e["return"]) for e in logged
        ]
    finally:
        if not shared:  # a worker elsewhere: its run folder goes with it, the record comes back to the driver
            shutil.rmtree(run_dir.parent, ignore_errors=True)
    record["wall_s"] = time.perf_counter() - start
    return record
