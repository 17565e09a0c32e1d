"""The HER study's sections of docs/generalization.md (issue #23): its goals as measured, the pilots that chose two
tasks' budgets, and which starts are solved (the start-distance probe)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
from tasks import BASELINES, TASKS, split_method

from common import ALPHA, compare, iqm_ci, percent, provenance, table_head
from generalization import final, to_threshold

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
            f"seeds): median final success {percent(np.median(ranked), 1)} against {percent(np.median(stock), 1)} "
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
            f"- KukaReachPrecise, median env steps to {percent(TASKS['KukaReachPrecise']['threshold'])} test success"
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
            f"({percent(iqm['ddpg_her'], 1)}): {'; '.join(cells)}; goal (within {HYBRID_POINTS:.0f} points, ≥ 5 seeds) for its"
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
        *table_head(f"| env steps | {' | '.join(f'seed {seed}' for seed in sorted(by_step))} | median |"),
    ]
    for step in steps:
        values = [by_step[seed].get(step) for seed in sorted(by_step)]
        seen = [v for v in values if v is not None]
        cells = " | ".join("—" if v is None else percent(v) for v in values)
        lines.append(f"| {step:,} | {cells} | {percent(float(np.median(seen)))} ({len(seen)} seeds) |")
    return [*lines, ""]
