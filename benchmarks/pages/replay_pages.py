"""The replay sections of docs/benchmarks.md: the arms study (any arm from its URDF) and the replay study (PER and
the paper's ranking, issue #40)."""

from __future__ import annotations

from typing import Any

import matplotlib.pyplot as plt
import numpy as np
import page_kit
from page_kit import load_runs, reach_cells, task_runs, to95
from scipy import stats

from common import ALPHA, Summary, compare, count, iqm_cell, provenance, table_head, verdict

#: Issue #39's goal: every seed of each arm's shipped entry at >= 95 % test success within the study's budget.
ARMS = "arms"


def arms_section(answers: Summary, name: str = ARMS) -> list[str]:
    """The shipped KukaReach-v0 entry (ranked) and DDPG + HER on every other arm, no retuning: env steps to 95 %, final
    success, the goal, and the curves (median and interquartile band over seeds)."""
    runs = load_runs(name)
    if not runs:
        return []
    arms = sorted({method.partition("robot=")[2] for method in runs})
    rows, goal = [], []
    figure, axes = plt.subplots(1, len(arms), figsize=(4.5 * len(arms), 3.2), sharey=True, squeeze=False)
    for axis, arm in zip(axes[0], arms, strict=True):
        for method in sorted(m for m in runs if m.endswith(f"robot={arm}")):
            records = runs[method]
            base = method.partition(":")[0]
            rows.append(f"| {arm} | `{base}` | {reach_cells(records)} |")
            if base == "ranked":
                steps = [to95(r, "timesteps") for r in records]
                reached = [v for v in steps if np.isfinite(v)]
                met = len(reached) == len(steps) == 10
                steps_ci = iqm_cell(reached, show=count) if len(reached) == len(steps) else "—"
                goal.append(
                    f"{arm}: {'met' if met else 'not met'} ({len(reached)} of {len(steps)} seeds within "
                    f"{records[0]['curve'][-1]['timesteps']:,}, IQM {steps_ci} env steps)"
                )
            page_kit.median_band(axis, records, label=base)
        axis.set_title(arm)
        axis.set_xlabel("env steps")
    axes[0][0].set_ylabel("test success (median, IQR band)")
    page_kit.legend_beside(figure, axes[0][-1])
    figure.savefig(page_kit.IMG / f"{name}.png", dpi=120, bbox_inches="tight")
    plt.close(figure)
    answers.append(
        ("Does the shipped entry transfer to other arms, untuned?", "; ".join(goal) or "—", f"Other arms ({name})")
    )
    return [
        f"## Other arms ({name})",
        "",
        "How to read the table: [the arms table](reading.md#the-arms-table).",
        "",
        "Goal (issue #39): " + ("; ".join(goal) if goal else "no runs of the shipped entry yet") + ".",
        "",
        *table_head(
            "| arm | method | seeds | reached 95 % | env steps to 95 % (median) | IQM [CI] | final success IQM [CI] |"
        ),
        *rows,
        "",
        f"![arms](img/{name}.png)",
        "",
        *provenance([r for records in runs.values() for r in records]),
        "",
    ]


REPLAY = "replay"
#: Issue #40's "which replay, when": per task and algorithm, the uniform replay that the algorithm's other replays
#: are compared with (TD3's PER against TD3 with uniform replay, not against DDPG's).
REPLAY_BASELINES = {
    "KukaReach-v0": {"ddpg": "original"},
    "KukaReachGoal-v0": {"ddpg": "her"},
    "KukaReachPrecise": {"ddpg": "ddpg_her"},
    "PandaPush-v3": {"ddpg": "ddpg_her", "td3": "td3_her"},
}


#: Issue #40's moonshot: a prioritized replay beats uniform HER on this task by at least this ratio of median final
#: success, with P(improvement) and seeds at least these, at p < ALPHA.
MOONSHOT: dict[str, Any] = {"task": "PandaPush-v3", "ratio": 1.3, "probability": 0.75, "seeds": 10}

#: The study's replays as a user picks one, each by the mark its methods' names carry (the first that matches).
PARTS = {
    "LAP (`loss_adjusted=True`)": "loss_adjusted=true",
    "PER with `epsilon=0.1`": "epsilon=0.1",
    'PER, one priority per episode (`priority_scope="episode"`)': "priority_scope=episode",
    "the paper's reward ranking": "ranked",
    "PER": "per",
}


