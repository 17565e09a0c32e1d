"""The reward-constant study (issue 13): TPE against random search, the best trials on held-out seeds, the sweeps.

    python benchmarks/tune_study.py run --n-trials 25       # both studies side by side, resumable (one SQLite file)
    python benchmarks/tune_study.py heldout --top 3         # the best trials + references on 5 unseen seeds
    python benchmarks/tune_study.py sweep                   # the paper's one-at-a-time sweeps (Figs. 7-10)
    python benchmarks/tune_study.py report                  # docs/tuning_study.md and results/tune_study/summary.json

``run`` starts the shipped ``python -m sb3_hybrid_ddpg tune`` once per sampler, one process each, on one storage:
each trial trains ``--seeds-per-trial`` seeds (trial n: seeds 3n, 3n + 1, 3n + 2) and scores their mean test
success. Running it again continues both studies to ``--n-trials`` finished trials. ``heldout`` re-trains the best
``--top`` trials of the TPE study, the best random one, the tuned variant with the paper's constants, the paper's
method as printed and DDPG + -d + ranked (the shipped default), side by side on seeds 1000-1004, which no trial saw
(grid.py, 1,000 test episodes at the end). ``sweep`` runs ``tune --sweep`` (two workers on one grid) on the paper's
method. ``report`` writes the page with Optuna's optimisation history and parameter importances, the best score so
far of both samplers, the held-out table with the goal check and the sweeps.
"""

from __future__ import annotations

import argparse
import itertools
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
import optuna
from jobs import KUKA, KUKA_METHODS, job, protocol
from tasks import BUFFER_KEYS, split_method

from sb3_hybrid_ddpg.config import VARIANTS
from sb3_hybrid_ddpg.rundir import save_json
from sb3_hybrid_ddpg.trials import SWEEP_VALUES, apply_params, sample_params
from sb3_hybrid_ddpg.tuning import TPE_STARTUP_TRIALS, plot_sweep
from sb3_hybrid_ddpg.wrappers import PRESETS

import grid
from common import ALPHA, RESULTS, compare, iqm_ci, run_metadata

FOLDER = RESULTS / "tune_study"
DOCS = Path(__file__).resolve().parents[1] / "docs"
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


def _value(value: float | None) -> str:
    return "—" if value is None else f"{value:.4g}"


def _pct(value: float) -> str:
    return f"{100 * value:.1f} %"


def study_section(studies: dict[str, optuna.Study], images: Path) -> tuple[list[str], dict[str, Any]]:
    """Both samplers' trials, their best so far, and TPE against random after TPE's start-up trials."""
    figure, axis = plt.subplots(figsize=(6, 3.5))
    summary: dict[str, Any] = {}
    rows, after_startup = [], {}
    for sampler, study in studies.items():
        finished = [t for t in study.trials if t.state.is_finished()]
        complete = [t for t in finished if t.state == optuna.trial.TrialState.COMPLETE]
        pruned = sum(t.state == optuna.trial.TrialState.PRUNED for t in finished)
        best_so_far = np.maximum.accumulate([t.value if t.value is not None else 0.0 for t in finished])
        axis.plot(np.arange(1, len(finished) + 1), best_so_far, label=f"{sampler} ({len(finished)} trials)")
        best = study.best_trial
        after_startup[sampler] = [float(t.values[0]) for t in complete if t.number >= TPE_STARTUP_TRIALS]
        marks = [f"{best_so_far[n - 1]:.3f}" if len(best_so_far) >= n else "—" for n in (5, 10, 15, 20, 25)]
        rows.append(
            f"| {sampler} | {len(finished)} | {len(complete)} / {pruned} | {' / '.join(marks)} | {best.value:.3f} "
            f"(trial {best.number}; seeds {_pcts(best.user_attrs.get('seed_scores', []))}) |"
        )
        summary[sampler] = {"trials": len(finished), "pruned": pruned, "best": best.value, "best_trial": best.number}
        summary[sampler]["best_params"] = best.params
        for name, plot in (("history", "plot_optimization_history"), ("importances", "plot_param_importances")):
            if name == "importances" and len(complete) < 2:
                continue
            getattr(optuna.visualization.matplotlib, plot)(study).figure.savefig(
                images / f"tuning_{sampler}_{name}.png", dpi=110, bbox_inches="tight"
            )
            plt.close("all")
    axis.set(xlabel="finished trial", ylabel="best score so far (mean of 3 seeds)")
    axis.legend()
    figure.savefig(images / "tuning_tpe_vs_random.png", dpi=110, bbox_inches="tight")
    plt.close(figure)
    lines = [
        "| sampler | finished trials | complete / pruned | best so far after 5 / 10 / 15 / 20 / 25 trials | best score |",
        "|---|---|---|---|---|",
        *rows,
        "",
    ]
    if all(len(v) >= 2 for v in after_startup.values()):
        probability, p_value = compare(after_startup["tpe"], after_startup["random"])
        summary["tpe_vs_random"] = {"probability_of_improvement": probability, "p": p_value}
        lines += [
            f"Complete trials from trial {TPE_STARTUP_TRIALS} on (TPE's first {TPE_STARTUP_TRIALS} are random draws): TPE"
            f" {len(after_startup['tpe'])}, median score {np.median(after_startup['tpe']):.3f}; random"
            f" {len(after_startup['random'])}, median {np.median(after_startup['random']):.3f}. P(a TPE trial scores"
            f" above a random one) = {probability:.2f}, Mann-Whitney p = {p_value:.3f}.",
            "",
        ]
    return lines, summary


