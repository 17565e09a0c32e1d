"""docs/tuning_study.md from the reward-constant study's Optuna storage and held-out runs (:func:`write`, called by
``python -m benchmarks.pages``); the study itself runs from ``tune_study.py``."""

from __future__ import annotations

import itertools
import json
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
import optuna
from jobs import KUKA_METHODS
from page_kit import DOCS, legend_beside, median_band
from tasks import split_method

from sb3_hybrid_ddpg.config import VARIANTS
from sb3_hybrid_ddpg.plots import plot_sweep
from sb3_hybrid_ddpg.trials import SWEEP_VALUES
from sb3_hybrid_ddpg.tuning import TPE_STARTUP_TRIALS
from sb3_hybrid_ddpg.wrappers import PRESETS

from common import ALPHA, compare, iqm_cell, percent, table_head, verdict
from tune_study import FOLDER, HELD_OUT_SEEDS, PAPER_TABLE_1, SAMPLERS, TABLE_1_METHODS, TABLE_1_READINGS


def _value(value: float | None) -> str:
    return "—" if value is None else f"{value:.4g}"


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
        summary[sampler] = {"best_params": best.params}  # what the page reads back: write() and answers()
        for name, plot in (("history", "plot_optimization_history"), ("importances", "plot_param_importances")):
            if name == "importances" and len(complete) < 2:
                continue
            getattr(optuna.visualization.matplotlib, plot)(study).figure.savefig(
                images / f"tuning_{sampler}_{name}.png", dpi=110, bbox_inches="tight"
            )
            plt.close("all")
    axis.set(xlabel="finished trial", ylabel="best score so far (mean of 3 seeds)")
    legend_beside(figure, axis)
    figure.savefig(images / "tuning_tpe_vs_random.png", dpi=110, bbox_inches="tight")
    plt.close(figure)
    lines = [
        *table_head(
            "| sampler | finished trials | complete / pruned | best so far after 5 / 10 / 15 / 20 / 25 trials | best score |"
        ),
        *rows,
        "",
    ]
    if all(len(v) >= 2 for v in after_startup.values()):
        probability, p_value = compare(after_startup["tpe"], after_startup["random"])
        summary["tpe_vs_random"] = {"probability_of_improvement": probability, "p": p_value}
        lines += [
            f"Complete trials from trial {TPE_STARTUP_TRIALS} on: TPE {len(after_startup['tpe'])}, median score"
            f" {np.median(after_startup['tpe']):.3f}; random {len(after_startup['random'])}, median"
            f" {np.median(after_startup['random']):.3f}. P(a TPE trial scores above a random one) = {probability:.2f},"
            f" Mann-Whitney p = {p_value:.3f}.",
            "",
        ]
    return lines, summary


def _pcts(values: list[float]) -> str:
    return " / ".join(percent(v, 1) for v in values)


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
    for index, (method, records) in enumerate(runs.items()):
        if not records:
            continue
        records.sort(key=lambda r: r["seed"])
        values = [r["curve"][-1]["success_rate"] for r in records]
        versus, probability, p_value = "—", 0.5, 1.0
        if method != "ranked" and len(reference) >= 2 and len(values) >= 2:
            probability, p_value = compare(values, reference)
            versus = f"{probability:.2f}, {p_value:.3f}"
        rows.append(
            f"| {methods[method]} | {len(values)} | {_pcts(values)} | {iqm_cell(values, 1)} | "
            f"{percent(np.mean(values), 1)} ± {percent(np.std(values), 1)} | {versus} |"
        )
        worse = p_value < ALPHA and probability < 0.5
        met = len(values) == len(HELD_OUT_SEEDS) and np.mean(values) >= GOAL and not worse
        variant = VARIANTS[KUKA_METHODS[method.partition(":")[0]][1]]
        applies = bool(variant["zone_shaping"]) and variant["buffer"] == "ranked"  # the goal: hybrid reward + ranked
        if applies:
            goal_rows.append(
                f"| {methods[method]} | {percent(np.mean(values), 1)} | {'yes' if np.mean(values) >= GOAL else 'no'} |"
                f" {'yes' if worse else 'no'} | **{'met' if met else 'not met'}** |"
            )
        summary[method] = {"label": methods[method], "success": values, "mean": float(np.mean(values))}
        summary[method]["goal_met"] = bool(met) and applies
        median_band(
            axis, records, marker=".", color=plt.cm.tab20(index % 20), label=f"{methods[method]} ({len(records)} seeds)"
        )
    timesteps = next(r for rs in runs.values() for r in rs)["curve"][-1]["timesteps"]
    axis.set(xlabel="env steps", ylabel="test success (median, IQR band)", title="held-out seeds 1000-1004")
    legend_beside(figure, axis)
    figure.savefig(images / "tuning_heldout.png", dpi=110, bbox_inches="tight")
    plt.close(figure)
    tuned = [m for m in methods if ":" in m and m not in TABLE_1_METHODS]
    keys = sorted({k for m in tuned for k in split_method(m)[1]})
    config = next(r for rs in runs.values() for r in rs)["config"]
    lines = [
        f"Tested on {config['eval_episodes']} deterministic episodes every {config['eval_every']:,} env steps and on"
        f" {config['checkpoint_episodes']:,} at the end, {config['test_max_steps']} steps at most each.",
        "",
        *table_head(
            f"| method | seeds | test success at {timesteps:,} steps, per seed | IQM [95 % CI] | mean ± std | "
            "vs -d + ranked: P(improvement), p |"
        ),
        *rows,
        "",
        "![held-out learning curves](img/tuning_heldout.png)",
        "",
        "The tuned trials' constants (as trained: γ is DDPG's and the shaping's):",
        "",
        *table_head(f"| trial | {' | '.join(keys)} |"),
        *(f"| {methods[m]} | {' | '.join(_value(split_method(m)[1].get(k)) for k in keys)} |" for m in tuned),
        "",
        f"**Goal** (issue 13): the hybrid reward + ranked buffer at ≥ {percent(GOAL, 1)} mean test success on the"
        f" {len(HELD_OUT_SEEDS)} held-out seeds and not worse than -d + ranked (Mann-Whitney p < {ALPHA}):",
        "",
        *table_head(f"| method | mean | ≥ {percent(GOAL, 1)} | worse than -d + ranked | goal |"),
        *goal_rows,
        "",
    ]
    return lines, summary


