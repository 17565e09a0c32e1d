"""docs/generalization.md's tables and figures from results/cross_task (:func:`write`, by python -m benchmarks.pages).

The page's prose is hand-written; its matrix, status and task sections come from the saved runs. Statistics
(scipy): the interquartile mean over seeds (``trim_mean(x, 0.25)``) with a percentile-bootstrap 95 % interval,
and against the method it changes one part of, the probability of improvement P(X > Y) + P(X = Y) / 2 from the
Mann-Whitney U statistic with its two-sided p-value.
"""

from __future__ import annotations

import inspect
import json
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
from page_kit import SHORT, advice, copy_figures, frozen, legend_beside, median_band
from records import load as load_record
from tasks import BASELINES, SEEDS, TASKS, methods_of, split_method

from sb3_hybrid_ddpg.her import EpisodeRankedHerReplayBuffer

from common import ALPHA, compare, iqm_cell, iqm_ci, percent, provenance, settings_table, table_head, verdict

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


#: The last section: where running the grid is described (a hand-written page).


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
    """Episode-ranked HER's priority set's share of the sampled transitions at each test of a run, as its buffer
    reported it (the runs recorded before it did carry it rebuilt once from their episodes: ``priority_share_rebuilt``)."""
    if record.get("buffer_class") != "EpisodeRankedHerReplayBuffer":
        return None
    return [float(point["priority_share"]) for point in record["curve"]]


def _fmt(value: float, metric: str) -> str:
    return percent(value, 1) if metric == "success_rate" else f"{value:.0f}"


def plot_curves(task: str, methods: dict[str, list[dict[str, Any]]], path: Path) -> None:
    metric = TASKS[task]["metric"]
    figure, axis = plt.subplots(figsize=(7, 4))
    for method, records in methods.items():
        median_band(axis, records, metric, label=f"{method} ({len(records)} seeds)")
    axis.axhline(TASKS[task]["threshold"], color="grey", linestyle=":", linewidth=1)
    axis.set(xlabel="env steps", ylabel=metric.replace("_", " "), title=f"{task}: median over seeds, IQR band")
    legend_beside(figure, axis)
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
        *table_head(
            f"| method | seeds | final {metric} IQM [95 % CI] | per seed | reached threshold | env steps to it "
            "(median) | training s to it (median) | against | IQM difference | P(improvement) | p | verdict |"
        ),
    ]
    verdicts = {}
    for method, records in methods.items():
        values = [final(r) for r in records]
        reached = [hit for hit in map(to_threshold, records) if hit is not None]
        steps = f"{np.median([h['timesteps'] for h in reached]):,.0f}" if reached else "—"
        seconds = f"{np.median([h['train_s'] for h in reached]):.0f}" if reached else "—"
        against = difference = probability = p_value = judged = "—"
        baseline = BASELINES.get(split_method(method)[0])
        if baseline in methods:
            base = [final(r) for r in methods[baseline]]
            pi, p = compare(values, base)
            against, probability, p_value, judged = baseline, f"{pi:.2f}", f"{p:.3f}", verdict(pi, p)
            change = iqm_ci(values)[0] - iqm_ci(base)[0]
            short = f"{100 * change:+.1f}" if metric == "success_rate" else f"{change:+.0f}"
            difference = f"{short} points" if metric == "success_rate" else short
            verdicts[method] = (judged, short)
        lines.append(
            f"| {method} | {len(records)} | {iqm_cell(values, show=lambda v: _fmt(v, metric))} | "
            f"{' / '.join(_fmt(v, metric) for v in values)} | {len(reached)}/{len(records)} | {steps} | {seconds} | "
            f"{against} | {difference} | {probability} | {p_value} | {judged} |"
        )
    trivial = [r["episodes_trivial"] for rs in methods.values() for r in rs if "episodes_trivial" in r]
    if trivial:  # issue #23: episodes that succeed at once (an object that starts at the goal) never rank high
        share = [t / n for t, n in trivial]
        lines += [
            "",
            f"Training episodes that succeeded within their first {TRIVIAL_STEPS} steps, kept out of episode-ranked HER's priority "
            f"set: {percent(np.median(share), 1)} (median over its {len(trivial)} runs that count them; range "
            f"{100 * min(share):.1f}-{percent(max(share), 1)}).",
        ]
    if spec["goal"]:  # what training itself achieved, beside the deterministic tests
        late = {m: np.nanmedian([late_success(r) for r in rs]) for m, rs in methods.items()}
        lines += [
            "",
            *table_head(
                "| method | training episodes that succeeded in the budget's last quarter (median over seeds) |"
            ),
            *(f"| {m} | {percent(v)} |" for m, v in late.items()),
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
            f"`{method}`: its priority set, {percent(weight)} of every batch, held {percent(median, 1)} of the sampled "
            f"transitions at the end (median over {len(runs)} runs), so each of them was replayed "
            f"{weight / median:.1f}× as often as a uniform one. Per seed:",
            "",
            *table_head(
                f"| final {TASKS[records[0]['task']]['metric']} | priority share at "
                f"{runs[0][0]['curve'][middle]['timesteps']:,} steps | at the end | training episodes that succeeded "
                "in the budget's last quarter |"
            ),
            *(
                f"| {percent(final(r))} | {percent(sh[middle], 1)} | {percent(sh[-1], 1)} | {percent(late_success(r))} |"
                for r, sh in runs
            ),
        ]
    return lines


