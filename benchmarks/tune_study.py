"""The reward-constant study (issue 13): TPE against random search, the best trials on held-out seeds, the sweeps.

    python benchmarks/tune_study.py run --n-trials 25       # both studies side by side, resumable (one SQLite file)
    python benchmarks/tune_study.py heldout --top 3         # the best trials + references on 5 unseen seeds
    python benchmarks/tune_study.py sweep                   # the paper's one-at-a-time sweeps (Figs. 7-10)

``run`` starts the shipped ``python -m sb3_hybrid_ddpg tune`` once per sampler, one process each, on one storage:
each trial trains ``--seeds-per-trial`` seeds (trial n: seeds 3n, 3n + 1, 3n + 2) and scores their mean test
success. Running it again continues both studies to ``--n-trials`` finished trials. ``heldout`` re-trains the best
``--top`` trials of the TPE study, the best random one, the tuned variant with the paper's constants, the paper's
method as printed and DDPG + -d + ranked (the shipped default), side by side on seeds 1000-1004, which no trial saw
(grid.py, 1,000 test episodes at the end). ``sweep`` runs ``tune --sweep`` (two workers on one grid) on the paper's
method. ``python -m benchmarks.pages`` writes the page (``pages/tune_study_page.py``).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import optuna
from jobs import KUKA, job, protocol
from tasks import BUFFER_KEYS

from sb3_hybrid_ddpg.rundir import save_json
from sb3_hybrid_ddpg.trials import SWEEP_VALUES, apply_params, sample_params

import grid
from common import RESULTS, run_metadata

FOLDER = RESULTS / "tune_study"
SAMPLERS = ("tpe", "random")
HELD_OUT_SEEDS = [1000, 1001, 1002, 1003, 1004]


def tune_command(args: argparse.Namespace, study_name: str, *options: str) -> list[str]:
    """The shipped ``tune`` command of one study on the shared storage, with the study's own ``options``."""
    return [
        sys.executable,
        "-m",
        "sb3_hybrid_ddpg",
        "tune",
        "--storage",
        args.storage,
        "--study-name",
        study_name,
        "--timesteps",
        str(args.timesteps),
        "--eval-every",
        str(args.timesteps // 5),
        "--eval-episodes",
        str(args.eval_episodes),
        "--eval-max-episode-steps",
        "200",
        "--output-dir",
        str(Path(args.folder) / study_name),
        *options,
        *(["--hyperparams", args.hyperparams] if args.hyperparams else []),
    ]


def run_processes(commands: list[list[str]]) -> None:
    processes = [subprocess.Popen(command) for command in commands]
    codes = [process.wait() for process in processes]
    if any(codes):
        raise SystemExit(f"a study stopped with exit codes {codes}")


def run(args: argparse.Namespace) -> None:
    Path(args.folder).mkdir(parents=True, exist_ok=True)
    save_json(Path(args.folder) / "meta.json", {**run_metadata(), "args": vars(args)})
    # Different sampler seeds: TPE's start-up trials are a RandomSampler of its seed, the same seed would repeat them.
    options = [
        "--variant",
        args.variant,
        "--n-trials",
        str(args.n_trials),
        "--seeds-per-trial",
        str(args.seeds_per_trial),
    ]
    run_processes(
        [
            tune_command(args, sampler, "--sampler", sampler, "--sampler-seed", str(index), *options)
            for index, sampler in enumerate(SAMPLERS)
        ]
    )


def sweep(args: argparse.Namespace) -> None:
    """The paper's one-at-a-time sweeps of its own method (paper shaping + ranked): two workers on one grid."""
    Path(args.folder).mkdir(parents=True, exist_ok=True)
    save_json(Path(args.folder) / "meta_sweep.json", {**run_metadata(), "args": vars(args)})
    options = [
        "--variant",
        "paper",
        "--n-trials",
        str(len(SWEEP_VALUES) * 5),
        "--seeds-per-trial",
        str(args.sweep_seeds),
    ]
    command = tune_command(args, "sweep", "--sweep", "--sampler-seed", "0", *options)
    run_processes([command, command])


def method_of(variant: str, params: dict[str, Any]) -> str:
    """An ablation method string that trains a trial's parameters (``potential:sparse_reward=12.5,...``)."""
    # sample_params turns the trial's zone1_width into zone1_radius; apply_params splits reward and buffer kwargs.
    hp, reward = apply_params({}, sample_params(optuna.trial.FixedTrial(params)))
    overrides = {**reward, **hp["replay_buffer_kwargs"]}
    return f"{variant}:{_overrides(overrides)}"


def _overrides(overrides: dict[str, float]) -> str:
    # Positional notation: the method parser reads values as YAML, which takes 1e-05 for a string.
    return ",".join(f"{k}={np.format_float_positional(v, 8, trim='-')}" for k, v in sorted(overrides.items()))


def best_trials(study: optuna.Study, n: int) -> list[optuna.trial.FrozenTrial]:
    done = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    return sorted(done, key=lambda t: float(t.values[0]), reverse=True)[:n]


def heldout(args: argparse.Namespace) -> None:
    studies = {s: optuna.load_study(study_name=s, storage=args.storage) for s in SAMPLERS}
    picks = [("tpe", t) for t in best_trials(studies["tpe"], args.top)] + [
        ("random", t) for t in best_trials(studies["random"], 1)
    ]
    # method -> what it is: the best trials, the tuned variant with the wrapper's (the paper's) constants, the paper's
    # full method as printed, and the shipped default (-d + ranked buffer).
    methods = {method_of(args.variant, t.params): f"{sampler} trial {t.number}" for sampler, t in picks}
    methods[args.variant] = f"{args.variant}, paper constants"
    # The control: the best trial's discount and buffer constants on -d, so that only the reward differs.
    best = picks[0][1].params
    control = {k: best[k] for k in ("gamma", *BUFFER_KEYS) if k in best}
    methods[f"ranked:{_overrides(control)}"] = (
        f"-d + ranked with {picks[0][0]} trial {picks[0][1].number}'s γ and buffer"
    )
    methods.update(TABLE_1_METHODS)
    config = protocol(KUKA, timesteps=args.timesteps, eval_every=args.timesteps // 5, eval_episodes=args.eval_episodes)
    config["checkpoint_episodes"] = args.heldout_episodes
    config["checkpoints"] = [args.timesteps]  # 1,000 test episodes at the end, the curve's tests on eval_episodes
    folder = Path(args.folder) / "heldout"
    folder.mkdir(parents=True, exist_ok=True)
    save_json(folder / "methods.json", methods)
    runs = [job(KUKA, method, seed, config) for seed in HELD_OUT_SEEDS for method in methods]
    if grid.run_grid(grid.train_curve, runs, folder, address=args.address, workers=args.workers):
        raise SystemExit(1)


#: The Table 1 analogue on the held-out seeds, with both readings of the paper's "original" reward: the paper's
#: reward x buffer grid (Table 1: original 43.76 % < reward 61.34 % < buffer 70.96 % < both 91.27 %).
TABLE_1_METHODS = {
    "original": "-d, SB3 buffer",
    "original:reward_type=sparse": "sparse -1 / 0, SB3 buffer",
    "hybrid": "hybrid reward (paper shaping), SB3 buffer",
    "ranked": "-d + ranked (shipped default)",
    "ranked:reward_type=sparse": "sparse + ranked",
    "paper": "the paper's method: hybrid (paper shaping) + ranked, paper constants",
}
#: (baseline reward, its ranked-buffer row): the paper's rows original, reward, buffer, both for each reading.
TABLE_1_READINGS = {
    "dense -d": ("original", "ranked"),
    "sparse -1 / 0": ("original:reward_type=sparse", "ranked:reward_type=sparse"),
}
PAPER_TABLE_1 = (0.4376, 0.6134, 0.7096, 0.9127)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("step", choices=["run", "heldout", "sweep"])
    parser.add_argument("--n-trials", type=int, default=25, help="finished trials per study")
    parser.add_argument("--seeds-per-trial", type=int, default=3)
    parser.add_argument("--timesteps", type=int, default=15000, help="env steps per seed")
    parser.add_argument("--eval-episodes", type=int, default=50, help="test episodes of a trial's evaluations")
    parser.add_argument("--variant", default="potential", help="the hybrid-reward variant tuned")
    parser.add_argument("--sweep-seeds", type=int, default=2, help="seeds per value of the sweeps")
    parser.add_argument("--top", type=int, default=3, help="best TPE trials re-measured on held-out seeds")
    parser.add_argument("--heldout-episodes", type=int, default=1000, help="test episodes at the held-out checkpoints")
    parser.add_argument("--hyperparams", help="JSON overrides of the YAML entry (smoke runs)")
    parser.add_argument("--folder", default=str(FOLDER))
    grid.add_arguments(parser)
    args = parser.parse_args()
    args.storage = f"sqlite:///{Path(args.folder).resolve() / 'tune.db'}"
    {"run": run, "heldout": heldout, "sweep": sweep}[args.step](args)


if __name__ == "__main__":
    main()