def _pcts(values: list[float]) -> str:
    return " / ".join(_pct(v) for v in values)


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
#: The issue-13 goal: the hybrid reward + ranked buffer at this mean test success on the held-out seeds, and no worse
#: than -d + ranked side by side (Mann-Whitney, two-sided, at ALPHA).
GOAL = 0.98


def heldout_section(folder: Path, images: Path) -> tuple[list[str], dict[str, Any]]:
    methods = json.loads((folder / "methods.json").read_text())
    runs: dict[str, list[dict[str, Any]]] = {m: [] for m in methods}
    for path in sorted(folder.glob("*_seed*.json")):
        record = json.loads(path.read_text())
        if record.get("finished") and record["method"] in runs:
            runs[record["method"]].append(record)
    reference = [r["curve"][-1]["success_rate"] for r in runs["ranked"]]
    rows, goal_rows, summary = [], [], {}
    figure, axis = plt.subplots(figsize=(7, 4))
    for method, records in runs.items():
        if not records:
            continue
        records.sort(key=lambda r: r["seed"])
        values = [r["curve"][-1]["success_rate"] for r in records]
        iqm, low, high = iqm_ci(values)
        versus, probability, p_value = "—", 0.5, 1.0
        if method != "ranked" and len(reference) >= 2 and len(values) >= 2:
            probability, p_value = compare(values, reference)
            versus = f"{probability:.2f}, {p_value:.3f}"
        rows.append(
            f"| {methods[method]} | {len(values)} | {_pcts(values)} | {_pct(iqm)} [{_pct(low)}, {_pct(high)}] | "
            f"{_pct(np.mean(values))} ± {_pct(np.std(values))} | {versus} |"
        )
        worse = p_value < ALPHA and probability < 0.5
        met = len(values) == len(HELD_OUT_SEEDS) and np.mean(values) >= GOAL and not worse
        variant = VARIANTS[KUKA_METHODS[method.partition(":")[0]][1]]
        if variant["zone_shaping"] and variant["buffer"] == "ranked":  # the goal is about hybrid reward + ranked buffer
            goal_rows.append(
                f"| {methods[method]} | {_pct(np.mean(values))} | {'yes' if np.mean(values) >= GOAL else 'no'} |"
                f" {'yes' if worse else 'no'} | **{'met' if met else 'not met'}** |"
            )
        summary[method] = {"label": methods[method], "seeds": [r["seed"] for r in records], "success": values}
        summary[method].update(iqm_ci=[iqm, low, high], mean=float(np.mean(values)), goal_met=bool(met))
        steps = [p["timesteps"] for p in records[0]["curve"]]
        curves = np.array([[p["success_rate"] for p in r["curve"]] for r in records if len(r["curve"]) == len(steps)])
        axis.plot(steps, curves.mean(axis=0), marker=".", label=f"{methods[method]} ({len(curves)} seeds)")
    timesteps = next(r for rs in runs.values() for r in rs)["curve"][-1]["timesteps"]
    axis.set(xlabel="env steps", ylabel="test success (mean over seeds)", title="held-out seeds 1000-1004")
    axis.legend(fontsize=7, loc="lower right")
    figure.savefig(images / "tuning_heldout.png", dpi=110, bbox_inches="tight")
    plt.close(figure)
    tuned = [m for m in methods if ":" in m and m not in TABLE_1_METHODS]
    keys = sorted({k for m in tuned for k in split_method(m)[1]})
    lines = [
        f"| method | seeds | test success at {timesteps:,} steps, per seed | IQM [95 % CI] | mean ± std | "
        "vs -d + ranked: P(improvement), p |",
        "|---|---|---|---|---|---|",
        *rows,
        "",
        "![held-out learning curves](img/tuning_heldout.png)",
        "",
        "The tuned trials' constants (as trained: γ is DDPG's and the shaping's):",
        "",
        f"| trial | {' | '.join(keys)} |",
        f"|---|{'---|' * len(keys)}",
        *(f"| {methods[m]} | {' | '.join(_value(split_method(m)[1].get(k)) for k in keys)} |" for m in tuned),
        "",
        f"**Goal** (issue 13): the hybrid reward + ranked buffer at ≥ {_pct(GOAL)} mean test success on the"
        f" {len(HELD_OUT_SEEDS)} held-out seeds and not worse than -d + ranked (Mann-Whitney p < {ALPHA}):",
        "",
        f"| method | mean | ≥ {_pct(GOAL)} | worse than -d + ranked | goal |",
        "|---|---|---|---|---|",
        *goal_rows,
        "",
        *table_1(summary),
    ]
    return lines, summary