def summary(verdicts: dict[str, dict[str, tuple[str, str]]]) -> list[str]:
    """The matrix the page opens with: part x task, each cell the part's verdict there, and a reading of the row."""
    tasks = list(verdicts)
    lines = [
        *table_head("| part | " + " | ".join(f"{t} ({TASKS[t]['reward']})" for t in tasks) + " | reading |"),
    ]
    for method, part in PARTS.items():
        by_verdict: dict[str, list[str]] = {}
        for task, judged in verdicts.items():
            if method in judged:
                by_verdict.setdefault(judged[method][0], []).append(task)
        if by_verdict:
            cells = [
                f"{SHORT[verdicts[t][method][0]]} {verdicts[t][method][1]}" if method in verdicts[t] else ""
                for t in tasks
            ]
            lines.append(f"| {part} | {' | '.join(cells)} | {advice(by_verdict)} |")
    return [*lines, ""]


#: Where the commands of the runs recorded before each record stored its own are written down.
LEGACY_COMMANDS = "the Reproduce line above and `benchmarks/studies/her.sh`"


def write(folder: Path, docs: Path) -> Path:
    """The fragments the hand-written docs/generalization.md includes (``docs/generated/generalization_*.md``) and their
    figures: the part x task matrix, the study's status, and every task's section with the HER study's."""
    from her_pages import goal_section, pilot_section  # they read this module's records

    runs = load(folder)
    meta = json.loads((folder / "meta.json").read_text()) if (folder / "meta.json").exists() else {}
    image_dir = docs / "img"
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
    # Every seed of one method above every seed of the other: the strongest the test can say with these seeds.
    smallest_p = compare(list(range(len(SEEDS))), list(range(len(SEEDS), 2 * len(SEEDS))))[1]
    status = [
        f"{len(SEEDS)} seeds per method, verdicts at p < {ALPHA} (the smallest p these seeds can give: {smallest_p:.3f}); "
        + (f"not complete yet: {', '.join(pending)}." if pending else "every task complete."),
        "",
        *settings_table(
            {
                "runs found": ", ".join(f"{task} {n}" for task, n in counts.items()),
                "commit (meta.json)": f"`{meta.get('commit', '?')}`",
                "versions": ", ".join(f"{k} {v}" for k, v in (meta.get("versions") or {}).items()),
                "machine": json.dumps(meta.get("machine")),
            }
        ),
        "",
    ]
    tasks = [
        *goal_section(runs),
        *sections,
        *frozen("distance_probe"),
        *pilot_section(folder.parent / "push_pilot", "PandaPush-v3"),
        *pilot_section(folder.parent / "precise_pilot", "KukaReachPrecise"),
    ]
    copy_figures(tasks, image_dir)
    generated = docs / "generated"
    generated.mkdir(exist_ok=True)
    fragments = {"matrix": summary(verdicts), "status": status, "tasks": tasks}
    for name, lines in fragments.items():
        (generated / f"generalization_{name}.md").write_text("\n".join(lines).rstrip() + "\n")
    return generated
