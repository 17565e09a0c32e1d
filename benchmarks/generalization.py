"""docs/generalization.md from results/cross_task: python benchmarks/report.py (with every other page)

Nothing in the page is typed by hand: tables, verdicts and the summary come from the saved runs. Statistics
(scipy): the interquartile mean over seeds (``trim_mean(x, 0.25)``) with a percentile-bootstrap 95 % interval,
and against the method it changes one part of, the probability of improvement P(X > Y) + P(X = Y) / 2 from the
Mann-Whitney U statistic with its two-sided p-value.
"""

from __future__ import annotations

import inspect
import itertools
import json
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
from records import load as load_record
from tasks import BASELINES, SEEDS, TASKS, methods_of, split_method

from sb3_hybrid_ddpg.her import EpisodeRankedHerReplayBuffer

from common import ALPHA, compare, iqm_ci, provenance, verdict

#: EpisodeRankedHerReplayBuffer's defaults (an episode that succeeds within ``trivial_steps`` steps never enters the
#: priority set).
RANKED = {
    k: v.default
    for k, v in inspect.signature(EpisodeRankedHerReplayBuffer).parameters.items()
    if v.default is not inspect.Parameter.empty
}
TRIVIAL_STEPS = RANKED["trivial_steps"]
#: What a record that names no constant ran with: the defaults, but ``fractions_of``, which was ``"episodes"`` until
#: the records stored every constant of the buffer they built (grid.train_curve).
RECORDED_BEFORE = {**RANKED, "fractions_of": "episodes"}
#: The part each comparison changes, as the summary names it.
PARTS = {
    "ddpg_ranked": "the ranked buffer (DDPG)",
    "td3_ranked": "the ranked buffer (TD3)",
    "ddpg_her": "HER (DDPG)",
    "td3_her": "HER (TD3)",
    "ddpg_hybrid": "the hybrid reward, paper shaping",
    "ddpg_hybrid_potential": "the hybrid reward, potential shaping",
    "ddpg_her_hybrid": "the hybrid reward, paper shaping, with HER",
    "ddpg_her_hybrid_potential": "the hybrid reward, potential shaping, with HER",
    "ddpg_her_ranked": "episode-ranked HER, its fractions counted in episodes (DDPG)",
    "td3_her_ranked": "episode-ranked HER, its fractions counted in episodes (TD3)",
    "ddpg_her_ranked:fractions_of=transitions": "episode-ranked HER, its fractions counted in transitions: the default (DDPG)",
    "td3_her_ranked:fractions_of=transitions": "episode-ranked HER, its fractions counted in transitions: the default (TD3)",
    "ddpg_her_ranked:score=progress": "episode-ranked HER, episodes ranked by their progress (DDPG)",
    "ddpg_her_ranked:score=movement": "episode-ranked HER, episodes ranked by how far the object moved (DDPG)",
    "ddpg_her_safe": "the HER-safe success, native reward",
    "ddpg_her_hybrid_safe": "the hybrid reward, paper shaping, with HER-safe success",
    "ddpg_her_hybrid_potential_safe": "the hybrid reward, potential shaping, with HER-safe success",
    "ddpg_her_hybrid_tuned_safe": "the hybrid reward, kuka-tuned constants, with HER-safe success",
    "ddpg_her_hybrid_tuned": "the hybrid reward, kuka-tuned constants, with HER",
    "td3_her_hybrid_tuned_safe": "the hybrid reward, kuka-tuned constants, with HER-safe success (TD3)",
    "ddpg_her_hybrid_tuned_safe:end_on_success=true": (
        "the hybrid reward, kuka-tuned constants, with HER-safe success, training episodes ended at success"
    ),
    "ddpg_her_r1_safe": "probe: distance term r1 alone, HER-safe",
    "ddpg_her_r1_sparse_safe": "probe: r1 + the success bonus (30), HER-safe",
    "ddpg_her_r1_zone_safe": "probe: r1 + the zone bonuses (1, 5; potential shaping), HER-safe",
}