def table_1(summary: dict[str, Any]) -> list[str]:
    """Table 1's rows (original, reward, buffer, both) for each reading of "original", and whether its order holds."""
    lines = [
        f"The paper: {' < '.join(percent(v, 1) for v in PAPER_TABLE_1)}, averaged over its three test sizes.",
        "",
        *table_head(
            "| original reward | original | + hybrid reward | + ranked buffer | both (the paper's method) |"
            " paper's order original < reward < buffer < both | reward vs original: P(impr.), p | both vs buffer |"
        ),
    ]
    for reading, holds in table_1_orders(summary).items():
        baseline, ranked = TABLE_1_READINGS[reading]
        cells = [baseline, "hybrid", ranked, "paper"]
        means = [summary[c]["mean"] for c in cells]
        shown = " | ".join(
            f"{percent(m, 1)} ± {percent(float(np.std(summary[c]['success'])), 1)}"
            for c, m in zip(cells, means, strict=True)
        )
        pairs = [compare(summary[a]["success"], summary[b]["success"]) for a, b in ((cells[1], cells[0]), cells[:1:-1])]
        tests = " | ".join(f"{probability:.2f}, {p_value:.3f}" for probability, p_value in pairs)
        lines.append(f"| {reading} | {shown} | {'holds' if holds else 'does not hold'} | {tests} |")
    return [*lines, ""]


def sweep_section(study: optuna.Study, images: Path) -> list[str]:
    """One constant at a time away from the paper's value, the others at it; the paper's value in bold."""
    plot_sweep(study, images / "tuning_sweep.png")
    paper = PRESETS["paper"]
    done = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    lines = [
        f"{len(done[0].user_attrs['seeds']) if done else '?'} seeds per value.",
        "",
        *table_head(
            "| constant | value | test success (mean); score per seed | training successes | convergence episode |"
        ),
    ]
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
                f"| {name} | {shown} | {percent(success, 1)}; {' / '.join(f'{v:.3f}' for v in scores)} | "
                f"{np.mean([t.user_attrs['training_successes'] for t in trials]):.0f} | "
                f"{f'{np.mean(episodes):.0f}' if episodes else '—'} |"
            )
    return [*lines, "", "![the sweeps](img/tuning_sweep.png)", ""]