def part_of(method: str) -> str:
    """The replay a study method is, as :data:`PARTS` names it (the method itself where none matches)."""
    return next((part for part, mark in PARTS.items() if mark in method), f"`{method}`")


def parts_section(judged: dict[str, dict[str, list[tuple[str, str]]]], columns: list[str]) -> list[str]:
    """Issue #40's table for users: replay x task (with its uniform replay), each cell what the replay did there
    (``judged``: part -> column -> [(measure, verdict)]), and a reading of the row."""
    lines = [
        "## Which replay, for your task (replay_parts)",
        "",
        *table_head("| replay | " + " | ".join(columns) + " | reading |"),
    ]
    for part in sorted(judged, key=lambda p: list(PARTS).index(p) if p in PARTS else len(PARTS)):
        cells: list[str] = []
        by_verdict: dict[str, list[str]] = {}
        for column in columns:
            said = judged[part].get(column)
            if said is None:
                cells.append("not run")
                continue
            shown = [f"{judgement} ({what})" for what, judgement in said if judgement != "no clear difference"]
            cells.append("; ".join(shown) or page_kit.SHORT["no clear difference"])
            for judgement in {j for _, j in said if j != "no clear difference"} or {"no clear difference"}:
                by_verdict.setdefault(judgement, []).append(column)
        lines.append(f"| {part} | {' | '.join(cells)} | {page_kit.advice(by_verdict)} |")
    return [*lines, ""]


def moonshot(finals: dict[str, list[float]], base_of: dict[str, str]) -> tuple[str, str]:
    """The moonshot's verdict ("met", "not met", "not decided": fewer seeds than it asks) and its sentence, for the
    replay with the highest median final success over its algorithm's uniform replay."""
    ratios = {
        m: float(np.median(finals[m]) / max(np.median(finals[base_of[m]]), 1e-9))
        for m in finals
        if m != base_of[m] and base_of[m] in finals
    }
    if not ratios:
        return "not decided", "no prioritized replay has finished runs yet"
    best = max(ratios, key=lambda m: ratios[m])
    base = base_of[best]
    probability, p_value = compare(finals[best], finals[base])
    seeds = min(len(finals[best]), len(finals[base]))
    met = ratios[best] >= MOONSHOT["ratio"] and probability >= MOONSHOT["probability"] and p_value < ALPHA
    said = "not decided" if seeds < MOONSHOT["seeds"] else "met" if met else "not met"
    low, high = ratio_ci(finals[best], finals[base])
    return said, (
        f"`{best}` (the highest of {len(ratios)} replays' ratios) against `{base}`, median final success "
        f"{ratios[best]:.2f}× [{low:.2f}, {high:.2f}] (goal ≥ {MOONSHOT['ratio']}×), "
        f"P(improvement) {probability:.2f} (goal ≥ {MOONSHOT['probability']}), p = {p_value:.2g} (goal < {ALPHA}), "
        f"{len(finals[best])} and {len(finals[base])} seeds (goal {MOONSHOT['seeds']} each)"
    )


def ratio_ci(values: list[float], base: list[float]) -> tuple[float, float]:
    """A percentile-bootstrap 95 % interval of the ratio of two medians, each sample resampled on its own."""
    if np.ptp(values) == 0 and np.ptp(base) == 0:  # every seed alike: the bootstrap has nothing to resample
        ratio = float(np.median(values) / max(np.median(base), 1e-9))
        return ratio, ratio
    interval = stats.bootstrap(
        (np.asarray(values, dtype=float), np.asarray(base, dtype=float)),
        lambda x, y, axis=-1: np.median(x, axis=axis) / np.maximum(np.median(y, axis=axis), 1e-9),
        vectorized=True,
        confidence_level=0.95,
        method="percentile",
        random_state=0,
    ).confidence_interval
    return float(interval.low), float(interval.high)


def time_cell(records: list[dict[str, Any]], uniform: list[dict[str, Any]], is_uniform: bool) -> str:
    """The uniform replay's median training seconds; another replay's training time over the uniform replay's of the
    same seed run by the same command at the same commit (one invocation: the closest to one load on the machine),
    the median over those pairs and their count; "—" with no pair."""
    seconds = [r["curve"][-1]["train_s"] for r in records]
    if is_uniform:
        return f"{np.median(seconds):,.0f} s"
    uniform_s = {(r["seed"], r["command"], r["commit"]): r["curve"][-1]["train_s"] for r in uniform}
    keys = [(r["seed"], r["command"], r["commit"]) for r in records]
    ratios = [s / uniform_s[key] for s, key in zip(seconds, keys, strict=True) if key in uniform_s]
    return f"{np.median(ratios):.2f}× ({len(ratios)})" if ratios else "—"