ENGINE = [
    "## Running the grid: one laptop or many machines",
    "",
    "`benchmarks/grid.py` runs every run as a Ray task. With no `--address` it starts Ray on this machine"
    " (`--workers` runs at a time, default: one per core); nothing needs to be started first. The same command"
    " fans out over a Ray cluster:",
    "",
    "```bash",
    "# every machine: a checkout with `make install` (or pip install '.[bench]'), then",
    "RAY_worker_niceness=0 ray start --head --port 6379          # on the head",
    "RAY_worker_niceness=0 ray start --address <head-ip>:6379    # on each other machine",
    "python benchmarks/cross_task.py --address auto               # on the head: the grid over all of them",
    "```",
    "",
    "On Slurm, start the head and the workers inside one allocation (Ray's guide, *Deploying on Slurm*) and run the"
    " same last line. `benchmarks/ablation.py` takes the same `--address` and `--workers`.",
    "",
    "- Results: the driver writes each run's record to `benchmarks/results/<name>/<task>/<method>_seed<seed>.json`"
    " when the run ends (atomically), so they land in one folder however many machines ran them; a worker that"
    " shares that folder also writes the record after every test (`finished: false`), to watch a long run.",
    "- Resumable: finished records are skipped when the command runs again. A run whose worker dies (killed, out of"
    " memory, machine lost) is re-run by Ray, up to 3 times (`tests/test_grid.py` kills one mid-run and checks that"
    " every record is there once); where the worker shares the folder, the run trains in"
    " `benchmarks/results/<name>/runs/` through the package's run path and resumes from its last test, also when the"
    " whole command is stopped and run again. A run that raises is reported and the command exits non-zero.",
    "- Progress: a line per finished run with runs done, running and waiting, and an ETA from the rate so far.",
    "- Ray runs its workers at niceness 15, which starves them beside anything else on the machine; the local"
    " cluster sets 0, and `RAY_worker_niceness=0` does it for a cluster's machines.",
    "",
]


def load(folder: Path) -> dict[str, dict[str, list[dict[str, Any]]]]:
    """task -> method -> finished records, in seed order."""
    runs: dict[str, dict[str, list[dict[str, Any]]]] = {}
    for path in sorted(folder.glob("*/*.json")):
        record = load_record(path)
        if record.get("finished"):
            runs.setdefault(record["task"], {}).setdefault(record["method"], []).append(record)
    for task, methods in runs.items():
        for records in methods.values():
            records.sort(key=lambda r: r["seed"])
        # The task's methods in the registry's order, then what else ran there (a probe, a method:key=value).
        order = [m for m in methods_of(task) if m in methods] + sorted(set(methods) - set(methods_of(task)))
        runs[task] = {m: methods[m] for m in order}
    return runs


def final(record: dict[str, Any]) -> float:
    return float(record["curve"][-1][TASKS[record["task"]]["metric"]])


def to_threshold(record: dict[str, Any]) -> dict[str, Any] | None:
    """The first test at or above the task's threshold."""
    spec = TASKS[record["task"]]
    return next((p for p in record["curve"] if p[spec["metric"]] >= spec["threshold"]), None)


