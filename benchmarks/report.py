"""Write the generated pages of docs/ and their figures from the saved results: python benchmarks/report.py

docs/benchmarks.md and its fragments (docs/generated/), docs/generalization.md and the robustness fragments; running
a study writes no page. Nothing in them is typed by hand: every number comes from benchmarks/results/. (The tuning
study's page comes from its Optuna storage: python benchmarks/tune_study.py report.)
"""

from __future__ import annotations

import json
import re
import shutil
from itertools import pairwise
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
from buffer_throughput import buffer_section
from critic_probe import critic_probe_section
from env_throughput import env_section
from her_throughput import her_throughput_section
from jobs import KUKA, KUKA_METHODS, job
from per_throughput import per_section
from records import load as load_record
from step_cost import step_cost_section
from step_profile import step_profile_section
from tasks import split_method
from tune_scaling import tune_section

from sb3_hybrid_ddpg.trials import convergence_episode

from common import RESULTS, Summary, compare, iqm_ci, provenance, verdict
from grid import stored_hyperparams

DOCS = Path(__file__).resolve().parents[1] / "docs"
IMG = DOCS / "img"
#: Paper, Table 1: average test success rate (%) and convergence episode (Fig. 11).
PAPER = {"original": (43.76, 2200), "hybrid": (61.34, 1100), "ranked": (70.96, 1400), "paper": (91.27, 200)}
#: Episodes per moving window: the paper's 100-episode averages (Figs. 11, 14 and its convergence rule).
WINDOW = 100
LABELS = {
    "original": "native −d, stock buffer (paper: original DDPG)",
    "hybrid": "paper reward, stock buffer (paper: improved reward)",
    "ranked": "native −d, ranked buffer (paper: improved pool)",
    "paper": "paper reward, ranked buffer (paper: both)",
    "potential": "hover-trap-free reward, ranked buffer",
    "her": "DDPG + HER on KukaReachGoal-v0, native −d",
    "td3": "TD3, native −d, stock buffer",
    "td3_ranked": "TD3, native −d, ranked buffer",
    "sac": "SAC, native −d, stock buffer",
}


def anchor(heading: str) -> str:
    """The link mkdocs' table of contents gives a ``## heading``."""
    return "#" + re.sub(r"[\s]+", "-", re.sub(r"[^\w\s-]", "", heading).strip().lower())


def load_runs(name: str) -> dict[str, list[dict[str, Any]]]:
    runs: dict[str, list[dict[str, Any]]] = {}
    for path in sorted((RESULTS / name).glob("*_seed*.json")):
        record = load_record(path)
        if record.get("finished"):
            runs.setdefault(record["method"], []).append(record)
    return runs


