"""Optuna trials per hour with 1 and 2 worker processes sharing one storage.

    python benchmarks/tune_scaling.py [--trials-per-worker 6] [--repeats 2] [--timesteps 1500]

Each measurement starts W `python -m sb3_hybrid_ddpg tune` processes on a fresh SQLite study that
should hold W x trials-per-worker finished trials. Two throughputs: the study's (its trials over the span
from its first trial's start to its last trial's end; process start-up excluded) and the steady-state one
(each worker's trials over that worker's own span, summed: no staggered start, no tail where one worker
has stopped and the other finishes the last trial; the tail shrinks as a study gets longer). The 1- and
2-worker measurements alternate, and the figures are the median ratios of their throughputs. Two controls
run in each repeat: two processes of pure Python against one (the CPUs' limit), and two plain training
processes (a trial's training without Optuna) against one (the limit for this workload on this machine).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from multiprocessing import Pool
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from optuna.trial import FrozenTrial

from common import RESULTS, save

SMALL = {"learning_starts": 300, "env_kwargs": {"max_episode_steps": 100}}
TRAIN_STEPS = 1500  # as many as one trial of the default --timesteps


def measure(workers: int, trials_per_worker: int, timesteps: int) -> dict[str, float]:
    """Finished trials per hour: over the study's span, and summed over the workers' own spans."""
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
        return {"study": per_hour(trials), "steady": sum(per_hour(ts) for ts in by_worker(trials).values())}


def per_hour(trials: list[FrozenTrial]) -> float:
    """From the first trial's start to the last one's end: process start-up is not the study's throughput."""
    ends = [t.datetime_complete for t in trials if t.datetime_complete is not None]
    starts = [t.datetime_start for t in trials if t.datetime_start is not None]
    elapsed = (max(ends) - min(starts)).total_seconds()
    return len(trials) / elapsed * 3600


def by_worker(trials: list[FrozenTrial]) -> dict[str, list[FrozenTrial]]:
    groups: dict[str, list[FrozenTrial]] = {}
    for trial in trials:
        groups.setdefault(trial.user_attrs["worker"], []).append(trial)
    return groups


def spin(_: int) -> float:
    start = time.perf_counter()
    total = 0
    for i in range(10_000_000):
        total += i
    return time.perf_counter() - start


def train(_: int) -> float:
    """Seconds for one trial's training alone, without Optuna: the same workload as a trial (the run path a trial
    trains through, into a folder of its own, without its tests)."""
    import torch

    from sb3_hybrid_ddpg.config import load_hyperparams
    from sb3_hybrid_ddpg.runs import train_run

    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as folder:
        start = time.perf_counter()
        train_run(
            Path(folder) / "run",
            variant="paper",  # tune's default variant
            timesteps=TRAIN_STEPS,
            entry={**load_hyperparams("ddpg"), **SMALL},
            checkpoint_every=TRAIN_STEPS,
            eval_episodes=0,
            verbose=0,
        )
        return time.perf_counter() - start


def ceiling(work: Callable[[int], float]) -> float:
    """How much two processes of ``work`` get done together against one."""
    one = work(0)
    with Pool(2) as pool:
        two = max(pool.map(work, [0, 1]))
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
        row = {f"{kind}_{w}": rates[w][kind] for w in (1, 2) for kind in ("study", "steady")}
        row.update(
            study_ratio=rates[2]["study"] / rates[1]["study"],
            steady_ratio=rates[2]["steady"] / rates[1]["steady"],
            cpu_ceiling=ceiling(spin),  # the CPUs' limit
            training_ceiling=ceiling(train),  # the limit for this workload
        )
        rows.append(row)
        print(
            f"repeat {repeat}: 1 worker {rates[1]['study']:.0f} trials/h, 2 workers {rates[2]['study']:.0f} trials/h "
            f"(study {row['study_ratio']:.2f}x, steady state {row['steady_ratio']:.2f}x); "
            f"two processes vs one: pure Python {row['cpu_ceiling']:.2f}x, plain training {row['training_ceiling']:.2f}x",
            flush=True,
        )
    median = {k: float(np.median([r[k] for r in rows])) for k in rows[0]}
    print(
        f"median: {median['study_1']:.0f} -> {median['study_2']:.0f} trials/h, study {median['study_ratio']:.2f}x, "
        f"steady state {median['steady_ratio']:.2f}x (target >= 1.8x); two processes vs one: pure Python "
        f"{median['cpu_ceiling']:.2f}x, plain training (no Optuna) {median['training_ceiling']:.2f}x"
    )
    figure, axis = plt.subplots(figsize=(5, 3.5))
    x = np.arange(2)
    for offset, kind in ((-0.2, "study"), (0.2, "steady")):
        values = [median[f"{kind}_1"], median[f"{kind}_2"]]
        axis.bar(x + offset, values, width=0.4, label=f"{kind}: {median[f'{kind}_ratio']:.2f}x")
    axis.set_xticks(x, ["1 worker", "2 workers"])
    axis.set_ylabel("finished trials per hour")
    axis.set_title("Optuna on one SQLite storage")
    axis.legend()
    save(
        "tune_scaling",
        {"trials_per_worker": args.trials_per_worker, "timesteps": args.timesteps, "repeats": rows, "median": median},
        figure,
    )


def tune_section() -> list[str]:
    path = RESULTS / "tune_scaling.json"
    if not path.exists():
        return []
    data = json.loads(path.read_text())
    m = data["median"]
    return [
        "## Tuning scaling",
        "",
        f"`python benchmarks/tune_scaling.py --trials-per-worker {data['trials_per_worker']} --repeats {len(data['repeats'])} "
        f"--timesteps {data['timesteps']}` — `tune` workers on one SQLite study, {data['trials_per_worker']} trials "
        f"per worker of {data['timesteps']} env steps each, {len(data['repeats'])} alternating repeats "
        f"(commit `{data['commit']}`, {data['machine']['cpus']} CPUs).",
        "",
        "| workers | finished trials / hour, study span (median) | summed over the workers' own spans (median) |",
        "| --- | --- | --- |",
        f"| 1 | {m['study_1']:.0f} | {m['steady_1']:.0f} |",
        f"| 2 | {m['study_2']:.0f} | {m['steady_2']:.0f} |",
        "",
        "| repeat | study ratio | steady-state ratio | two vs one: pure Python | two vs one: plain training |",
        "| --- | --- | --- | --- | --- |",
        *(
            f"| {i} | {r['study_ratio']:.2f}x | {r['steady_ratio']:.2f}x | {r['cpu_ceiling']:.2f}x | "
            f"{r['training_ceiling']:.2f}x |"
            for i, r in enumerate(data["repeats"])
        ),
        "",
        f"Median ratios: study **{m['study_ratio']:.2f}x**, steady state **{m['steady_ratio']:.2f}x** (target ≥ 1.8x: "
        f"{'met' if m['steady_ratio'] >= 1.8 else 'not met'}). Two processes against one, in the same repeats: pure "
        f"Python {m['cpu_ceiling']:.2f}x, plain training without Optuna {m['training_ceiling']:.2f}x, so the study "
        f"gets {m['steady_ratio'] / m['training_ceiling']:.0%} of what this workload itself scales to here. The study "
        "span includes the staggered start and the tail in which one worker has stopped and the other finishes the "
        "last trial; the steady-state figure leaves them out.",
        "",
        "![tuning scaling](img/tune_scaling.png)",
        "",
    ]


if __name__ == "__main__":
    main()
