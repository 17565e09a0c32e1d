"""Optuna trials per hour with 1 and 2 worker processes sharing one storage.

    python benchmarks/tune_scaling.py [--trials-per-worker 6] [--repeats 2] [--timesteps 1500]

Each measurement starts W `python -m sb3_hybrid_ddpg tune` processes on a fresh SQLite study that
should hold W x trials-per-worker finished trials, and times the study from its first trial's start to
its last trial's end (process start-up excluded). The 1- and
2-worker measurements alternate, and the figure is the median ratio of their throughputs.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from multiprocessing import Pool
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from common import save

SMALL = {"learning_starts": 300, "env_kwargs": {"max_episode_steps": 100}}


def measure(workers: int, trials_per_worker: int, timesteps: int) -> float:
    """Finished trials per hour."""
    with tempfile.TemporaryDirectory() as folder:
        total = workers * trials_per_worker
        command = [
            sys.executable,
            "-m",
            "sb3_hybrid_ddpg",
            "tune",
            "--storage",
            f"sqlite:///{folder}/tune.db",
            "--n-trials",
            str(total),
            "--timesteps",
            str(timesteps),
            "--eval-every",
            str(timesteps),
            "--eval-episodes",
            "5",
            "--eval-max-episode-steps",
            "100",
            "--hyperparams",
            json.dumps(SMALL),
            "--output-dir",
            folder,
        ]
        logs = [Path(folder) / f"worker{i}.log" for i in range(workers)]
        processes = [
            subprocess.Popen(command, cwd=folder, stdout=log.open("w"), stderr=subprocess.STDOUT) for log in logs
        ]
        for process, log in zip(processes, logs, strict=True):
            if process.wait() != 0:
                raise RuntimeError(f"a worker failed:\n{log.read_text()[-3000:]}")
        import optuna

        study = optuna.load_study(study_name="kuka-reach", storage=f"sqlite:///{folder}/tune.db")
        trials = [t for t in study.trials if t.state.is_finished() and t.state.name != "FAIL"]
        # From the first trial's start to the last one's end: process start-up is not the study's throughput.
        elapsed = (max(t.datetime_complete for t in trials) - min(t.datetime_start for t in trials)).total_seconds()
        return len(trials) / elapsed * 3600


def spin(_: int) -> float:
    start = time.perf_counter()
    total = 0
    for i in range(10_000_000):
        total += i
    return time.perf_counter() - start


def cpu_ceiling() -> float:
    """How much two processes of pure Python get done together against one: the machine's own limit."""
    one = spin(0)
    with Pool(2) as pool:
        two = max(pool.map(spin, [0, 1]))
    return 2 * one / two


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--trials-per-worker", type=int, default=6)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--timesteps", type=int, default=1500)
    args = parser.parse_args()
    rows = []
    for repeat in range(args.repeats):
        order = (1, 2) if repeat % 2 == 0 else (2, 1)
        rates = {w: measure(w, args.trials_per_worker, args.timesteps) for w in order}
        ceiling = cpu_ceiling()
        rows.append(
            {"one_worker": rates[1], "two_workers": rates[2], "ratio": rates[2] / rates[1], "cpu_ceiling": ceiling}
        )
        print(
            f"repeat {repeat}: 1 worker {rates[1]:.0f} trials/h, 2 workers {rates[2]:.0f} trials/h, "
            f"ratio {rates[2] / rates[1]:.2f}x; two pure-Python processes vs one: {ceiling:.2f}x",
            flush=True,
        )
    median = {k: float(np.median([r[k] for r in rows])) for k in rows[0]}
    print(
        f"median: {median['one_worker']:.0f} -> {median['two_workers']:.0f} trials/h, {median['ratio']:.2f}x "
        f"(target >= 1.8x); the machine's ceiling: {median['cpu_ceiling']:.2f}x"
    )
    figure, axis = plt.subplots(figsize=(4.5, 3.5))
    axis.bar(["1 worker", "2 workers"], [median["one_worker"], median["two_workers"]], color=["tab:gray", "tab:blue"])
    axis.set_ylabel("finished trials per hour")
    axis.set_title(f"Optuna on one SQLite storage: {median['ratio']:.2f}x")
    save(
        "tune_scaling",
        {"trials_per_worker": args.trials_per_worker, "timesteps": args.timesteps, "repeats": rows, "median": median},
        figure,
    )


if __name__ == "__main__":
    main()