def table_1(summary: dict[str, Any]) -> list[str]:
    """Table 1's rows (original, reward, buffer, both) for each reading of "original", and whether its order holds."""
    lines = [
        "### Table 1 analogue",
        "",
        'The paper\'s grid of reward x buffer on the same held-out seeds, for each reading of its "original" reward'
        f" (the paper: {' < '.join(_pct(v) for v in PAPER_TABLE_1)}, averaged over its three test sizes):",
        "",
        "| original reward | original | + hybrid reward | + ranked buffer | both (the paper's method) |"
        " paper's order original < reward < buffer < both | reward vs original: P(impr.), p | both vs buffer |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for reading, (baseline, ranked) in TABLE_1_READINGS.items():
        cells = [baseline, "hybrid", ranked, "paper"]
        if not all(c in summary for c in cells):
            continue
        means = [summary[c]["mean"] for c in cells]
        holds = all(a < b for a, b in itertools.pairwise(means))
        shown = " | ".join(
            f"{_pct(m)} ± {_pct(float(np.std(summary[c]['success'])))}" for c, m in zip(cells, means, strict=True)
        )
        pairs = [compare(summary[a]["success"], summary[b]["success"]) for a, b in ((cells[1], cells[0]), cells[:1:-1])]
        tests = " | ".join(f"{probability:.2f}, {p_value:.3f}" for probability, p_value in pairs)
        lines.append(f"| {reading} | {shown} | {'holds' if holds else 'does not hold'} | {tests} |")
    return [*lines, ""]


def sweep_section(study: optuna.Study, images: Path) -> tuple[list[str], dict[str, Any]]:
    """One constant at a time away from the paper's value, the others at it; the paper's value in bold."""
    plot_sweep(study, images / "tuning_sweep.png")
    paper = PRESETS["paper"]
    done = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    lines = [
        f"`tune --sweep` on the paper's method (`--variant paper`: paper shaping + ranked buffer), "
        f"{len(done[0].user_attrs['seeds']) if done else '?'} seeds per value, the study's budget and tests; the"
        " paper's value in bold (orange in the plot). Test success is the mean over the seeds; training successes"
        " and the convergence episode are the paper's own measures (Figs. 7-10).",
        "",
        "| constant | value | test success (mean); score per seed | training successes | convergence episode |",
        "|---|---|---|---|---|",
    ]
    summary: dict[str, Any] = {}
    for name in SWEEP_VALUES:
        # Two workers on one grid can both take a point (Optuna's GridSampler): such repeats are averaged.
        points: dict[float, list[optuna.trial.FrozenTrial]] = {}
        for trial in (t for t in done if t.params["constant"] == name):
            points.setdefault(trial.user_attrs["value"], []).append(trial)
        for value, trials in sorted(points.items()):
            success = float(np.mean([t.user_attrs["success_rate"] for t in trials]))
            scores = [score for t in trials for score in t.user_attrs["seed_scores"]]
            episodes = [t.user_attrs["convergence_episode"] for t in trials if t.user_attrs.get("convergence_episode")]
            shown = f"**{value:g}**" if value == paper[name] else f"{value:g}"
            lines.append(
                f"| {name} | {shown} | {_pct(success)}; {' / '.join(f'{v:.3f}' for v in scores)} | "
                f"{np.mean([t.user_attrs['training_successes'] for t in trials]):.0f} | "
                f"{f'{np.mean(episodes):.0f}' if episodes else '—'} |"
            )
            summary.setdefault(name, {})[f"{value:g}"] = success
    return [*lines, "", "![the sweeps](img/tuning_sweep.png)", ""], summary


def report(args: argparse.Namespace) -> None:
    folder = Path(args.folder)
    images = Path(args.page).parent / "img"
    images.mkdir(parents=True, exist_ok=True)
    meta = json.loads((folder / "meta.json").read_text())
    studies = {s: optuna.load_study(study_name=s, storage=args.storage) for s in SAMPLERS}
    study_lines, study_summary = study_section(studies, images)
    summary: dict[str, Any] = {**run_metadata(), "studies": study_summary}
    held_lines: list[str] = ["Not run yet: `python benchmarks/tune_study.py heldout`.", ""]
    if (folder / "heldout" / "methods.json").exists():
        held_lines, summary["heldout"] = heldout_section(folder / "heldout", images)
    sweep_lines = ["Not run yet: `python benchmarks/tune_study.py sweep`.", ""]
    if "sweep" in optuna.get_all_study_names(args.storage):
        sweep_lines, summary["sweep"] = sweep_section(
            optuna.load_study(study_name="sweep", storage=args.storage), images
        )
    save_json(folder / "summary.json", summary)
    run_args = meta["args"]
    page = [
        "# The reward-constant study",
        "",
        "<!-- Generated by `python benchmarks/tune_study.py report` from benchmarks/results/tune_study/: do not edit."
        " -->",
        "",
        f"Two Optuna studies of the same size on one storage, run side by side with the shipped `tune` command: TPE"
        f" and random search over `sample_params` (reward constants, zone radii, γ, the buffer's constants), variant"
        f" `{run_args['variant']}` (hybrid reward + ranked buffer), the shipped `KukaReach-v0` DDPG entry,"
        f" {run_args['timesteps']:,} env steps per seed, k = {run_args['seeds_per_trial']} seeds per trial (trial n:"
        f" seeds kn to kn + k - 1, the same in both studies), score = mean test success over them ({run_args['eval_episodes']}"
        f" deterministic episodes at the end, minus 0.001 x relative episode length), median pruner.",
        "",
        "```bash",
        f"python benchmarks/tune_study.py run --n-trials {run_args['n_trials']}   # both studies, resumable",
        "python benchmarks/tune_study.py heldout --top 3     # best trials + references on seeds 1000-1004",
        "python benchmarks/tune_study.py report              # this page",
        "```",
        "",
        f"Commit {meta['commit']}, versions {json.dumps(meta['versions'])}, machine {json.dumps(meta['machine'])};"
        " 2 processes on 2 cores, one torch thread each.",
        "",
        "## TPE against random search",
        "",
        *study_lines,
        "![best score so far](img/tuning_tpe_vs_random.png)",
        "",
        "Optuna's optimisation history and parameter importances (its default evaluator) of the TPE study:",
        "",
        "![TPE history](img/tuning_tpe_history.png)",
        "![TPE importances](img/tuning_tpe_importances.png)",
        "",
        "Best parameters: "
        + "; ".join(
            f"{sampler}: {json.dumps({k: round(v, 4) for k, v in s['best_params'].items()})}"
            for sampler, s in ((k, study_summary[k]) for k in SAMPLERS)
        ),
        "",
        "## Held-out seeds",
        "",
        "The best TPE trials, the best random trial, the tuned variant with the paper's constants and Table 1's"
        " reward x buffer grid (both readings of its original reward) retrained on seeds"
        " 1000-1004, which no trial saw, side by side, through `benchmarks/grid.py`: tested on the trials' 50"
        " deterministic episodes every fifth of the budget and on 1,000 at the end (200 steps at most each).",
        "",
        *held_lines,
        "## The paper's sweeps (Figs. 7-10)",
        "",
        *sweep_lines,
    ]
    Path(args.page).write_text("\n".join(page))
    print(json.dumps(summary, indent=2, default=str))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("step", choices=["run", "heldout", "sweep", "report"])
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
    parser.add_argument("--page", default=str(DOCS / "tuning_study.md"), help="the page report writes")
    grid.add_arguments(parser)
    args = parser.parse_args()
    args.storage = f"sqlite:///{Path(args.folder).resolve() / 'tune.db'}"
    {"run": run, "heldout": heldout, "sweep": sweep, "report": report}[args.step](args)


if __name__ == "__main__":
    main()
