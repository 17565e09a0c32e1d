"""The reward-constant study (issue 13): TPE against random search, then the best trials on held-out seeds.

    python benchmarks/tune_study.py run --n-trials 30       # both studies side by side, resumable (one SQLite file)
    python benchmarks/tune_study.py heldout --top 3         # the best TPE trials + references on 5 unseen seeds
    python benchmarks/tune_study.py report                  # figures and results/tune_study/summary.json

``run`` starts the shipped ``python -m sb3_hybrid_ddpg tune`` once per sampler, one process each, on one storage:
each trial trains ``--seeds-per-trial`` seeds (trial n: seeds 3n, 3n + 1, 3n + 2) and scores their mean test
success. Running it again continues both studies to ``--n-trials`` finished trials. ``heldout`` re-trains the best
``--top`` trials of the TPE study, the reward's default constants and DDPG + -d + ranked (the shipped default), side
by side on seeds 1000-1004, which no trial saw (grid.py, 1,000 test episodes at the end). ``report`` draws Optuna's
optimisation history and parameter importances and the best score so far of both samplers.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
import optuna

from sb3_hybrid_ddpg.training import save_json
from sb3_hybrid_ddpg.tuning import apply_params, sample_params

import ablation
import grid
from common import RESULTS, iqm_ci, run_metadata

FOLDER = RESULTS / "tune_study"
SAMPLERS = ("tpe", "random")
HELD_OUT_SEEDS = [1000, 1001, 1002, 1003, 1004]


def tune_command(args: argparse.Namespace, sampler: str) -> list[str]:
    return [
        sys.executable,
        "-m",
        "sb3_hybrid_ddpg",
        "tune",
        "--storage",
        args.storage,
        "--study-name",
        sampler,
        "--sampler",
        sampler,
        "--sampler-seed",
        "0",
        "--variant",
        args.variant,
        "--n-trials",
        str(args.n_trials),
        "--seeds-per-trial",
        str(args.seeds_per_trial),
        "--timesteps",
        str(args.timesteps),
        "--eval-every",
        str(args.timesteps // 5),
        "--eval-episodes",
        str(args.eval_episodes),
        "--eval-max-episode-steps",
        "200",
        "--output-dir",
        str(Path(args.folder) / sampler),
        *(["--hyperparams", args.hyperparams] if args.hyperparams else []),
    ]


def run(args: argparse.Namespace) -> None:
    Path(args.folder).mkdir(parents=True, exist_ok=True)
    save_json(Path(args.folder) / "meta.json", {**run_metadata(), "args": vars(args)})
    processes = [subprocess.Popen(tune_command(args, sampler)) for sampler in SAMPLERS]
    codes = [process.wait() for process in processes]
    if any(codes):
        raise SystemExit(f"a study stopped with exit codes {codes}")


def method_of(variant: str, params: dict[str, Any]) -> str:
    """An ablation method string that trains a trial's parameters (``potential:sparse_reward=12.5,...``)."""
    # sample_params turns the trial's zone1_width into zone1_radius; apply_params splits reward and buffer kwargs.
    hp, reward = apply_params({}, sample_params(optuna.trial.FixedTrial(params)))
    overrides = {**reward, **hp["replay_buffer_kwargs"]}
    # Positional notation: the method parser reads values as YAML, which takes 1e-05 for a string.
    return f"{variant}:" + ",".join(
        f"{k}={np.format_float_positional(v, 8, trim='-')}" for k, v in sorted(overrides.items())
    )


def heldout(args: argparse.Namespace) -> None:
    study = optuna.load_study(study_name="tpe", storage=args.storage)
    done = [t for t in study.trials if t.value is not None and t.state == optuna.trial.TrialState.COMPLETE]
    best = sorted(done, key=lambda t: t.value, reverse=True)[: args.top]
    methods = [method_of(args.variant, t.params) for t in best] + [args.variant, "ranked"]
    config = dict(ablation.CONFIGS["default"])
    config.update(timesteps=args.timesteps, eval_every=args.timesteps // 5, eval_episodes=args.eval_episodes)
    config["checkpoint_episodes"] = args.heldout_episodes
    config["checkpoints"] = [args.timesteps // 4, args.timesteps // 2, args.timesteps]
    folder = Path(args.folder) / "heldout"
    save_json(folder / "trials.json", {m: t.number for m, t in zip(methods, best, strict=False)})
    jobs = [ablation.job(method, seed, config) for seed in HELD_OUT_SEEDS for method in methods]
    if grid.run_grid(grid.train_curve, jobs, folder, address=args.address, workers=args.workers):
        raise SystemExit(1)


def report(args: argparse.Namespace) -> None:
    folder = Path(args.folder)
    studies = {s: optuna.load_study(study_name=s, storage=args.storage) for s in SAMPLERS}
    summary: dict[str, Any] = {**run_metadata(), "studies": {}}
    figure, axis = plt.subplots(figsize=(6, 3.5))
    for sampler, study in studies.items():
        values = [t.value for t in study.trials if t.value is not None]
        axis.plot(np.maximum.accumulate(values), label=f"{sampler} ({len(values)} trials)")
        summary["studies"][sampler] = {"trials": len(values), "best": max(values), "best_params": study.best_params}
        optuna.visualization.matplotlib.plot_optimization_history(study).figure.savefig(
            folder / f"{sampler}_history.png", dpi=110, bbox_inches="tight"
        )
        if len(values) > 1:
            optuna.visualization.matplotlib.plot_param_importances(study).figure.savefig(
                folder / f"{sampler}_importances.png", dpi=110, bbox_inches="tight"
            )
        plt.close("all")
    axis.set(xlabel="finished trial", ylabel="best score so far (mean test success of 3 seeds)")
    axis.legend()
    figure.savefig(folder / "tpe_vs_random.png", dpi=110, bbox_inches="tight")
    held = {}
    for path in sorted((folder / "heldout").glob("*_seed*.json")):
        record = json.loads(path.read_text())
        if record.get("finished"):
            held.setdefault(record["method"], []).append(record["curve"][-1]["success_rate"])
    summary["heldout"] = {m: {"success": v, "iqm_ci": iqm_ci(v)} for m, v in held.items()}
    save_json(folder / "summary.json", summary)
    print(json.dumps(summary["studies"], indent=2), json.dumps(summary["heldout"], indent=2), sep="\n")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("step", choices=["run", "heldout", "report"])
    parser.add_argument("--n-trials", type=int, default=30, help="finished trials per study")
    parser.add_argument("--seeds-per-trial", type=int, default=3)
    parser.add_argument("--timesteps", type=int, default=15000, help="env steps per seed")
    parser.add_argument("--eval-episodes", type=int, default=50, help="test episodes of a trial's evaluations")
    parser.add_argument("--variant", default="potential", help="the hybrid-reward variant tuned")
    parser.add_argument("--top", type=int, default=3, help="best TPE trials re-measured on held-out seeds")
    parser.add_argument("--heldout-episodes", type=int, default=1000, help="test episodes at the held-out checkpoints")
    parser.add_argument("--hyperparams", help="JSON overrides of the YAML entry (smoke runs)")
    parser.add_argument("--folder", default=str(FOLDER))
    grid.add_arguments(parser)
    args = parser.parse_args()
    args.storage = f"sqlite:///{Path(args.folder).resolve() / 'tune.db'}"
    {"run": run, "heldout": heldout, "report": report}[args.step](args)


if __name__ == "__main__":
    main()