def priority_shares(record: dict[str, Any]) -> list[float] | None:
    """Episode-ranked HER's priority set's share of the sampled transitions at each test of a run: as the buffer
    reported it, or, for a run recorded before it did, rebuilt from the training episodes stored by then where that
    is exact up to ties (the default constants and score, no episode overwritten, trivial = successful within
    ``trivial_steps`` steps, exact in an env that ends at success)."""
    if record.get("buffer_class") != "EpisodeRankedHerReplayBuffer":
        return None
    if all("priority_share" in point for point in record["curve"]):
        return [float(point["priority_share"]) for point in record["curve"]]
    kwargs = {**RECORDED_BEFORE, **record["buffer_kwargs"]}
    episodes = record["episodes"]
    lengths = np.array([e["l"] for e in episodes])
    constants = ("priority_fraction", "drop_fraction", "score", "fractions_of", "trivial_steps")
    if any(kwargs[k] != RECORDED_BEFORE[k] for k in constants) or lengths.sum() > record["hyperparams"]["buffer_size"]:
        return None
    trivial = np.array([bool(e["success"]) and e["l"] <= TRIVIAL_STEPS for e in episodes])
    returns, ended = np.array([e["r"] for e in episodes]), np.array([e["t"] for e in episodes])
    shares = []
    for point in record["curve"]:
        stored = np.flatnonzero(ended <= point["timesteps"])
        ranked = stored[np.argsort(returns[stored], kind="stable")]
        kept = ranked[int(kwargs["drop_fraction"] * len(ranked)) :]
        candidates = kept[~trivial[kept]]
        n_priority = min(round(kwargs["priority_fraction"] * len(kept)), len(candidates))
        shares.append(float(lengths[candidates[len(candidates) - n_priority :]].sum() / max(lengths[kept].sum(), 1)))
    return shares


def _fmt(value: float, metric: str) -> str:
    return f"{100 * value:.1f} %" if metric == "success_rate" else f"{value:.0f}"


def plot_curves(task: str, methods: dict[str, list[dict[str, Any]]], path: Path) -> None:
    metric = TASKS[task]["metric"]
    figure, axis = plt.subplots(figsize=(7, 4))
    for method, records in methods.items():
        steps = [p["timesteps"] for p in records[0]["curve"]]
        values = np.array([[p[metric] for p in r["curve"]] for r in records if len(r["curve"]) == len(steps)])
        mean = values.mean(axis=0)
        (line,) = axis.plot(steps, mean, label=f"{method} ({len(values)} seeds)")
        axis.fill_between(steps, values.min(axis=0), values.max(axis=0), color=line.get_color(), alpha=0.12)
    axis.axhline(TASKS[task]["threshold"], color="grey", linestyle=":", linewidth=1)
    axis.set(xlabel="env steps", ylabel=metric.replace("_", " "), title=f"{task}: mean over seeds, band = min-max")
    axis.legend(fontsize=7, loc="lower right")
    figure.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(figure)