def checkpoint_points(record: dict[str, Any]) -> list[dict[str, Any]]:
    """The Table 1 evaluations of a run: its three checkpoints (older runs: a third, two thirds, the end)."""
    curve = record["curve"]
    if "checkpoints" in record["config"]:
        wanted = set(record["config"]["checkpoints"])
        return [c for c in curve if c["timesteps"] in wanted][-3:]
    return [curve[len(curve) // 3 - 1], curve[2 * len(curve) // 3 - 1], curve[-1]]


def first_reaching(record: dict[str, Any], level: float = 0.95) -> dict[str, Any] | None:
    return next((c for c in record["curve"] if c["success_rate"] >= level), None)


def converged_at(record: dict[str, Any]) -> int | None:
    """The convergence episode; None with under two windows of episodes or lengths settled at the episode limit."""
    lengths = [e["l"] for e in record["episodes"]]
    limit = (record.get("hyperparams", {}).get("env_kwargs") or {}).get("max_episode_steps", 1000)
    if len(lengths) < 2 * WINDOW or np.mean(lengths[-WINDOW:]) >= 0.95 * limit:
        return None
    return convergence_episode(lengths, WINDOW)


def collapsed(record: dict[str, Any]) -> bool:
    """Reached 95 % test success and later fell below 80 %."""
    rates = [c["success_rate"] for c in record["curve"]]
    first = next((i for i, r in enumerate(rates) if r >= 0.95), None)
    return first is not None and min(rates[first:]) < 0.8


def per_episode(runs: list[dict[str, Any]], key: str, window: int = WINDOW) -> np.ndarray:
    """Mean over seeds of a training-episode column, averaged over the last ``window`` episodes (fewer at
    the start), cut to the shortest seed."""
    series = []
    for record in runs:
        x = np.array([e[key] for e in record["episodes"] if e[key] is not None], dtype=float)  # older runs: no returns
        sums = np.cumsum(x)
        sums[window:] -= sums[:-window].copy()  # a sum over the last ``window`` episodes
        series.append(sums / np.minimum(np.arange(1, len(x) + 1), window))
    shortest = min(len(x) for x in series)
    return np.mean([x[:shortest] for x in series], axis=0)


#: Issue #26's screens (benchmarks/studies/speed.sh): the shipped entry's sample-efficiency levers and DDPG + HER's own
#: sweep; issue 15's earlier screens are in results/archive/.
SPEED_RUNS = ["speed_sample", "speed_peers"]


def speed_section() -> list[str]:
    """Every speed-study configuration: env steps and training wall-clock to 95 % test success, final success."""
    rows, points = [], []
    for name in SPEED_RUNS:
        for method, records in load_runs(name).items():
            reached = [first_reaching(r) for r in records]
            steps95 = [c["timesteps"] for c in reached if c is not None]
            to95 = [c["train_s"] for c in reached if c is not None]
            final = [r["curve"][-1]["success_rate"] for r in records]
            ms = [1e3 * r["curve"][-1]["train_s"] / r["curve"][-1]["timesteps"] for r in records]
            seeds = sorted(r["seed"] for r in records)
            steps = records[0]["curve"][-1]["timesteps"]
            rows.append(
                f"| {name} | `{method}` | {seeds} | {np.median(ms):.1f} | {len(to95)}/{len(records)} | "
                f"{_median_or_dash(steps95)} | {_median_or_dash(to95, '{:.0f} s')} | "
                f"{np.mean(final):.1%} ± {np.std(final):.1%} @ {steps} |"
            )
            points.append((method, name, np.median(to95) if len(to95) == len(records) else np.nan, np.mean(final)))
    if not rows:
        return []
    figure, axis = plt.subplots(figsize=(8, 4.5))
    for index, (method, name, seconds, final) in enumerate(points):
        if np.isfinite(seconds):
            axis.scatter(seconds, final, color=f"C{index % 10}", label=f"{name}: {method}")
    axis.set_xlabel("training wall-clock to 95 % test success, s (median; only where every seed got there)")
    axis.set_ylabel("final test success (mean over seeds)")
    axis.legend(fontsize=6, loc="lower right")
    figure.tight_layout()
    figure.savefig(IMG / "speed.png", dpi=110)
    plt.close(figure)
    return [
        "## Training speed (screens)",
        "",
        "The screens of `benchmarks/studies/speed.sh`, then `python benchmarks/report.py`; method syntax: "
        "`ranked:net_arch=64x64,learning_rate=0.001` overrides the YAML entry. Training wall-clock leaves the test "
        "episodes out; the methods of one study ran two at a time, seed by seed, with other work on the 2 cores: "
        "compare wall-clock only within a study, with ms per step for the load each saw. Steps and wall-clock to "
        "95 %: the first test at ≥ 95 %, medians over the runs that got there.",
        "",
        *provenance(
            [r for name in SPEED_RUNS for rs in load_runs(name).values() for r in rs], "`benchmarks/studies/speed.sh`"
        ),
        "",
        "| study | method | seeds | ms per env step | runs reaching 95 % | env steps to 95 % | wall-clock to 95 % | final test success |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
        *rows,
        "",
        "![speed](img/speed.png)",
        "",
    ]


#: Issue #26's comparison on held-out seeds (benchmarks/studies/speed.sh): the shipped entry is its ``ranked`` arm.
MATCHED = "speed_matched"
#: Issue #26's goals: env steps to 95 % (median) and training seconds against the fastest DDPG + HER.
STEP_GOAL, TIME_GOAL = 5000, 0.5
#: Issue #22's question, one arm of it: the shipped entry at the tuned study's gamma and buffer constants.
TUNED_GAMMA = "ranked:gamma=0.92,priority_weight=0.71298898,priority_fraction=0.30187264,drop_fraction=0.00627799"


def to95(record: dict[str, Any], key: str) -> float:
    """Env steps (``timesteps``) or training seconds (``train_s``) to the first test at ≥ 95 %; inf: not reached."""
    first = first_reaching(record)
    return float(first[key]) if first else np.inf


def _median_to95(values: list[float], unit: str = "") -> str:
    median = float(np.median(values))
    return f"{median:,.0f}{unit}" if np.isfinite(median) else "not reached by half"


def shipped_entry(method: str) -> dict[str, Any]:
    """The hyperparameters a method trains with today (its YAML entry), as a record stores them."""
    return stored_hyperparams(job(KUKA, method, 0)["hyperparams"])


#: Issue #39's goal: every seed of each arm's shipped entry at >= 95 % test success within the study's budget.
SBX = "sbx"


def sbx_section(answers: Summary, name: str = SBX) -> list[str]:
    """Issue #43's learning check: each method with SBX (``:backend=sbx``) beside the same method with SB3, per task:
    final test success over seeds, P(SBX > SB3), and the training seconds' ratio."""
    import generalization

    folder = RESULTS / name
    runs = generalization.load(folder) if folder.is_dir() else {}
    rows, verdicts = [], []
    for task, methods in runs.items():
        for method, sbx_runs in methods.items():
            plain, _, text = method.partition(":")
            rest = ",".join(item for item in text.split(",") if item != "backend=sbx")
            if rest == text:  # an SB3 run
                continue
            # Its SB3 twin with the same overrides, else the method as the studies run it (SB3, no overrides).
            base = next((m for m in (f"{plain}:{rest}" if rest else plain, plain) if m in methods), None)
            if base is None:
                continue
            sb3_runs = methods[base]
            sbx_final, sb3_final = map(lambda rs: [generalization.final(r) for r in rs], (sbx_runs, sb3_runs))
            probability, p_value = compare(sbx_final, sb3_final)
            seconds = np.median([r["curve"][-1]["train_s"] for r in sbx_runs]) / np.median(
                [r["curve"][-1]["train_s"] for r in sb3_runs]
            )
            rows.append(
                f"| {task} | `{method}` against `{base}` | {len(sb3_runs)} / {len(sbx_runs)} | "
                + " | ".join("{:.0%} [{:.0%}, {:.0%}]".format(*iqm_ci(v)) for v in (sb3_final, sbx_final))
                + f" | {probability:.2f} (p = {p_value:.2f}) | {verdict(probability, p_value)} | {seconds:.2f}× |"
            )
            verdicts.append(f"{task} `{method}`: {verdict(probability, p_value)}")
    if not rows:
        return []
    answers.append(
        ("Does SBX learn what SB3 does with the package's parts?", "; ".join(verdicts), f"SBX beside SB3 ({name})")
    )
    records = [r for methods in runs.values() for rs in methods.values() for r in rs]
    return [
        f"## SBX beside SB3 ({name})",
        "",
        "Each method with SB3 and with SBX (`:backend=sbx`), identical settings and seeds; the final test's success "
        "(IQM [95 % bootstrap CI] over seeds), P(SBX > SB3) with the two-sided Mann-Whitney p, and the median "
        "training seconds of SBX over SB3's, as the runs ran (`--workers` in each command: runs at a time). Commands "
        "(`benchmarks/studies/sbx.sh`):",
        "",
        *provenance(records),
        "",
        "| task | SBX method against SB3 method | seeds (SB3 / SBX) | SB3 final success | SBX final success | P(SBX > SB3) | verdict | "
        "training seconds, SBX / SB3 |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
        *rows,
        "",
    ]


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
            steps = [to95(r, "timesteps") for r in records]
            final = [r["curve"][-1]["success_rate"] for r in records]
            reached = [v for v in steps if np.isfinite(v)]
            steps_ci = "{:,.0f} [{:,.0f}, {:,.0f}]".format(*iqm_ci(reached)) if len(reached) == len(steps) else "—"
            budget = records[0]["curve"][-1]["timesteps"]
            base = method.partition(":")[0]
            rows.append(
                f"| {arm} | `{base}` | {len(records)} | {len(reached)}/{len(records)} | {_median_to95(steps)} | "
                f"{steps_ci} | {'{:.1%} [{:.1%}, {:.1%}]'.format(*iqm_ci(final))} |"
            )
            if base == "ranked":
                met = len(reached) == len(steps) == 10
                goal.append(
                    f"{arm}: {'met' if met else 'not met'} ({len(reached)} of {len(steps)} seeds within "
                    f"{budget:,}, IQM {steps_ci} env steps)"
                )
            grid = sorted({c["timesteps"] for r in records for c in r["curve"]})
            curves = np.array(
                [
                    [next((c["success_rate"] for c in r["curve"] if c["timesteps"] == t), np.nan) for t in grid]
                    for r in records
                ]
            )
            low, median, high = np.nanpercentile(curves, [25, 50, 75], axis=0)
            axis.plot(grid, median, label=base)
            axis.fill_between(grid, low, high, alpha=0.25)
        axis.set_title(arm)
        axis.set_xlabel("env steps")
    axes[0][0].set_ylabel("test success (median, IQR band)")
    axes[0][-1].legend(loc="lower right", fontsize=8)
    figure.savefig(IMG / f"{name}.png", dpi=120, bbox_inches="tight")
    plt.close(figure)
    answers.append(
        ("Does the shipped entry transfer to other arms, untuned?", "; ".join(goal) or "—", f"Other arms ({name})")
    )
    return [
        f"## Other arms ({name})",
        "",
        "The shipped `KukaReach-v0` entry (`ranked`: −d reward, ranked buffer) and DDPG + HER with the shipped "
        "`KukaReachGoal-v0` entry (`her`) on each arm, no retuning; env steps to the first test at ≥ 95 % success "
        "(IQM [95 % bootstrap CI], when every seed got there) and the final test's success.",
        "",
        "Goal (issue #39): " + ("; ".join(goal) if goal else "no runs of the shipped entry yet") + ".",
        "",
        "| arm | method | seeds | reached 95 % | env steps to 95 % (median) | IQM [CI] | final success IQM [CI] |",
        "| --- | --- | --- | --- | --- | --- | --- |",
        *rows,
        "",
        f"![arms](img/{name}.png)",
        "",
        *provenance([r for records in runs.values() for r in records]),
        "",
    ]


#: Issue #40's "which replay, when": each task's uniform baseline, which every other replay is compared with.
REPLAY = "replay"
REPLAY_BASELINES = {"KukaReach-v0": "original", "KukaReachGoal-v0": "her", "KukaReachPrecise": "ddpg_her"}


def task_runs(name: str) -> dict[tuple[str, str], list[dict[str, Any]]]:
    """(task, method) -> finished records of a study: its own records (the task: their env id) and its task folders'
    (``benchmarks/run.py --task``)."""
    runs: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for path in [*sorted((RESULTS / name).glob("*_seed*.json")), *sorted((RESULTS / name).glob("*/*_seed*.json"))]:
        record = load_record(path)
        if record.get("finished"):
            runs.setdefault((record.get("task") or record["env_id"], record["method"]), []).append(record)
    return runs


def replay_section(answers: Summary, name: str = REPLAY) -> list[str]:
    """Uniform, reward-ranked, PER and LAP side by side per task: env steps to 95 %, final success, training seconds,
    and P(improvement) with the Mann-Whitney p against the task's uniform replay; curves as median and IQR band."""
    by_task = task_runs(name)
    tasks = sorted({task for task, _ in by_task})
    if not tasks:
        return []
    lines = [
        f"## Which replay, when ({name})",
        "",
        "Each task's shipped entry with only the buffer changed: SB3's uniform replay, the paper's reward-ranked "
        "replay, PER and LAP (`benchmarks/studies/replay.sh`). Env steps to the first test at ≥ 95 % (IQM [CI] when "
        "every seed got there), the final test's success, the training seconds to the end of the run; P(better) "
        "and Mann-Whitney p against the uniform replay (fewer steps to 95 %; higher final success).",
        "",
        "| task | replay | seeds | reached 95 % | env steps to 95 % (median) | IQM [CI] | final success IQM [CI] | "
        "training s (median) | P(fewer steps), p | P(higher final), p |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    verdicts: list[str] = []
    figure, axes = plt.subplots(1, len(tasks), figsize=(4.5 * len(tasks), 3.2), sharey=True, squeeze=False)
    for axis, task in zip(axes[0], tasks, strict=True):
        runs = {m: records for (t, m), records in by_task.items() if t == task}
        methods = sorted(runs)
        base = REPLAY_BASELINES.get(task, methods[0])
        measured: dict[str, dict[str, Any]] = {
            m: {
                "steps": [to95(r, "timesteps") for r in runs[m]],
                "final": [r["curve"][-1]["success_rate"] for r in runs[m]],
                "seconds": float(np.median([r["curve"][-1]["train_s"] for r in runs[m]])),
            }
            for m in methods
        }
        for method in sorted(methods, key=lambda m: m != base):
            m = measured[method]
            reached = [v for v in m["steps"] if np.isfinite(v)]
            steps_ci = "{:,.0f} [{:,.0f}, {:,.0f}]".format(*iqm_ci(reached)) if len(reached) == len(m["steps"]) else "—"
            versus = "— | —"
            if method != base and base in measured:
                fewer, p_steps = compare(measured[base]["steps"], m["steps"])
                higher, p_final = compare(m["final"], measured[base]["final"])
                versus = f"{fewer:.2f}, p = {p_steps:.2g} | {higher:.2f}, p = {p_final:.2g}"
                verdicts.append(f"{task}, `{method}`: {verdict(fewer, p_steps)} in env steps to 95 %")
            lines.append(
                f"| {task} | `{method}` | {len(m['final'])} | {len(reached)}/{len(m['final'])} | "
                f"{_median_to95(m['steps'])} | {steps_ci} | {'{:.1%} [{:.1%}, {:.1%}]'.format(*iqm_ci(m['final']))} | "
                f"{m['seconds']:,.0f} | {versus} |"
            )
            grid = sorted({c["timesteps"] for r in runs[method] for c in r["curve"]})
            curves = np.array(
                [[next((c["success_rate"] for c in r["curve"] if c["timesteps"] == t), np.nan) for t in grid]
                 for r in runs[method]]
            )  # fmt: skip
            low, median, high = np.nanpercentile(curves, [25, 50, 75], axis=0)
            axis.plot(grid, median, label=method)
            axis.fill_between(grid, low, high, alpha=0.2)
        axis.set_title(task)
        axis.set_xlabel("env steps")
        axis.legend(loc="lower right", fontsize=7)
    axes[0][0].set_ylabel("test success (median, IQR band)")
    figure.savefig(IMG / f"{name}.png", dpi=120, bbox_inches="tight")
    plt.close(figure)
    answers.append(
        ("Which replay beats SB3's uniform replay, and where?", "; ".join(verdicts), f"Which replay, when ({name})")
    )
    return [
        *lines,
        "",
        f"![which replay](img/{name}.png)",
        "",
        *provenance([r for rs in by_task.values() for r in rs]),
        "",
    ]


def matched_section(answers: Summary, name: str = MATCHED) -> list[str]:
    """The shipped entry against matched and tuned DDPG + HER, TD3 + HER and SAC + HER, side by side: issue #26's goal
    and issue #22's gamma question, as measured."""
    found = load_runs(name)
    if "ranked" not in found:
        return []
    # The shipped entry: the arm trained with what hyperparams/ddpg.yml's KukaReach-v0 entry resolves to today.
    arm = next((m for m, rs in found.items() if rs[0].get("hyperparams") == shipped_entry("ranked")), "ranked")
    runs = {arm: found.pop(arm), **found}  # the shipped entry first: every row is compared with it
    budget = runs[arm][0]["curve"][-1]["timesteps"]
    measured: dict[str, dict[str, Any]] = {
        method: {
            "steps": [to95(r, "timesteps") for r in records],
            "seconds": [to95(r, "train_s") for r in records],
            "final": [r["curve"][-1]["success_rate"] for r in records],
            "ms": float(np.median([1e3 * r["curve"][-1]["train_s"] / budget for r in records])),
        }
        for method, records in runs.items()
    }
    shipped = measured[arm]
    rows = []
    for method, m in measured.items():
        reached = [s for s in m["steps"] if np.isfinite(s)]
        steps_iqm = "{:,.0f} [{:,.0f}, {:,.0f}]".format(*iqm_ci(reached)) if reached else "—"
        final = "{:.1%} [{:.1%}, {:.1%}]".format(*iqm_ci(m["final"]))
        if method == arm:
            tests = "— | —"
        else:  # fewer steps is better: P(this arm needs fewer steps than the shipped entry) = P(shipped > arm)
            fewer, p_steps = compare(shipped["steps"], m["steps"])
            better, p_final = compare(m["final"], shipped["final"])
            tests = f"{fewer:.2f} (p = {p_steps:.2g}) | {better:.2f} (p = {p_final:.2g})"
        # An arm whose stored hyperparameters are what its method's YAML entry resolves to today is that entry.
        base = method.partition(":")[0]
        mark = " (its shipped entry)" if runs[method][0].get("hyperparams") == shipped_entry(base) else ""
        rows.append(
            f"| `{method}`{mark} | {len(m['final'])} | {len(reached)}/{len(m['final'])} | {_median_to95(m['steps'])} | "
            f"{steps_iqm} | {_median_to95(m['seconds'], ' s')} | {m['ms']:.1f} | {final} | {tests} |"
        )
    # The goal: the fastest DDPG + HER configuration by median training seconds to 95 % (unreached seeds count as never).
    her = [m for m in measured if m.partition(":")[0] == "her"]
    best = min(her, key=lambda m: float(np.median(measured[m]["seconds"]))) if her else None
    steps_median = float(np.median(shipped["steps"]))
    within = sum(np.isfinite(shipped["steps"]))
    lines = [
        f"Goal (issue #26): the shipped entry (`{arm}`) reaches 95 % in a median {_median_to95(shipped['steps'])} env "
        f"steps (goal ≤ {STEP_GOAL:,}: {'met' if steps_median <= STEP_GOAL else 'not met'}), {within} of {len(shipped['steps'])} "
        f"seeds within {budget:,} (goal: all: {'met' if within == len(shipped['steps']) else 'not met'})"
    ]
    if best:
        ratio = float(np.median(shipped["seconds"]) / np.median(measured[best]["seconds"]))
        ratio_text = f"{ratio:.2f}×" if np.isfinite(ratio) else "no ratio (a median is never)"
        lines[0] += (
            f"; the fastest DDPG + HER configuration here by median training seconds to 95 % is `{best}` "
            f"({_median_to95(measured[best]['seconds'], ' s')} against the shipped entry's "
            f"{_median_to95(shipped['seconds'], ' s')}: {ratio_text}, goal ≤ {TIME_GOAL}×: "
            f"{'met' if ratio <= TIME_GOAL else 'not met'})"
        )
        answers.append(
            (
                "How fast is the shipped entry against the fastest DDPG + HER, side by side (held-out seeds)?",
                f"env steps to 95 % (median): {_median_to95(shipped['steps'])}; training seconds: {ratio_text} "
                f"those of `{best}`",
                f"Against the strongest peer ({name})",
            )
        )
    lines[0] += "."
    if TUNED_GAMMA in measured:
        tuned, entry = measured[TUNED_GAMMA], measured["ranked"]
        better, p_final = compare(tuned["final"], entry["final"])
        fewer_steps = float(np.median(tuned["steps"])) <= float(np.median(entry["steps"]))
        # The rule, written when one of the ten seeds had run: gamma 0.92 replaces the gamma 0.98 entry if its final
        # success is at least as likely higher as lower (P >= 0.5) and it needs no more env steps to 95 % (median).
        winner = "`γ 0.92` + tuned constants" if better >= 0.5 and fewer_steps else "the γ 0.98 entry"
        lines.append(
            f"\nIssue #22's γ question on the same seeds: γ 0.92 with the tuned buffer constants (`{TUNED_GAMMA}`) "
            f"against the γ 0.98 entry (`ranked`, as it ran), final test success P(improvement) {better:.2f} "
            f"(p = {p_final:.2g}), median env steps to 95 % {_median_to95(tuned['steps'])} against "
            f"{_median_to95(entry['steps'])}. Rule (P ≥ 0.5 and no more steps): {winner} wins."
        )
        answers.append(
            ("Which γ should the shipped entry use (held-out seeds)?", winner, f"Against the strongest peer ({name})")
        )
    figure, axis = plt.subplots(figsize=(8, 4.5))
    for index, (method, records) in enumerate(runs.items()):
        steps = [c["timesteps"] for c in records[0]["curve"]]
        success = np.array([[c["success_rate"] for c in r["curve"]] for r in records])
        low, median, high = np.percentile(success, [25, 50, 75], axis=0)
        axis.plot(steps, median, color=f"C{index}", label=method)
        axis.fill_between(steps, low, high, color=f"C{index}", alpha=0.12)
    axis.axhline(0.95, color="k", lw=0.6, ls=":")
    axis.set_xlabel("env steps")
    axis.set_ylabel("test success (median, IQR over seeds)")
    axis.legend(fontsize=6, loc="lower right")
    figure.tight_layout()
    figure.savefig(IMG / f"{name}.png", dpi=110)
    plt.close(figure)
    records = [r for rs in runs.values() for r in rs]
    config = records[0]["config"]
    body = [
        f"The `{name}` command of `benchmarks/studies/speed.sh`, then `python benchmarks/report.py`. {budget:,} env steps, "
        f"{config['eval_episodes']} deterministic test episodes every {config['eval_every']} steps "
        f"({config['checkpoint_episodes']} at the checkpoints and at the end), held-out seeds "
        f"{sorted({r['seed'] for r in records})}, all arms two at a time seed by seed on the same machine. Training "
        "seconds leave the test episodes out. Unreached seeds count as never (medians) and are left out of the IQM.",
        "",
        *provenance(records),
        "",
        "| method | seeds | reached 95 % | env steps to 95 % (median) | IQM of those reaching [95 % CI] | training "
        "s to 95 % (median) | ms per env step | final test success, IQM [95 % CI] | P(fewer steps than the shipped "
        "entry) | P(higher final success than the shipped entry) |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
        *rows,
        "",
        f"The shipped entry: `{arm}`, the arm trained with what `hyperparams/ddpg.yml`'s `KukaReach-v0` entry resolves "
        'to today (first row); "its shipped entry": an arm whose hyperparameters are its method\'s YAML entry today. '
        "P: probability of improvement over it, with the two-sided Mann-Whitney p.",
        "",
        *lines,
        "",
        f"![{name}](img/{name}.png)",
        "",
    ]
    return [f"## Against the strongest peer ({name})", "", *body]


#: The run settings a record keeps that ablation.py takes as flags.
RUN_FLAGS = ("timesteps", "eval_every", "eval_episodes", "checkpoint_episodes")


def ablation_section(answers: Summary, name: str = "ablation") -> list[str]:
    runs = load_runs(name)
    if not runs:
        return []
    meta = json.loads((RESULTS / name / "meta.json").read_text())
    config = meta["config"]
    figure, axes = plt.subplots(2, 3, figsize=(15, 8))
    rows: list[str] = []
    final_iqm: dict[str, float] = {}
    steps_at = [c["timesteps"] for c in checkpoint_points(next(iter(runs.values()))[0])]
    for index, (method, records) in enumerate(runs.items()):
        steps = np.array([c["timesteps"] for c in records[0]["curve"]])
        success = np.array([[c["success_rate"] for c in r["curve"]] for r in records])
        color = f"C{index}"
        axes[0, 0].plot(steps, success.mean(0), label=method, color=color)
        axes[0, 0].fill_between(
            steps, success.mean(0) - success.std(0), success.mean(0) + success.std(0), alpha=0.15, color=color
        )
        table = np.array([[c["success_rate"] for c in checkpoint_points(r)] for r in records])
        for key, panel, scale in (("l", axes[0, 1], 1), ("r", axes[0, 2], 1), ("success", axes[1, 1], 100)):
            values = per_episode(records, key) * scale
            if len(values):
                panel.plot(np.arange(1, len(values) + 1), values, label=method, color=color)
        width = 0.8 / len(runs)
        axes[1, 0].bar(
            np.arange(3) + index * width, table.mean(0), width, yerr=table.std(0), label=method, capsize=2, color=color
        )
        iqm, low, high = iqm_ci(list(table[:, -1]))
        convergence = [converged_at(r) for r in records]
        n_episodes = [len(r["episodes"]) for r in records]
        reached = [first_reaching(r) for r in records]
        to95 = [c.get("train_s", c["wall_s"]) for c in reached if c is not None]
        steps95 = [c["timesteps"] for c in reached if c is not None]
        collapses = sum(collapsed(r) for r in records)
        final_iqm[method] = iqm
        paper = PAPER.get(method)
        rows.append(
            f"| {method} | {LABELS.get(method, method)} | "
            + " | ".join(f"{v.mean():.1%} ± {v.std():.1%}" for v in table.T)
            + f" | {iqm:.1%} [{low:.1%}, {high:.1%}] | {min(n_episodes)}–{max(n_episodes)} | "
            f"{_median_or_dash(convergence)} | {len(to95)}/{len(records)}, "
            f"{_median_or_dash(steps95)} steps, {_median_or_dash(to95, '{:.0f} s')} | {collapses} | "
            f"{f'{paper[0]:.1f} % / {paper[1]}' if paper else '—'} |"
        )
    titles = [
        ("env steps", "test success, mean ± std over seeds"),
        ("training episode", "steps per episode, last-100-episode mean (Fig. 11)"),
        ("training episode", "return per episode, last-100-episode mean (Fig. 12)"),
        ("checkpoint", "test success at the checkpoints (Fig. 13)"),
        ("training episode", "successes in the last 100 training episodes, % (Fig. 14)"),
    ]
    for panel, (xlabel, title) in zip(axes.flat, titles, strict=False):
        panel.set_xlabel(xlabel)
        panel.set_title(title, fontsize=9)
        if panel.get_legend_handles_labels()[0]:
            panel.legend(fontsize=7)
    axes[1, 0].set_xticks(np.arange(3) + 0.4 - width / 2, [f"{s // 1000}k" for s in steps_at])
    axes[1, 2].axis("off")
    figure.tight_layout()
    figure.savefig(IMG / f"{name}.png", dpi=100)
    plt.close(figure)
    seeds = sorted({r["seed"] for records in runs.values() for r in records})
    record = next(iter(runs.values()))[0]
    episodes = record["curve"][-1]["episodes"]
    learning_rates = ", ".join(
        sorted(
            {
                f"{r['algo']} {r.get('hyperparams', {}).get('learning_rate', 'from the YAML')}"
                for rs in runs.values()
                for r in rs
            }
        )
    )
    if name == "ablation":
        answer = ", ".join(f"`{m}` {final_iqm[m]:.0%}" for m in sorted(final_iqm, key=lambda m: -final_iqm[m]))
        answers.append(
            ("Which of the paper's parts helps on KukaReach-v0 (IQM final test success)?", answer, f"Ablation ({name})")
        )
    all_records = [r for records in runs.values() for r in records]
    if any("command" not in r for r in all_records):  # records from before commands were stored: rebuilt, and said so
        # From each record's own settings: meta.json holds the last invocation's only.
        flags = sorted(
            {
                " ".join(f"--{k.replace('_', '-')} {r['config'][k]}" for k in RUN_FLAGS if k in r["config"])
                for r in all_records
            }
        )
        base = f"python benchmarks/ablation.py --name {name} --methods {' '.join(runs)} --seeds {' '.join(map(str, seeds))}"
        command = "Rebuilt from the records: " + " and ".join(f"`{base} {f}`" for f in flags)
    else:
        command = "Commands stored with the runs"
    return [
        f"## Ablation ({name})",
        "",
        f"{command}, then `python benchmarks/report.py` (meta.json: commit `{meta['commit']}`, "
        f"{meta['machine']['cpus']} CPUs, stable-baselines3 {meta['versions']['stable-baselines3']}, "
        f"torch {meta['versions']['torch']}). Hyperparameters from `hyperparams/<algo>.yml` "
        f"(learning rate: {learning_rates}), {config['timesteps']} env steps, training "
        f"episodes of at most 200 steps; test: deterministic episodes on the native env, "
        f"at most {config.get('test_max_steps', 1000)} steps, {episodes} at each checkpoint "
        f"and {config['eval_episodes']} every {config['eval_every']} steps in between. Seeds: {seeds}.",
        "",
        *provenance(all_records),
        "",
        f"| method | what | success @ {steps_at[0]} | @ {steps_at[1]} | @ {steps_at[2]} | IQM @ end [95 % CI] | "
        "training episodes | convergence episode (median) | runs reaching 95 %, env steps and training wall-clock to it (medians) | "
        "collapses | "
        "paper: success / convergence |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
        *rows,
        "",
        "Success: mean ± std over seeds of the test success rate at each checkpoint; IQM: interquartile mean over "
        "seeds with a percentile-bootstrap 95 % interval. Convergence episode (the paper's rule, made exact): the "
        "first training episode after which the 100-episode mean episode length stays within 10 % of its final "
        "value (—: fewer than 200 training episodes, too few to tell, or settled at the episode limit). Training "
        "episodes: their number in the run, min–max over seeds. Steps and wall-clock to 95 %: env steps and "
        "training seconds (test episodes left out) until the "
        "first evaluation at ≥ 95 %. The methods of one `ablation.py` invocation ran side by side, seed by seed; "
        "methods added by a later invocation ran at another time, and the machine's speed varied by up to 2x over "
        "the hours, so wall-clock compares only within one invocation (the steps are machine-independent). "
        "Collapses: runs that reached 95 % test "
        "success and later fell below 80 %. Returns are each method's own reward, so they compare only within a "
        "reward. Per-episode panels: the mean over the last 100 training episodes (fewer before the 100th), "
        "averaged over seeds up to the shortest seed's episode count.",
        "",
        f"![ablation curves](img/{name}.png)",
        "",
    ]


#: The term-by-term study's rows: which of r2, r3, r4 are on (r1 always is), and whether the zone shaping matters.
TERM_ROWS = [
    ("r1 (distance) alone", (False, False, False), None),
    ("r1 + r2 (success bonus)", (True, False, False), None),
    ("r1 + r3 (direction)", (False, True, False), None),
    ("r1 + r4 (zones), paper shaping", (False, False, True), "paper"),
    ("r1 + r4 (zones), potential shaping", (False, False, True), "potential"),
    ("all four, paper shaping", (True, True, True), "paper"),
    ("all four, potential shaping", (True, True, True), "potential"),
]


def term_cell(method: str) -> tuple[str, float, bool]:
    """A term-study method's row label, gamma and whether it uses the ranked buffer."""
    name, kwargs = split_method(method)
    variant = KUKA_METHODS[name][1]
    on = tuple(kwargs.get(f"use_{term}", True) for term in ("sparse", "direction", "zone"))
    shaping = "paper" if variant in ("hybrid", "paper") else "potential"
    label = next(row for row, terms, rule in TERM_ROWS if terms == on and rule in (None, shaping))
    return label, float(kwargs["gamma"]), variant in ("paper", "potential")


def terms_section(name: str = "terms5") -> list[str]:
    """The term-by-term study: test success at the end per term set, gamma and buffer, each against r1 alone."""
    runs = load_runs(name)
    if not runs:
        return []
    meta = json.loads((RESULTS / name / "meta.json").read_text())
    final = {term_cell(m): [r["curve"][-1]["success_rate"] for r in records] for m, records in runs.items()}
    columns = sorted({(gamma, ranked) for _, gamma, ranked in final})
    heads = [f"γ {gamma}, {'ranked' if ranked else 'SB3'} buffer" for gamma, ranked in columns]
    cells, tests, factors = [], [], []
    for label, _, _ in TERM_ROWS:
        row, test = [], []
        for gamma, ranked in columns:
            values = final.get((label, gamma, ranked))
            base = final.get((TERM_ROWS[0][0], gamma, ranked))
            if not values:
                row.append("—")
                test.append("—")
                continue
            iqm, low, high = iqm_ci(values)
            row.append(
                f"{np.mean(values):.1%} ± {np.std(values):.1%} ({len(values)}); IQM {iqm:.1%} [{low:.1%}, {high:.1%}]"
            )
            test.append(
                "—" if label == TERM_ROWS[0][0] or not base else "{:.2f}, {:.3f}".format(*compare(values, base))
            )
        cells.append(f"| {label} | " + " | ".join(row) + " |")
        tests.append(f"| {label} | " + " | ".join(test) + " |")
        pairs = [((0.95, ranked), (0.98, ranked)) for ranked in (False, True)]
        pairs += [((gamma, True), (gamma, False)) for gamma in (0.95, 0.98)]
        found = [(final.get((label, *a)), final.get((label, *b))) for a, b in pairs]
        factors.append(
            f"| {label} | "
            + " | ".join("{:.2f}, {:.3f}".format(*compare(a, b)) if a and b else "—" for a, b in found)
            + " |"
        )
    figure, axis = plt.subplots(figsize=(12, 4.5))
    width = 0.8 / len(columns)
    for index, (gamma, ranked) in enumerate(columns):
        for position, (label, _, _) in enumerate(TERM_ROWS):
            values = final.get((label, gamma, ranked), [])
            x = position + index * width
            axis.bar(
                x,
                np.mean(values) if values else 0,
                width,
                color=f"C{index}",
                label=heads[index] if position == 0 else None,
            )
            axis.scatter([x] * len(values), values, s=8, color="k", zorder=3)
    axis.set_xticks(np.arange(len(TERM_ROWS)) + 0.4 - width / 2, [r[0] for r in TERM_ROWS], rotation=15, fontsize=8)
    axis.set_ylabel("test success at the end (dots: seeds)")
    axis.legend(fontsize=8)
    figure.tight_layout()
    figure.savefig(IMG / f"{name}.png", dpi=100)
    plt.close(figure)
    config = meta["config"]
    seeds = sorted({r["seed"] for records in runs.values() for r in records})
    algo = next(iter(runs.values()))[0]["algo"]
    factor_lines = [
        "γ and buffer, per reward: probability of improvement and p of γ 0.95 against γ 0.98 (same buffer) and of the "
        "ranked buffer against SB3's (same γ).",
        "",
        "| reward | γ 0.95 vs 0.98, SB3 buffer | γ 0.95 vs 0.98, ranked buffer | ranked vs SB3, γ 0.95 | ranked vs SB3, γ 0.98 |",
        "| --- | --- | --- | --- | --- |",
        *factors,
        "",
    ]
    return [
        f"## Term by term ({name})",
        "",
        f"`python benchmarks/ablation.py --name {name} --seeds {' '.join(map(str, seeds))} --timesteps "
        f"{config['timesteps']} --eval-every {config['eval_every']} --eval-episodes {config['eval_episodes']} "
        f"--checkpoint-episodes {config['checkpoint_episodes']} --methods"
        + (
            f" {' '.join(runs)}`"
            if len(runs) <= 4
            else f"` with the {len(runs)} methods `<variant>:use_sparse=false,...,gamma=<γ>` listed in "
            f"`benchmarks/results/{name}/meta.json`"
        )
        + " (variant `hybrid` / `hybrid_potential`: SB3's buffer, `paper` / `potential`: the ranked buffer; `td3_`: "
        f"TD3), then `python benchmarks/report.py` (commit `{meta['commit']}`, {meta['machine']['cpus']} CPUs). "
        f"{algo.upper()}, `hyperparams/{algo}.yml`'s KukaReach-v0 entry (overrides in the method), the paper's "
        "constants, γ for the algorithm and the potential shaping alike; test success at "
        f"{config['timesteps']} steps on {config['checkpoint_episodes']} deterministic test episodes per seed "
        "(mean ± std over seeds (number of seeds); IQM with a percentile-bootstrap 95 % interval).",
        "",
        "| reward | " + " | ".join(heads) + " |",
        "| --- |" + " --- |" * len(heads),
        *cells,
        "",
        "Against r1 alone in the same column (same γ and buffer): probability of improvement, two-sided Mann-Whitney p.",
        "",
        "| reward | " + " | ".join(heads) + " |",
        "| --- |" + " --- |" * len(heads),
        *tests,
        "",
        *(factor_lines if len(columns) > 1 else []),
        f"![term by term](img/{name}.png)",
        "",
    ]


def _median_or_dash(values: list[Any], fmt: str = "{:.0f}") -> str:
    present = [v for v in values if v is not None]
    return fmt.format(float(np.median(present))) if present else "—"


def main() -> None:
    IMG.mkdir(parents=True, exist_ok=True)
    answers: Summary = []
    sections = [
        *env_section(answers),
        *buffer_section(answers),
        *her_throughput_section(answers),
        *per_section(answers),
        *tune_section(),
        *ablation_section(answers, "ablation"),
        *ablation_section(answers, "ablation_50k"),
        *ablation_section(answers, "buffer_sweep"),
        *ablation_section(answers, "buffer_fractions"),
        *ablation_section(answers, "lr_sweep"),
        *ablation_section(answers, "terms"),
        *terms_section(),
        *terms_section("terms5_td3"),
        *critic_probe_section(),
        *critic_probe_section("critic_probe_fetch"),
        *critic_probe_section("critic_probe_fetch_saturation"),
        *step_cost_section(),
        *step_cost_section("step_cost_levers"),
        *step_profile_section(answers),
        *sbx_section(answers),
        *speed_section(),
        *matched_section(answers),
        *ablation_section(answers, "speed_final"),
        *arms_section(answers),
        *replay_section(answers),
    ]
    # The measurements' own figures (the training studies' are drawn into IMG by their sections).
    for figure in sorted(set(re.findall(r"\]\(img/([\w.-]+\.png)\)", "\n".join(sections)))):
        if (RESULTS / figure).is_file():
            shutil.copy(RESULTS / figure, IMG / figure)
    lines = [
        "# Benchmarks",
        "",
        "Generated by `python benchmarks/report.py` from `benchmarks/results/`; every figure below comes from the "
        "command given with it. Machine noise is handled by interleaving what is compared in one run and reporting "
        "medians of ratios; RL results are over seeds. The training studies run through one runner, "
        "`python benchmarks/run.py --study NAME --task TASK --methods … --seeds …` (`ablation.py` and `cross_task.py`, "
        "whose commands the sections store, are that runner with their studies' defaults); each study's commands, in "
        "the order they ran, are checked in under `benchmarks/studies/`.",
        "",
        "| question | answer, as measured | section |",
        "| --- | --- | --- |",
        *(f"| {question} | {answer} | [{heading}]({anchor(heading)}) |" for question, answer, heading in answers),
        "",
        *sections,
    ]
    (DOCS / "benchmarks.md").write_text("\n".join(lines).rstrip() + "\n")
    print(f"wrote {DOCS / 'benchmarks.md'} and, for the pages that include a section, {write_fragments(sections)}")
    import robustness_page

    import generalization

    print(f"wrote {generalization.write(RESULTS / 'cross_task', DOCS / 'generalization.md')}")
    print(f"wrote {robustness_page.write(docs=DOCS)}")


def write_fragments(sections: list[str]) -> Path:
    """Each ``## <title> (<study>)`` section's body as ``docs/generated/<study>.md`` (pymdownx.snippets), so that a
    hand-written page includes the measured table instead of typing its figures."""
    folder = DOCS / "generated"
    folder.mkdir(exist_ok=True)
    starts = [i for i, line in enumerate(sections) if line.startswith("## ")] + [len(sections)]
    for start, end in pairwise(starts):
        study = re.search(r"\((\w+)\)$", sections[start])
        if study:
            (folder / f"{study.group(1)}.md").write_text("\n".join(sections[start + 1 : end]).strip() + "\n")
    return folder


if __name__ == "__main__":
    main()