def answers(studies: dict[str, Any], heldout: dict[str, Any]) -> list[str]:
    """The page's question -> answer table, from the sections' results."""
    rows = []
    if "tpe_vs_random" in studies:
        found = studies["tpe_vs_random"]
        said = verdict(found["probability_of_improvement"], found["p"])
        shown = {"helped": "yes", "hurt": "no: random search did better", "no clear difference": "no clear difference"}
        rows.append(
            f"| Does TPE find better constants than random search? | {shown[said]} (P = "
            f"{found['probability_of_improvement']:.2f}, p = {found['p']:.3f}) | [TPE against random search]"
            "(#tpe-against-random-search) |"
        )
    if heldout:
        met = [s["label"] for s in heldout.values() if s.get("goal_met")]
        rows.append(
            "| Do tuned constants bring the hybrid reward + ranked buffer to the goal on held-out seeds? | "
            + (f"yes: {', '.join(met)}" if met else "no")
            + " | [Held-out seeds](#held-out-seeds) |"
        )
        orders = table_1_orders(heldout)
        if orders:
            held = [reading for reading, holds in orders.items() if holds]
            rows.append(
                "| Does the paper's Table 1 order (original < reward < buffer < both) hold here? | "
                + (f"for {', '.join(held)} only" if held and len(held) < len(orders) else "yes" if held else "no")
                + " | [Table 1 analogue](#table-1-analogue) |"
            )
    return [*table_head("| question | answer, as measured | section |"), *rows, ""]


def table_1_orders(summary: dict[str, Any]) -> dict[str, bool]:
    """Whether the paper's order of mean success holds, per reading of its "original" reward that was run."""
    orders = {}
    for reading, (baseline, ranked) in TABLE_1_READINGS.items():
        cells = [baseline, "hybrid", ranked, "paper"]
        if all(c in summary for c in cells):
            orders[reading] = all(summary[a]["mean"] < summary[b]["mean"] for a, b in itertools.pairwise(cells))
    return orders


def setup(meta: dict[str, Any]) -> list[str]:
    """The study's settings and provenance, as its meta.json stored them."""
    run_args = meta["args"]
    return [
        f"Variant `{run_args['variant']}`, {run_args['timesteps']:,} env steps per seed, k ="
        f" {run_args['seeds_per_trial']} seeds per trial, {run_args['eval_episodes']} test episodes at the end of each"
        f" seed, held-out seeds {HELD_OUT_SEEDS[0]}-{HELD_OUT_SEEDS[-1]}:",
        "",
        "```bash",
        f"python benchmarks/tune_study.py run --n-trials {run_args['n_trials']}   # both studies, resumable",
        "python benchmarks/tune_study.py heldout --top 3     # the best trials + references on the held-out seeds",
        "python benchmarks/tune_study.py sweep               # the paper's one-at-a-time sweeps",
        "python -m benchmarks.pages                          # the tables and figures of this page",
        "```",
        "",
        f"Commit {meta['commit']}, versions {json.dumps(meta['versions'])}, machine {json.dumps(meta['machine'])}.",
        "",
    ]


def write(folder: Path | None = None, docs: Path | None = None) -> Path:
    """The fragments ``docs/generated/tuning_*.md`` that the hand-written docs/tuning_study.md includes, and their
    figures, from the Optuna storage ``folder/tune.db`` (default :data:`FOLDER`) and the held-out runs."""
    folder, docs = folder or FOLDER, docs or DOCS
    storage = f"sqlite:///{folder.resolve() / 'tune.db'}"
    images = docs / "img"
    images.mkdir(parents=True, exist_ok=True)
    studies = {s: optuna.load_study(study_name=s, storage=storage) for s in SAMPLERS}
    study_lines, study_summary = study_section(studies, images)
    best = "; ".join(
        f"{sampler}: {json.dumps({k: round(v, 4) for k, v in study_summary[sampler]['best_params'].items()})}"
        for sampler in SAMPLERS
    )
    held_lines, heldout = ["Not run yet: `python benchmarks/tune_study.py heldout`.", ""], dict[str, Any]()
    if (folder / "heldout" / "methods.json").exists():
        held_lines, heldout = heldout_section(folder / "heldout", images)
    sweep_lines = ["Not run yet: `python benchmarks/tune_study.py sweep`.", ""]
    if "sweep" in optuna.get_all_study_names(storage):
        sweep_lines = sweep_section(optuna.load_study(study_name="sweep", storage=storage), images)
    fragments = {
        "tuning_answers": answers(study_summary, heldout),
        "tuning_setup": setup(json.loads((folder / "meta.json").read_text())),
        "tuning_samplers": [*study_lines, f"Best parameters: {best}", ""],
        "tuning_heldout": held_lines,
        "tuning_table_1": table_1(heldout),
        "tuning_sweeps": sweep_lines,
    }
    generated = docs / "generated"
    generated.mkdir(exist_ok=True)
    for name, lines in fragments.items():
        (generated / f"{name}.md").write_text("\n".join(lines).rstrip() + "\n")
    return generated