def task_section(
    task: str, methods: dict[str, list[dict[str, Any]]], image: Path
) -> tuple[list[str], dict[str, tuple[str, str]]]:
    spec, metric = TASKS[task], TASKS[task]["metric"]
    plot_curves(task, methods, image)
    example = next(iter(methods.values()))[0]
    lines = [
        f"## {task}",
        "",
        f"{spec['timesteps']:,} env steps per run; tested every {spec['eval_every']:,} steps on {spec['eval_episodes']}"
        f" deterministic episodes, at the end on {example['config']['checkpoint_episodes']}. Threshold: {metric} "
        f"≥ {_fmt(spec['threshold'], metric)}. Hyperparameters: {json.dumps(example['hyperparams'])}"
        " (per method: the algorithm, buffer, HER and reward named).",
        "",
        f"| method | seeds | final {metric} IQM [95 % CI] | per seed | reached threshold | env steps to it "
        "(median) | training s to it (median) | against | IQM difference | P(improvement) | p | verdict |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    verdicts = {}
    for method, records in methods.items():
        values = [final(r) for r in records]
        iqm, low, high = iqm_ci(values)
        reached = [hit for hit in map(to_threshold, records) if hit is not None]
        steps = f"{np.median([h['timesteps'] for h in reached]):,.0f}" if reached else "—"
        seconds = f"{np.median([h['train_s'] for h in reached]):.0f}" if reached else "—"
        against = difference = probability = p_value = judged = "—"
        baseline = BASELINES.get(split_method(method)[0])
        if baseline in methods:
            base = [final(r) for r in methods[baseline]]
            pi, p = compare(values, base)
            against, probability, p_value, judged = baseline, f"{pi:.2f}", f"{p:.3f}", verdict(pi, p)
            change = iqm - iqm_ci(base)[0]
            difference = f"{100 * change:+.1f} points" if metric == "success_rate" else f"{change:+.0f}"
            verdicts[method] = (judged, difference)
        lines.append(
            f"| {method} | {len(records)} | {_fmt(iqm, metric)} [{_fmt(low, metric)}, {_fmt(high, metric)}] | "
            f"{' / '.join(_fmt(v, metric) for v in values)} | {len(reached)}/{len(records)} | {steps} | {seconds} | "
            f"{against} | {difference} | {probability} | {p_value} | {judged} |"
        )
    trivial = [r["episodes_trivial"] for rs in methods.values() for r in rs if "episodes_trivial" in r]
    if trivial:  # issue #23: episodes that succeed at once (an object that starts at the goal) never rank high
        share = [t / n for t, n in trivial]
        lines += [
            "",
            f"Training episodes that succeeded within their first {TRIVIAL_STEPS} steps, kept out of episode-ranked HER's priority "
            f"set: {100 * np.median(share):.1f} % (median over its {len(trivial)} runs that count them; range "
            f"{100 * min(share):.1f}-{100 * max(share):.1f} %).",
        ]
    if spec["goal"]:  # what training itself achieved, beside the deterministic tests
        late = {m: np.nanmedian([late_success(r) for r in rs]) for m, rs in methods.items()}
        lines += [
            "",
            "Training episodes that succeeded in the budget's last quarter (median over seeds): "
            + ", ".join(f"{m} {100 * v:.0f} %" for m, v in late.items())
            + ".",
        ]
    lines += priority_lines(methods)
    lines += ["", f"![{task} learning curves](img/{image.name})", ""]
    return lines, verdicts


def late_success(record: dict[str, Any]) -> float:
    """The share of a run's training episodes ended in the last quarter of its budget that succeeded."""
    start = 0.75 * record["config"]["timesteps"]
    late = [bool(e["success"]) for e in record["episodes"] if e["t"] > start]
    return float(np.mean(late)) if late else float("nan")


def priority_lines(methods: dict[str, list[dict[str, Any]]]) -> list[str]:
    """Per episode-ranked method: how much of what it samples its priority set is, against each seed's success."""
    lines = []
    for method, records in methods.items():
        runs = [(r, shares) for r in records if (shares := priority_shares(r)) is not None]
        if not runs:
            continue
        weight = {**RECORDED_BEFORE, **records[0]["buffer_kwargs"]}["priority_weight"]
        median = float(np.median([shares[-1] for _, shares in runs]))
        middle = len(runs[0][0]["curve"]) // 2 - 1
        lines += [
            "",
            f"`{method}`: its priority set, {100 * weight:.0f} % of every batch, held {100 * median:.1f} % of the sampled "
            f"transitions at the end (median over {len(runs)} runs), so each of them was replayed "
            f"{weight / median:.1f}× as often as a uniform one. Per seed, final {TASKS[records[0]['task']]['metric']}: "
            f"share at {runs[0][0]['curve'][middle]['timesteps']:,} steps → at the end (training episodes that "
            "succeeded in the budget's last quarter): "
            + ", ".join(
                f"{100 * final(r):.0f} %: {100 * sh[middle]:.1f} → {100 * sh[-1]:.1f} % ({100 * late_success(r):.0f} %)"
                for r, sh in runs
            )
            + ".",
        ]
    return lines


def advice(by_verdict: dict[str, list[str]]) -> str:
    """A plain-language reading of one part's verdicts over the tasks."""
    helped, hurt = by_verdict.get("helped", []), by_verdict.get("hurt", [])
    if helped and not hurt:  # named, not generalised to a reward type: a like task elsewhere may show no difference
        elsewhere = "; elsewhere here it made no clear difference" if "no clear difference" in by_verdict else ""
        return f"use it on tasks like {', '.join(helped)}{elsewhere}"
    if hurt and not helped:
        return "leave it out: it only hurt where it made a difference"
    if helped and hurt:
        return "it depends on the task: measure it on yours"
    return "no task here gives a measured reason to add it"


def summary(verdicts: dict[str, dict[str, tuple[str, str]]]) -> list[str]:
    lines = ["## Summary for users", ""]
    for method, part in PARTS.items():
        by_verdict: dict[str, list[str]] = {}
        for task, judged in verdicts.items():
            if method in judged:
                by_verdict.setdefault(judged[method][0], []).append(task)
        if by_verdict:
            named = {v: ", ".join(f"{t} ({TASKS[t]['reward']})" for t in tasks) for v, tasks in by_verdict.items()}
            said = "; ".join(f"{v} on {tasks}" for v, tasks in sorted(named.items()))
            lines.append(f"- **{part}** against the same method without it: {said} — {advice(by_verdict)}.")
    tasks = list(verdicts)
    table = [
        "",
        "### Which part, when",
        "",
        "Each cell: the verdict against the same method without the part, with the difference of the final IQM; empty"
        " where the part was not run there.",
        "",
        "| part | " + " | ".join(f"{t} ({TASKS[t]['reward']})" for t in tasks) + " |",
        f"|---|{'---|' * len(tasks)}",
    ]
    for method, part in PARTS.items():
        cells = [f"{verdicts[t][method][0]} ({verdicts[t][method][1]})" if method in verdicts[t] else "" for t in tasks]
        if any(cells):
            table.append(f"| {part} | {' | '.join(cells)} |")
    return [*lines, *table, ""]


#: Issue #23's goals: pushing (median final success of ranked HER against stock HER), the precise reach (median env
#: steps to the threshold, unreached seeds counting as never) and the HER-safe hybrid reward (points of final success
#: short of stock HER's at most).
PUSH_RATIO, PUSH_P_IMPROVEMENT, PRECISE_RATIO, HYBRID_POINTS = 1.5, 0.75, 0.7, 2.0


def goal_section(runs: dict[str, dict[str, list[dict[str, Any]]]]) -> list[str]:
    """Issue #23's goals, each as measured so far: met or not, with the figures it is judged on."""

    def steps(record: dict[str, Any]) -> float:
        hit = to_threshold(record)
        return float(hit["timesteps"]) if hit else np.inf

    lines = ["## Issue #23's goals, as measured", ""]
    push = runs.get("PandaPush-v3", {})
    for form in (m for m in push if split_method(m)[0] == "ddpg_her_ranked" and "ddpg_her" in push):
        ranked, stock = ([final(r) for r in push[m]] for m in (form, "ddpg_her"))
        with np.errstate(invalid="ignore"):  # never against never: no ratio
            ratio = float(np.median(ranked) / np.median(stock)) if np.median(stock) > 0 else np.inf
        pi, p = compare(ranked, stock)
        met = ratio >= PUSH_RATIO and pi >= PUSH_P_IMPROVEMENT and p < ALPHA
        lines.append(
            f"- PandaPush-v3, DDPG + ranked HER (`{form}`) against stock DDPG + HER ({len(ranked)} and {len(stock)} "
            f"seeds): median final success {100 * np.median(ranked):.1f} % against {100 * np.median(stock):.1f} % "
            f"({ratio:.2f}×, goal ≥ {PUSH_RATIO}×), P(improvement) {pi:.2f} (goal ≥ {PUSH_P_IMPROVEMENT}), p = {p:.3f} "
            f"(goal < {ALPHA}): {_status(met, min(len(ranked), len(stock)))}."
        )
    precise = runs.get("KukaReachPrecise", {})
    for form in (m for m in precise if split_method(m)[0] == "ddpg_her_ranked" and "ddpg_her" in precise):
        ranked, stock = ([steps(r) for r in precise[m]] for m in (form, "ddpg_her"))
        budget = precise["ddpg_her"][0]["config"]["timesteps"]
        # A median beyond the budget ("never") is at least the budget: against it the ratio is an upper bound.
        bound = np.isinf(np.median(stock)) and np.isfinite(np.median(ranked))
        with np.errstate(invalid="ignore"):  # never against never: no ratio
            ratio = float(np.median(ranked) / (budget if bound else np.median(stock)))
        fewer, p = compare(stock, ranked)  # fewer steps is better: P(stock needs more)
        met = bool(np.isfinite(ratio) and ratio <= PRECISE_RATIO)
        shown = f"{'< ' if bound else ''}{ratio:.2f}×" if np.isfinite(ratio) else "none: a median is never"
        lines.append(
            f"- KukaReachPrecise, median env steps to {100 * TASKS['KukaReachPrecise']['threshold']:.0f} % test success"
            f" (unreached seeds count as never), DDPG + ranked HER (`{form}`) against stock DDPG + HER ({len(ranked)} "
            f"and {len(stock)} seeds): {_steps(ranked)} against {_steps(stock)} (ratio "
            f"{shown}{f', against the {budget:,}-step budget' if bound else ''}, goal ≤ {PRECISE_RATIO}×), "
            f"P(fewer steps) {fewer:.2f}, p = {p:.3f}: {_status(met, min(len(ranked), len(stock)))}."
        )
    for task in ("PandaReach-v3", "FetchReach-v4"):
        methods = runs.get(task, {})
        hybrid = [m for m in methods if m.startswith("ddpg_her_") and "hybrid" in m]
        if "ddpg_her" not in methods or not hybrid:
            continue
        iqm = {m: iqm_ci([final(r) for r in methods[m]])[0] for m in ["ddpg_her", *hybrid]}
        cells = [f"`{m}` {100 * (iqm[m] - iqm['ddpg_her']):+.1f} points ({len(methods[m])} seeds)" for m in hybrid]
        best = max((iqm[m] for m in hybrid if len(methods[m]) >= 5), default=-np.inf)
        met = 100 * (iqm["ddpg_her"] - best) <= HYBRID_POINTS
        lines.append(
            f"- {task}, the hybrid reward with HER (each form run) against stock DDPG + HER's final IQM "
            f"({100 * iqm['ddpg_her']:.1f} %): {'; '.join(cells)}; goal (within {HYBRID_POINTS:.0f} points, ≥ 5 seeds) for its"
            f" best form: **{'met' if met else 'not met'}**."
        )
    for task in ("PandaReach-v3", "FetchReach-v4", "KukaReachGoal-v0"):  # standard reach: ranked HER no worse
        methods = runs.get(task, {})
        cells, worse, seeds = [], False, []
        for form in (m for m in STANDARD_FORMS if m in methods and BASELINES[split_method(m)[0]] in methods):
            base = BASELINES[split_method(form)[0]]
            pi, p = compare([final(r) for r in methods[form]], [final(r) for r in methods[base]])
            worse |= pi < 0.5 and p < ALPHA
            seeds += [len(methods[form]), len(methods[base])]
            cells.append(f"`{form}` against `{base}` P(improvement) {pi:.2f}, p = {p:.3f} ({len(methods[form])} seeds)")
        if cells:  # the 5 seeds for these rows
            lines.append(
                f"- {task}, episode-ranked HER no worse than stock HER (p ≥ {ALPHA} or better): {'; '.join(cells)}: "
                f"{_status(not worse, min(seeds), 5)}."
            )
    return [*lines, ""] if len(lines) > 2 else []


#: The episode-ranked forms judged on the standard reach tasks: the studies' two and the buffer's default.
STANDARD_FORMS = ("ddpg_her_ranked", "ddpg_her_ranked:fractions_of=transitions", "td3_her_ranked")


def _status(met: bool, seeds: int, wanted: int = 10) -> str:
    """A goal's verdict, which is final only once both arms have the seeds the issue asks for."""
    return f"**{'met' if met else 'not met'}**" if seeds >= wanted else f"open ({seeds} of {wanted} seeds so far)"


def _steps(values: list[float]) -> str:
    median = float(np.median(values))
    return f"{median:,.0f}" if np.isfinite(median) else "never (half the seeds or more did not reach it)"


#: Where the commands of the runs recorded before each record stored its own are written down.
LEGACY_COMMANDS = "the Reproduce line above and `benchmarks/studies/her.sh`"


def write(folder: Path, page: Path) -> Path:
    runs = load(folder)
    meta = json.loads((folder / "meta.json").read_text()) if (folder / "meta.json").exists() else {}
    image_dir = page.parent / "img"
    image_dir.mkdir(parents=True, exist_ok=True)
    sections, verdicts = [], {}
    for task in TASKS:
        if task in runs:
            lines, verdicts[task] = task_section(task, runs[task], image_dir / f"generalization_{task}.png")
            records = [r for method_records in runs[task].values() for r in method_records]
            sections += [
                *lines,
                f"Commands stored with the {task} runs:",
                "",
                *provenance(records, LEGACY_COMMANDS),
                "",
            ]
    counts = {task: sum(len(r) for r in methods.values()) for task, methods in runs.items()}
    # Complete: every method of the task has its seeds; runs beyond them (pilots, more seeds) do not fill another's.
    expected = {task: len(methods_of(task)) * len(SEEDS) for task in TASKS}
    done = {task: sum(min(len(runs.get(task, {}).get(m, [])), len(SEEDS)) for m in methods_of(task)) for task in TASKS}
    pending = [f"{task} ({done[task]} of {n} runs)" for task, n in expected.items() if done[task] < n]
    text = [
        "# Beyond the paper's task",
        "",
        "<!-- Generated by `python benchmarks/report.py` from benchmarks/results/cross_task/: do not edit. -->",
        "",
        "The paper's parts on public envs that nobody in this project wrote, with the hyperparameters rl-zoo3 ships"
        " where it has them (Pendulum-v1) and, where it has none for DDPG or TD3 (the reach tasks), its TQC entries"
        " for them with the choices listed in `benchmarks/cross_task.py`. Every run: 1 torch thread, 2 runs at a"
        " time on a 2-core machine, through Ray (`benchmarks/grid.py`).",
        "",
        "Reproduce: `python benchmarks/cross_task.py` (resumable; `--address auto` on a Ray cluster), then"
        " `python benchmarks/report.py`; the HER rows and the pushing pilot (issue #23): the commands in"
        " `benchmarks/studies/her.sh`, in the order they ran.",
        f"Runs found: {json.dumps(counts)}. Commit {meta.get('commit', '?')}, versions {json.dumps(meta.get('versions'))}"
        f", machine {json.dumps(meta.get('machine'))}.",
        "",
        f"Not complete yet ({len(SEEDS)} seeds per method): {', '.join(pending)}."
        if pending
        else f"Every task has {len(SEEDS)} seeds per method.",
        "",
        f"Verdict: the Mann-Whitney test of the final metric over seeds against the method without the part, at p < "
        f"{ALPHA}; with 5 seeds against 5 the smallest possible p is 0.008, so small effects read as no clear"
        " difference.",
        "",
        *summary(verdicts),
        *goal_section(runs),
        *sections,
        *distance_section(folder.parent / "distance_probe.json", image_dir),
        *pilot_section(folder.parent / "push_pilot", "PandaPush-v3"),
        *pilot_section(folder.parent / "precise_pilot", "KukaReachPrecise"),
        *ENGINE,
    ]
    page.write_text("\n".join(text))
    return page


def pilot_section(folder: Path, task: str) -> list[str]:
    """A pilot that chose a task's budget (issue #23): stock DDPG + HER's test success per seed and step."""
    records = [json.loads(p.read_text()) for p in sorted((folder / task).glob("*.json"))]
    if not records:
        return []
    steps = sorted({c["timesteps"] for r in records for c in r["curve"]})
    by_step = {r["seed"]: {c["timesteps"]: c["success_rate"] for c in r["curve"]} for r in records}
    lines = [
        f"## The {task} pilot ({folder.name})",
        "",
        f"The budget of {task} is the step count at which stock DDPG + HER's median test success lies inside 10-70 %"
        " (runs stopped once it had chosen show their tests so far).",
        "",
        *provenance(records, "`benchmarks/studies/her.sh`"),
        "",
        f"| env steps | {' | '.join(f'seed {seed}' for seed in sorted(by_step))} | median |",
        f"|---|{'---|' * len(by_step)}---|",
    ]
    for step in steps:
        values = [by_step[seed].get(step) for seed in sorted(by_step)]
        seen = [v for v in values if v is not None]
        cells = " | ".join("—" if v is None else f"{100 * v:.0f} %" for v in values)
        lines.append(f"| {step:,} | {cells} | {100 * float(np.median(seen)):.0f} % ({len(seen)} seeds) |")
    return [*lines, ""]


def distance_section(path: Path, image_dir: Path) -> list[str]:
    """``benchmarks/distance_probe.py``'s results: each method's test success per start-distance bin (median and IQR
    over seeds) and, against the method without its part, P(improvement) and p per bin."""
    if not path.is_file():
        return []
    data = json.loads(path.read_text())
    args, edges, rates = data["args"], data["edges"], data["rates"]
    bins = [f"{100 * a:.1f}-{100 * b:.1f} cm" for a, b in itertools.pairwise(edges)]
    rows = []
    for method, seeds in rates.items():
        low, median, high = np.percentile(seeds, [25, 50, 75], axis=0)
        cells = [
            f"{100 * m:.0f} % [{100 * lo:.0f}, {100 * hi:.0f}]" for lo, m, hi in zip(low, median, high, strict=True)
        ]
        baseline = BASELINES.get(split_method(method)[0])
        if baseline in rates:
            tests = [compare([s[b] for s in seeds], [s[b] for s in rates[baseline]]) for b in range(len(bins))]
            against = f"`{baseline}`: " + ", ".join(f"{pr:.2f} (p = {pv:.2g})" for pr, pv in tests)
        else:
            against = "—"
        rows.append(f"| `{method}` | {len(seeds)} | {' | '.join(cells)} | {against} |")
    (image_dir / f"{path.stem}.png").write_bytes(path.with_suffix(".png").read_bytes())
    runs = data["runs"]
    return [
        f"## Which starts are solved ({path.stem})",
        "",
        f"`python benchmarks/distance_probe.py --task {args['task']} --methods {' '.join(args['methods'])} --seeds "
        f"{' '.join(map(str, args['seeds']))} --episodes {args['episodes']} --bins {args['bins']}` (commit "
        f"`{data['commit']}`): each finished {args['task']} run's final model on the same {args['episodes']}"
        " deterministic test starts (the first ones its final test played), test success per bin of the start's"
        " distance from the goal (equal-count bins); median [IQR] over seeds, and per bin P(improvement) with the"
        " Mann-Whitney p against the method without the part. Final success over the record's final test starts,"
        " replayed here / as recorded (the saved model is one gradient step past the recorded test, and the tests"
        " query the policy for several episodes at once): "
        + ", ".join(f"`{r['method']}` seed {r['seed']} {r['probe_final']:.0%}/{r['record_final']:.0%}" for r in runs)
        + ".",
        "",
        f"| method | seeds | {' | '.join(bins)} | P(improvement) per bin |",
        f"|---|---|{'---|' * len(bins)}---|",
        *rows,
        "",
        f"![{path.stem}](img/{path.stem}.png)",
        "",
    ]