def replay_section(answers: Summary, name: str = REPLAY) -> list[str]:
    """Uniform, reward-ranked, PER and LAP side by side per task: env steps to 95 %, final success, training time,
    and P(improvement) with the Mann-Whitney p against the task's uniform replay; curves as median and IQR band."""
    by_task = task_runs(name)
    tasks = sorted({task for task, _ in by_task})
    if not tasks:
        return []
    lines = [
        f"## Which replay, when ({name})",
        "",
        "The commands of `benchmarks/studies/replay.sh`; how to read the table: [the replay study's table]"
        "(reading.md#the-replay-studys-table).",
        "",
        *table_head(
            "| task | replay | seeds | reached 95 % | env steps to 95 % (median) | IQM [CI] | final success IQM [CI] | "
            "training time | P(fewer steps), p | P(higher final), p |"
        ),
    ]
    verdicts: list[str | None] = []
    judged: dict[str, dict[str, list[tuple[str, str]]]] = {}
    columns: list[str] = []
    shot: tuple[str, str] | None = None
    figure, axes = plt.subplots(1, len(tasks), figsize=(4.5 * len(tasks), 3.2), sharey=True, squeeze=False)
    for axis, task in zip(axes[0], tasks, strict=True):
        runs = {m: records for (t, m), records in by_task.items() if t == task}
        algo = {m: runs[m][0]["algo"] for m in runs}
        baselines = REPLAY_BASELINES.get(task, {})
        base_of = {m: baselines.get(algo[m], min(n for n in runs if algo[n] == algo[m])) for m in runs}
        measured: dict[str, dict[str, Any]] = {
            m: {
                "steps": [to95(r, "timesteps") for r in runs[m]],
                "final": [r["curve"][-1]["success_rate"] for r in runs[m]],
            }
            for m in runs
        }
        if task == MOONSHOT["task"]:
            shot = moonshot({m: measured[m]["final"] for m in runs}, base_of)
        for method in sorted(runs, key=lambda m: (algo[m], m != base_of[m], m)):
            m, base = measured[method], base_of[method]
            versus = "— | —"
            if method != base and base in measured:
                fewer, p_steps = compare(measured[base]["steps"], m["steps"])
                higher, p_final = compare(m["final"], measured[base]["final"])
                versus = f"{fewer:.2f}, p = {p_steps:.2g} | {higher:.2f}, p = {p_final:.2g}"
                measures = [
                    ("env steps to 95 %", verdict(fewer, p_steps)),
                    ("final success", verdict(higher, p_final)),
                ]
                said = [f"{judgement} ({what})" for what, judgement in measures if judgement != "no clear difference"]
                verdicts.append(f"`{method}` on {task}: {', '.join(said)}" if said else None)
                column = f"{task} (`{base}`)"
                if column not in columns:
                    columns.append(column)
                judged.setdefault(part_of(method), {})[column] = measures
            cost = time_cell(runs[method], runs.get(base, []), method == base)
            lines.append(f"| {task} | `{method}` | {reach_cells(runs[method])} | {cost} | {versus} |")
            page_kit.median_band(axis, runs[method], label=method)
        axis.set_title(task)
        axis.set_xlabel("env steps")
        axis.legend(loc="upper center", bbox_to_anchor=(0.5, -0.2), fontsize=7, frameon=False)  # its own methods
    axes[0][0].set_ylabel("test success (median, IQR band)")
    figure.savefig(page_kit.IMG / f"{name}.png", dpi=120, bbox_inches="tight")
    plt.close(figure)
    answer = page_kit.findings(verdicts)
    answers.append(("Which replay beats SB3's uniform replay, and where?", answer, f"Which replay, when ({name})"))
    if shot:
        question = f"Does a prioritized replay beat uniform HER on {MOONSHOT['task']} by ≥ {MOONSHOT['ratio']}× (#40)?"
        answers.append((question, f"{shot[0]}: {shot[1]}", f"Which replay, when ({name})"))
        lines += ["", f"Moonshot (issue #40), the best replay on {MOONSHOT['task']}: {shot[1]}: **{shot[0]}**."]
    return [
        *lines,
        "",
        f"![which replay](img/{name}.png)",
        "",
        *provenance([r for rs in by_task.values() for r in rs]),
        "",
        *parts_section(judged, columns),
    ]
